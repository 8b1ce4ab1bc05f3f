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
from pathlib import Path
from typing import Any

import yaml

from reef_sb3.zoo.experiment import ConfigError, ReefExperimentManager, latest_checkpoint

CONFIG_DIR = Path(__file__).resolve().parents[2] / "zoo_configs"
"""The repository's ``zoo_configs/`` (rl_zoo3 YAML per algorithm, keyed by env id)."""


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


def _has(argv: list[str], *flags: str) -> bool:
    return any(a in flags or any(a.startswith(f + "=") for f in flags) for a in argv)


def _value(argv: list[str], *flags: str) -> str | None:
    for i, a in enumerate(argv):
        if a in flags and i + 1 < len(argv):
            return argv[i + 1]
        for f in flags:
            if a.startswith(f + "="):
                return a.split("=", 1)[1]
    return None


def with_defaults(argv: list[str]) -> list[str]:
    """``argv`` with reef-train's defaults added where the user gave none."""
    argv = list(argv)
    if not _has(argv, "--gym-packages"):
        argv += ["--gym-packages", "reef_sb3"]
    algo = _value(argv, "--algo")
    config = CONFIG_DIR / f"{algo}.yml"
    if algo and not _has(argv, "-conf", "--conf-file") and config.is_file():
        argv += ["-conf", str(config)]
    if not _has(argv, "--num-threads"):
        argv += ["--num-threads", "1"]
    if not _has(argv, "--eval-freq"):
        argv += ["--eval-freq", "-1"]
    if not _has(argv, "--save-replay-buffer"):
        argv += ["--save-replay-buffer"]
    return argv


def load_run_yaml(path: str) -> dict[str, Any]:
    """A run's ``config.yml`` or ``args.yml`` as a dict (rl_zoo3 writes them with Python
    objects such as OrderedDicts, so they need yaml's unsafe loader: load only your own)."""
    with open(path, encoding="utf-8") as f:
        return dict(yaml.load(f, Loader=yaml.UnsafeLoader) or {})


def resume_argv(run_dir: str, extra: list[str]) -> list[str]:
    """The rl_zoo3 arguments that continue the run in ``run_dir`` from its newest checkpoint
    (its saved ``args.yml``, ``-i`` the checkpoint, ``-n`` the steps left); ``extra`` flags
    come last, so they override."""
    found = glob.glob(os.path.join(run_dir, "*", "args.yml"))
    if not found:
        raise ConfigError(f"{run_dir} is not a reef-train run folder (no */args.yml in it)")
    args = load_run_yaml(found[0])
    final = os.path.join(run_dir, f"{args['env']}.zip")
    if os.path.exists(final):
        raise RunFinished(f"{run_dir} has finished (final model {final}): nothing to resume")
    config = load_run_yaml(os.path.join(os.path.dirname(found[0]), "config.yml"))
    total = int(args["n_timesteps"]) if int(args["n_timesteps"]) > 0 else int(config["n_timesteps"])
    checkpoint, done = latest_checkpoint(run_dir)
    argv = [
        "--algo", args["algo"], "--env", args["env"], "--seed", str(args["seed"]),
        "-f", args["log_folder"], "--eval-freq", str(args["eval_freq"]),
        "--eval-episodes", str(args["eval_episodes"]), "--vec-env", args["vec_env"],
        "--device", args["device"], "--num-threads", str(args["num_threads"]),
        "--verbose", str(args["verbose"]), "--save-freq", str(args["save_freq"]),
        "-i", checkpoint, "-n", str(total - done),
    ]  # fmt: skip
    if args.get("conf_file"):
        argv += ["-conf", args["conf_file"]]
    if args.get("tensorboard_log"):
        argv += ["-tb", args["tensorboard_log"]]
    if args.get("gym_packages"):
        argv += ["--gym-packages", *args["gym_packages"]]
    for flag, key in (("-params", "hyperparams"), ("--env-kwargs", "env_kwargs")):
        if args.get(key):
            argv += [flag, *(f"{k}:{v!r}" for k, v in dict(args[key]).items())]
    if args.get("save_replay_buffer"):
        argv += ["--save-replay-buffer"]
    if args.get("progress"):
        argv += ["-P"]
    print(f"Resuming {run_dir} from {checkpoint} ({done} of {total} steps done)")
    return [*argv, *extra]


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
        steps = _value(rest, "-n", "--n-timesteps")
        if steps is not None and not (steps.lstrip("+").isdigit() and int(steps) > 0):
            raise ConfigError(f"-n/--n-timesteps must be a positive number of steps, got {steps}")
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
    except (ConfigError, ValueError, FileExistsError) as error:
        print(f"reef-train: error: {error}", file=sys.stderr)
        return 2
    if managers and managers[0].interrupted is not None:
        return 128 + int(managers[0].interrupted)
    return 0


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["load_run_yaml", "main", "resume_argv", "with_defaults"]
