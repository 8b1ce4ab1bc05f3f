"""``reef-train``: rl_zoo3's ``train`` with this package's algorithms and experiment manager.

Takes every flag of ``python -m rl_zoo3.train`` (see ``reef-train --help``) and adds:

* ``--resume RUN_DIR``: continue an interrupted run in its folder from its newest complete
  checkpoint (model and replay buffer; a damaged newer one is skipped), with the run's saved
  arguments, to the same total timesteps. A finished run is not trained again (exit 0).

Defaults that differ from rl_zoo3's (each can be given explicitly): ``--gym-packages
reef_sb3``; ``-conf zoo_configs/<algo>.yml`` when that file exists; ``--num-threads 1`` (small
networks on a few cores are many times faster with one torch thread); ``--eval-freq -1``
(rl_zoo3's single-task ``EvalCallback`` off: the configs' multi-task callback evaluates);
``--save-replay-buffer``. Exit status: 0 done, 2 bad input (one message), 130/143 stopped by
SIGINT/SIGTERM after saving a checkpoint.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
from typing import Any, NoReturn

from reef_sb3.safe_yaml import load_run_yaml
from reef_sb3.zoo.manager import (
    ConfigError,
    ReefExperimentManager,
    finish_from_checkpoint,
    latest_checkpoint,
)
from reef_sb3.zoo.parsers import parser_of
from reef_sb3.zoo_configs import CONFIG_DIR


class RunFinished(Exception):
    """``--resume`` of a run that has finished: said, and nothing is trained (exit 0)."""


def _absolute_conf(argv: list[str]) -> list[str]:
    """``argv`` with the ``-conf``/``--conf-file`` path made absolute, so that the run's
    ``args.yml`` names the file wherever ``--resume`` is called from."""
    argv = list(argv)
    for i, a in enumerate(argv):
        if a in ("-conf", "--conf-file") and i + 1 < len(argv):
            argv[i + 1] = os.path.abspath(argv[i + 1])
        elif a.startswith(("-conf=", "--conf-file=")):
            flag, value = a.split("=", 1)
            argv[i] = f"{flag}={os.path.abspath(value)}"
    return argv


def zoo_parser() -> argparse.ArgumentParser:
    """rl_zoo3's own ``train`` parser (:func:`reef_sb3.zoo.parsers.parser_of`), whose errors
    are :class:`ConfigError` (one line, exit 2) instead of argparse's usage and exit."""
    import rl_zoo3.train

    parser = parser_of(rl_zoo3.train.train)

    def error(message: str) -> NoReturn:
        raise ConfigError(message)

    parser.error = error  # type: ignore[method-assign]
    return parser


def _has(argv: list[str], *flags: str) -> bool:
    return any(a in flags or any(a.startswith(f + "=") for f in flags) for a in argv)


def with_defaults(argv: list[str]) -> list[str]:
    """``argv`` after reef-train's defaults, so that the user's flags come last and win as
    rl_zoo3 would have them (abbreviations such as ``--num-thr 4`` and repeated flags
    included). ``-conf zoo_configs/<algo>.yml`` is among the defaults when that file exists for
    the ``--algo`` that rl_zoo3's parser reads from ``argv``."""
    known, _ = zoo_parser().parse_known_args(argv)
    defaults = ["--gym-packages", "reef_sb3", "--num-threads", "1", "--eval-freq", "-1"]
    defaults += ["--save-replay-buffer"]
    config = CONFIG_DIR / f"{known.algo}.yml"
    if config.is_file():
        defaults += ["-conf", str(config)]
    return [*defaults, *argv]


RESUME_SKIPS = frozenset({"trained_agent", "n_timesteps", "help"})
"""``args.yml`` keys that ``--resume`` sets itself (``-i`` the checkpoint, ``-n`` the steps
left) or that are no flag."""


def args_to_argv(args: dict[str, Any], parser: argparse.ArgumentParser) -> list[str]:
    """The flags that make ``parser`` give back ``args`` (an rl_zoo3 ``args.yml``), for every
    key that differs from the parser's default; keys in :data:`RESUME_SKIPS` and keys that are
    no flag of ``parser`` are left out."""
    argv: list[str] = []
    for action in parser._actions:
        key = action.dest
        if key in RESUME_SKIPS or key not in args or not action.option_strings:
            continue
        value, flag = args[key], action.option_strings[-1]
        if value == action.default:
            continue
        if isinstance(action, argparse._StoreTrueAction):
            argv.append(flag)
        elif isinstance(value, dict):  # rl_zoo3's StoreDict: key:value, the value eval'd
            argv += [flag, *(f"{k}:{v!r}" for k, v in value.items())]
        elif isinstance(value, list | tuple):
            argv += [flag, *map(str, value)]
        elif action.type is bool:  # argparse's bool("False") is True: only "" is False
            argv += [flag, "1" if value else ""]
        else:
            argv += [flag, str(value)]
    return argv


def resume_argv(run_dir: str, extra: list[str]) -> list[str]:
    """The rl_zoo3 arguments that continue the run in ``run_dir`` from its newest checkpoint:
    every flag of its saved ``args.yml``, ``-i`` the checkpoint, ``-n`` the steps left;
    ``extra`` flags come last, so they override."""
    found = glob.glob(os.path.join(run_dir, "*", "args.yml"))
    if not found:
        raise ConfigError(f"{run_dir} is not a reef-train run folder (no */args.yml in it)")
    args = load_run_yaml(found[0])
    if args.get("optimize_hyperparameters"):
        raise ConfigError(
            f"{run_dir} is an -optimize run: run the same command again, the study resumes "
            "from its storage"
        )
    final = os.path.join(run_dir, f"{args['env']}.zip")
    if os.path.exists(final):
        raise RunFinished(f"{run_dir} has finished (final model {final}): nothing to resume")
    config = load_run_yaml(os.path.join(os.path.dirname(found[0]), "config.yml"))
    total = int(args["n_timesteps"]) if int(args["n_timesteps"]) > 0 else int(config["n_timesteps"])
    checkpoint, done = latest_checkpoint(run_dir)
    if done >= total:  # stopped after its last checkpoint, before the final save
        keep_buffer = bool(args.get("save_replay_buffer")) and args["algo"] != "moe"
        normalize = bool(config.get("normalize"))
        finish_from_checkpoint(run_dir, checkpoint, args["env"], keep_buffer, normalize)
        raise RunFinished(f"{run_dir} had reached its {total} steps: finished from {checkpoint}")
    argv = [*args_to_argv(args, zoo_parser()), "-i", checkpoint, "-n", str(total - done)]
    print(f"Resuming {run_dir} from {checkpoint} ({done} of {total} steps done)")
    return [*argv, *extra]


def _check_argv(argv: list[str]) -> None:
    """Refuse a ``-n``/``--n-timesteps`` (abbreviated or not) that is not positive, or a
    ``key:value`` flag whose value does not evaluate."""
    parser = zoo_parser()
    parser.set_defaults(n_timesteps=None)
    steps = parser.parse_known_args(argv)[0].n_timesteps
    if steps is not None and steps <= 0:
        raise ConfigError(f"-n/--n-timesteps must be a positive number of steps, got {steps}")


def main(argv: list[str] | None = None) -> int:
    """Run ``reef-train``; return the exit status (see the module docstring)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--resume", metavar="RUN_DIR")
    ours, rest = pre.parse_known_args(argv)
    if _has(rest, "-h", "--help"):
        print(__doc__)
    managers: list[ReefExperimentManager] = []

    def make_manager(*args: Any, **kwargs: Any) -> ReefExperimentManager:
        manager = ReefExperimentManager(*args, resume_dir=ours.resume, **kwargs)
        managers.append(manager)
        return manager

    import rl_zoo3.train

    try:
        _check_argv(rest)
        if ours.resume:
            rest = resume_argv(ours.resume, rest)
        sys.argv = ["reef-train", *with_defaults(_absolute_conf(rest))]
        original = rl_zoo3.train.ExperimentManager
        rl_zoo3.train.ExperimentManager = make_manager  # type: ignore[misc,assignment]
        try:
            rl_zoo3.train.train()
        finally:
            rl_zoo3.train.ExperimentManager = original  # type: ignore[misc]
    except RunFinished as done:
        print(f"reef-train: {done}")
        return 0
    except OSError as error:  # a folder it cannot write: read-only, a file, a full disk
        where = f"{error.filename}: " if error.filename else ""
        print(f"reef-train: error: cannot write {where}{error.strerror or error}", file=sys.stderr)
        return 2
    except (ConfigError, ValueError) as error:
        print(f"reef-train: error: {error}", file=sys.stderr)
        return 2
    if managers and managers[0].interrupted is not None:
        return 128 + int(managers[0].interrupted)
    return 0


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["args_to_argv", "load_run_yaml", "main", "resume_argv", "with_defaults", "zoo_parser"]
