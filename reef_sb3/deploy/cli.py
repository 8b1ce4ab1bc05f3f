"""``reef-export``: write a run's greedy policy as one ONNX or TorchScript file for the vehicle.

::

    reef-export logs/ddqn/ReefAUV-v0_1                       # -> .../ReefAUV-v0_1/ReefAUV-v0.onnx
    reef-export logs/moe/ReefAUV-v0_1 --format torchscript   # -> .../ReefAUV-v0_1/ReefAUV-v0.pt
    reef-export logs/ddqn/ReefAUV-v0_1 --load-best -o policy.onnx
    reef-export path/to/model.zip --env ReefAUV-v0           # a model file outside a run folder

Each writes the file and ``<file>.json`` (its metadata). Errors are one line on stderr,
``reef-export: error: ...``, and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from reef_sb3.deploy.fileformat import FORMATS

__all__ = ["build_parser", "main"]

PROG = "reef-export"


def build_parser() -> argparse.ArgumentParser:
    """The ``reef-export`` argument parser (model flags as rl_zoo3's ``enjoy``)."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Export a trained run's greedy policy (cDDQN or MoE) as one ONNX or "
        "TorchScript file with its metadata, for on-board inference.",
    )
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run folder, or a model file")
    parser.add_argument(
        "--format", choices=sorted(FORMATS), default="onnx", help="file format (default: onnx)"
    )
    parser.add_argument(
        "-o",
        "--output",
        metavar="FILE",
        default=None,
        help="file to write (default: the model's path with .onnx / .pt)",
    )
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--load-best", action="store_true", help="export best_model.zip")
    which.add_argument(
        "--load-checkpoint", type=int, metavar="STEPS", help="export rl_model_<STEPS>_steps.zip"
    )
    which.add_argument(
        "--load-last-checkpoint", action="store_true", help="export the latest checkpoint"
    )
    parser.add_argument(
        "--env", default=None, help="env id, where RUN_DIR has no single <env>/args.yml"
    )
    parser.add_argument(
        "--algo",
        choices=["ddqn", "dqn", "moe"],
        default=None,
        help="algorithm, where RUN_DIR's args.yml does not say",
    )
    parser.add_argument(
        "--allow-unverified",
        action="store_true",
        help="accept a mixture artefact without checksums (format 1), for a file you trust",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    """Parse ``argv`` (default ``sys.argv[1:]``), export, print what was written.

    Exits with status 2 and ``reef-export: error: <message>`` on stderr for a bad run folder,
    model, format or option.
    """
    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else sys.argv[1:])
    from reef_sb3.deploy.graph import ExportError
    from reef_sb3.deploy.run import export_run

    try:
        path, metadata = export_run(
            args.run_dir,
            args.format,
            args.output,
            env=args.env,
            algo=args.algo,
            load_best=args.load_best,
            load_checkpoint=args.load_checkpoint,
            load_last_checkpoint=args.load_last_checkpoint,
            allow_unverified=args.allow_unverified,
        )
    except (ExportError, ImportError) as exc:
        parser.exit(2, f"{PROG}: error: {' '.join(str(exc).split())}\n")
    print(
        f"{PROG}: wrote {path} ({args.format}, {metadata['algo']} on {metadata['env_id']}, "
        f"{metadata['n_parameters']} parameters, {path.stat().st_size} bytes) and {path}.json"
    )


if __name__ == "__main__":
    main()
