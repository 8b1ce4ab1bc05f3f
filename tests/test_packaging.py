"""A wheel install (``pip install .``, not editable) carries everything the commands need: the
zoo configs and the task sets are package data, and ``reef-train``, ``reef-enjoy`` and
``reef-experiment`` run from it, away from the repository."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ENV = "ReefGrid-Fixed-v0"
TOP_LEVEL_NOT_SOURCE = {".git", ".venv", "build", "experiments", "runs", "logs", "docs",
                        "notebooks"}  # fmt: skip
"""Folders of the repository's root that the wheel does not need (results, runs, the venv)."""


def not_source(folder: str, names: list[str]) -> set[str]:
    """``shutil.copytree``'s ``ignore``: the root's :data:`TOP_LEVEL_NOT_SOURCE`, caches and
    egg-info everywhere."""
    skipped = {n for n in names if n == "__pycache__" or n.endswith(".egg-info")}
    return skipped | (TOP_LEVEL_NOT_SOURCE & set(names) if Path(folder) == REPO else set())


def run(command: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"{command}\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    return done


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """The package built as a wheel and installed into a folder of its own (its dependencies
    are this environment's); commands run with that folder first on the path."""
    root = tmp_path_factory.mktemp("wheel")
    source = root / "source"  # built from a copy: setuptools writes build/ into the source
    shutil.copytree(REPO, source, ignore=not_source)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    build = pip + ["wheel", "--no-deps", "--no-build-isolation", "-w", str(root / "dist")]
    run([*build, str(source)], root, dict(os.environ))
    (wheel,) = (root / "dist").glob("reef_sb3-*.whl")
    site = root / "site"
    run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], root, dict(os.environ))
    env = {**os.environ, "PYTHONPATH": str(site)}
    return site, env


def test_the_wheel_holds_the_configs_and_task_sets(installed, tmp_path):
    site, env = installed
    code = (
        "import reef_sb3, reef_sb3.envs, reef_sb3.zoo_configs as z, reef_sb3.tasks as t; "
        "print(reef_sb3.__file__); print(z.CONFIG_DIR); print(t.available_task_sets())"
    )
    lines = run([sys.executable, "-c", code], tmp_path, env).stdout.splitlines()[-3:]
    package, configs, sets = lines
    assert Path(package).is_relative_to(site) and Path(configs).is_relative_to(site)
    for name in ("ddqn.yml", "moe.yml", "dqn.yml", "quick/ddqn.yml", "quick/moe.yml"):
        assert (Path(configs) / name).is_file(), name
    assert "reef_grid/train" in sets and "reef_auv/test" in sets
    # every package of the repository is in the wheel (setup.cfg lists them one by one)
    packages = {p.parent.relative_to(REPO) for p in (REPO / "reef_sb3").rglob("__init__.py")}
    missing = [str(p) for p in packages if not (site / p / "__init__.py").is_file()]
    assert not missing, f"packages missing from setup.cfg: {missing}"


def test_the_commands_run_from_the_wheel(installed, tmp_path):
    site, env = installed
    scripts = site / "bin"
    # the package's default config (zoo_configs/ddqn.yml from the wheel), a tiny budget
    train = run(
        [str(scripts / "reef-train"), "--algo", "ddqn", "--env", ENV, "-n", "300", "-f", "logs"],
        tmp_path,
        env,
    )
    assert str(site / "reef_sb3" / "zoo_configs" / "ddqn.yml") in train.stdout
    run_dir = tmp_path / "logs" / "ddqn" / f"{ENV}_1"
    assert (run_dir / f"{ENV}.zip").is_file() and (run_dir / "results.npz").is_file()
    enjoy = run([str(scripts / "reef-enjoy"), "--algo", "ddqn", "--env", ENV, "-f", "logs"],
                tmp_path, env)  # fmt: skip
    assert "red" in enjoy.stdout  # the per-task table names the train tasks
    experiment = [
        str(scripts / "reef-experiment"), "run", "minigrid-fixed", "--preset", "quick",
        "--steps", "300", "--seeds", "1", "--methods", "cddqn", "--eval-freq", "150",
        "--episodes", "1", "--out", "exp", "--no-progress",
    ]  # fmt: skip
    assert "1 done" in run(experiment, tmp_path, env).stdout
    assert list((tmp_path / "exp" / "runs" / "cddqn" / "seed_0").glob("**/results.npz"))
