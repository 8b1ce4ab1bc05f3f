"""``reef-enjoy`` / ``python -m reef_sb3.enjoy``: see :mod:`reef_sb3.zoo.enjoy`."""

from __future__ import annotations

from collections.abc import Sequence

from reef_sb3.zoo.enjoy import main as _enjoy_main


def main(argv: Sequence[str] | None = None) -> None:
    """Console entry point of ``reef-enjoy`` (returns None, so ``sys.exit(main())`` is 0)."""
    _enjoy_main(argv)


if __name__ == "__main__":
    main()
