"""``python -m reef_sb3.experiment`` (console script ``reef-experiment``): see
:mod:`reef_sb3.experiments.cli`."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Run ``reef-experiment``; return the exit status."""
    from reef_sb3.experiments.cli import main as cli_main

    return cli_main(argv)


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["main"]
