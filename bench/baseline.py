"""Today's pipeline beside the new one: the package at a past commit, run in a subprocess.

The issue's goals are stated against *today's* code, the package at :data:`BASELINE_COMMIT`
(the last commit before the fast-pipeline work). The per-part benchmarks run their "old path"
on the *new* ``ReefAUV-v0``, which is itself faster now, so they understate the gains. Two
packages named ``reef_sb3`` cannot live in one process, so:

* :func:`materialise` writes the package at the commit into a temporary folder with
  ``git archive <commit> reef_sb3 envs``, laid out as the installed package is (setup.cfg's
  ``package_dir`` maps the top-level ``envs/`` to ``reef_sb3.envs``: here a symlink
  ``reef_sb3/envs -> envs``; no source is changed);
* :class:`Baseline` runs this module in a ``python -I`` subprocess (isolated: no ``PYTHON*``
  variables, no user site, no current folder on ``sys.path``) with the temporary folder first
  on ``sys.path``; the venv's other packages are the same for both. It checks that
  ``reef_sb3`` and ``reef_sb3.envs`` are imported from the temporary folder (the editable
  install's finder comes after ``sys.path``) and then serves measurement requests, one JSON
  line each way;
* the same measurement functions (:data:`SNIPPETS`, written against the API both versions
  share) run in this process on the new package.

Old (subprocess) and new (this process) runs alternate, and each figure is the best of its
repeats: the machine is shared and noisy, so load hurts both sides alike. Settings are the
same on both sides; each side builds its own policies with its own envs (the AUV context
space's ``c_z`` bound changed from ±5 to ±0.5 m/s, so one side's model does not fit the
other's env):

1. ``ReefAUV-v0`` step, random actions, resets included [µs/step];
2. the paper's AUV evaluation protocol: ``MultiTaskEvaluator`` on ``reef_auv/train`` +
   ``reef_auv/test`` (37 tasks) with an untrained cDDQN 2 × 128 (``DDQN("MlpPolicy",
   ContextObservation(gym.make("ReefAUV-v0", tasks="reef_auv/train")), seed=0)``); today's
   evaluator plays one episode at a time with SB3's ``evaluate_policy``, the new one batches
   them [s per evaluation, env steps/s]. Goal: ≥ 5×;
3. 20 AUV experts with ``train_experts("ddqn", ...)``: today's sequential SB3 learners in
   lock-step chunks against the new batched trainer, aggregate env steps/s after
   ``learning_starts`` (paper expert settings: 2 × 128, batch 64, ``train_freq`` 4, buffer
   capped to the budget); in quick mode today's rate (sequential learners, one at a time) is
   measured on 4 of the 20. Goal: ≥ 4×;
4. cDDQN training env steps/s after ``learning_starts`` 1000 (one context-wrapped env, batch
   64, ``train_freq`` 4): today's ``reef_sb3.DDQN`` against the new lean one on
   ``ReefAUV-v0`` (2 × 128) and ``ReefGrid-Fixed-v0`` (2 × 32), and SB3's ``DQN`` on both
   sides for reference. The issue's goal: ≥ 2× SB3 ``DQN`` (here: on today's env).

Usage: ``python bench/baseline.py [--quick] [--commit f07d6d2]`` (also part ``today`` of
``bench/pipeline_speed.py``); ``measure(quick)`` returns the rows (``name``, ``value``,
``unit``, ``reference``, ``ratio``, ``goal``).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

BASELINE_COMMIT = "f07d6d2"
"""Today's code: the last commit before the fast-pipeline work."""

AUV_SPLITS = ("reef_auv/train", "reef_auv/test")
VEC_GOAL = 3.0
EVAL_GOAL = 5.0
EXPERTS_GOAL = 4.0
LEARNER_GOAL = 2.0
LEARNER_ENVS: dict[str, tuple[str, list[int]]] = {
    "ReefAUV-v0": ("reef_auv/train", [128, 128]),
    "ReefGrid-Fixed-v0": ("reef_grid/train", [32, 32]),
}
"""Learner benchmark envs: env id -> (training task set, hidden layers)."""
LEARNER_STARTS = 1000


# -- the package at a commit ------------------------------------------------------------------
def materialise(commit: str, dest: str | os.PathLike[str], repo: Path = REPO) -> Path:
    """Write the package ``reef_sb3`` at ``commit`` of ``repo`` into ``dest``, importable as
    ``reef_sb3`` with ``dest`` on ``sys.path``.

    ``git archive <commit> reef_sb3 envs`` is extracted into ``dest``; ``reef_sb3/envs`` is
    then a symlink to that commit's top-level ``envs/`` (setup.cfg's ``package_dir``).

    :return: ``dest`` as a resolved path.
    :raises RuntimeError: ``git archive`` failed (e.g. an unknown commit), or the archive's
        ``reef_sb3`` already has an ``envs`` entry.
    """
    dest = Path(dest).resolve()
    archive = subprocess.run(
        ["git", "-C", str(repo), "archive", "--format=tar", commit, "reef_sb3", "envs"],
        capture_output=True,
    )  # fmt: skip
    if archive.returncode != 0:
        raise RuntimeError(
            f"git archive of {commit!r} failed: {archive.stderr.decode(errors='replace')}"
        )
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        tar.extractall(dest, filter="data")
    link = dest / "reef_sb3" / "envs"
    if link.exists() or link.is_symlink():
        raise RuntimeError(f"{commit}: reef_sb3/envs exists in the archive; expected envs/ only")
    link.symlink_to(dest / "envs", target_is_directory=True)
    return dest


_BOOT = (
    "import sys; sys.path[:0] = [sys.argv[1], sys.argv[2]]; "
    "import baseline; baseline.serve(sys.argv[1])"
)
"""The subprocess's program: the package folder and ``bench/`` first on ``sys.path``."""


class Baseline:
    """The package at ``commit`` in a ``python -I`` subprocess that runs :data:`SNIPPETS`.

    Use as a context manager; :meth:`call` runs one snippet there and returns its result.
    The subprocess's stdout and stderr (warnings, prints) go to a log file in the temporary
    folder; its tail is shown if a call fails.

    :param commit: the commit to materialise (:func:`materialise`).
    """

    def __init__(self, commit: str = BASELINE_COMMIT) -> None:
        self.commit = commit
        self._tmp = tempfile.TemporaryDirectory(prefix=f"reef_sb3_{commit}_")
        self.root = materialise(commit, self._tmp.name)
        self._log_path = self.root / "worker.log"
        self._log = open(self._log_path, "wb")  # noqa: SIM115  (closed in close())
        env = dict(os.environ, OMP_NUM_THREADS="1")
        self._proc = subprocess.Popen(
            [sys.executable, "-I", "-c", _BOOT, str(self.root), str(HERE)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log, cwd=self.root,
            env=env, text=True, bufsize=1,
        )  # fmt: skip
        ready = self._read()
        self.module_file: str = ready["reef_sb3"]

    def _read(self) -> Any:
        line = self._proc.stdout.readline()  # type: ignore[union-attr]
        if not line:
            raise RuntimeError(f"the {self.commit} worker exited:\n{self._log_tail()}")
        reply = json.loads(line)
        if "error" in reply:
            raise RuntimeError(f"in the {self.commit} worker: {reply['error']}")
        return reply["ok"]

    def _log_tail(self, chars: int = 3000) -> str:
        self._log.flush()
        return self._log_path.read_text(errors="replace")[-chars:]

    def call(self, name: str, **kwargs: Any) -> Any:
        """Run ``SNIPPETS[name](**kwargs)`` in the subprocess and return its (JSON) result."""
        self._proc.stdin.write(json.dumps({"fn": name, "kwargs": kwargs}) + "\n")  # type: ignore[union-attr]
        self._proc.stdin.flush()  # type: ignore[union-attr]
        return self._read()

    def close(self) -> None:
        """Stop the subprocess and delete the temporary folder."""
        if self._proc.poll() is None:
            self._proc.stdin.close()  # type: ignore[union-attr]
            try:
                self._proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._proc.stdout.close()  # type: ignore[union-attr]
        self._log.close()
        self._tmp.cleanup()

    def __enter__(self) -> Baseline:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve(root: str) -> None:
    """The subprocess's loop: check the import, then answer one JSON request per line
    (``{"fn": name, "kwargs": {...}}`` -> ``{"ok": result}`` or ``{"error": traceback}``).
    Replies go to the original stdout; anything else printed goes to stderr."""
    out = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    try:
        import reef_sb3
        import reef_sb3.envs

        files = [reef_sb3.__file__, reef_sb3.envs.__file__]
        outside = [f for f in files if not str(f).startswith(root + os.sep)]
        if outside:
            raise ImportError(f"imported from outside {root}: {outside}")
        out.write(json.dumps({"ok": {"reef_sb3": reef_sb3.__file__}}) + "\n")
    except Exception:  # noqa: BLE001  (reported to the parent)
        out.write(json.dumps({"error": traceback.format_exc()}) + "\n")
        return
    for line in sys.stdin:
        request = json.loads(line)
        try:
            reply = {"ok": SNIPPETS[request["fn"]](**request["kwargs"])}
        except Exception:  # noqa: BLE001  (reported to the parent)
            reply = {"error": traceback.format_exc()}
        out.write(json.dumps(reply) + "\n")


# -- measurements (the same code on both sides) -----------------------------------------------
_CACHE: dict[tuple[Any, ...], Any] = {}
"""Objects built once per process (envs, evaluators, policies), kept across repeats."""


def _cached(key: tuple[Any, ...], build: Callable[[], Any]) -> Any:
    if key not in _CACHE:
        _CACHE[key] = build()
    return _CACHE[key]


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)


def env_step(steps: int) -> float:
    """Seconds per ``ReefAUVEnv(tasks="reef_auv/train").step`` under seeded random actions,
    resets included (the env is built and reset with seed 0 on the first call)."""
    from reef_sb3.envs import ReefAUVEnv

    def build() -> Any:
        env = ReefAUVEnv(tasks=AUV_SPLITS[0])
        env.reset(seed=0)
        return env

    env = _cached(("env_step",), build)
    actions = np.random.default_rng(0).integers(0, env.action_space.n, size=steps).tolist()
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return (time.perf_counter() - start) / steps


def vec_step(n_envs: int, steps: int) -> float:
    """Seconds per env step (per vehicle) of ``n_envs`` episode-monitored ``ReefAUV-v0``
    sub-envs on the first ``n_envs`` tasks of ``reef_auv/train`` (seed 0), random actions.

    The new package steps them in one :class:`reef_sb3.ReefAUVVecEnv`
    (:func:`reef_sb3.make_task_vec_env`); a package without it (today's) in SB3's
    ``DummyVecEnv`` of ``Monitor(gym.make("ReefAUV-v0", context=c))``.
    """
    import gymnasium as gym

    from reef_sb3 import task_set

    def build() -> Any:
        tasks = list(task_set(AUV_SPLITS[0]))[:n_envs]
        try:
            from reef_sb3 import make_task_vec_env
        except ImportError:  # today's package: one env per vehicle
            from stable_baselines3.common.monitor import Monitor
            from stable_baselines3.common.vec_env import DummyVecEnv

            venv = DummyVecEnv(
                [lambda c=t.context: Monitor(gym.make("ReefAUV-v0", context=c)) for t in tasks]
            )
            venv.seed(0)
        else:
            venv = make_task_vec_env("ReefAUV-v0", tasks, seed=0, wrapper=None)
        venv.reset()
        return venv

    venv = _cached(("vec_step", n_envs), build)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, venv.action_space.n, size=(steps, venv.num_envs))
    start = time.perf_counter()
    for row in actions:
        venv.step(row)
    return (time.perf_counter() - start) / (steps * venv.num_envs)


def evaluation(episodes: int) -> dict[str, float]:
    """One ``MultiTaskEvaluator.evaluate`` of the untrained cDDQN 2 × 128 (seed 0) on the 37
    AUV tasks, ``episodes`` per task; the evaluator and policy are built on the first call
    (that call's time includes the envs' construction).

    :return: ``{"seconds", "env_steps" (sum of episode lengths), "mean_length"}``.
    """
    import gymnasium as gym

    from reef_sb3 import DDQN, ContextObservation, MultiTaskEvaluator

    _one_thread()

    def build() -> dict[str, Any]:
        env = ContextObservation(gym.make("ReefAUV-v0", tasks=AUV_SPLITS[0]))
        model = DDQN(
            "MlpPolicy", env, policy_kwargs={"net_arch": [128, 128]}, buffer_size=1, seed=0,
            device="cpu",
        )  # fmt: skip
        env.close()
        evaluator = MultiTaskEvaluator("ReefAUV-v0", *AUV_SPLITS, n_eval_episodes=episodes)
        return {"model": model, "evaluator": evaluator, "calls": 0}

    state = _cached(("evaluation", episodes), build)
    state["calls"] += 1
    start = time.perf_counter()
    result = state["evaluator"].evaluate(state["model"], timesteps=state["calls"])
    seconds = time.perf_counter() - start
    lengths = np.asarray(result["lengths"])
    return {
        "seconds": seconds,
        "env_steps": int(lengths.sum()),
        "mean_length": float(lengths.mean()),
    }


def experts_hyperparams(learning_starts: int) -> dict[str, Any]:
    """The AUV experts' settings (zoo_configs/moe.yml) with a shorter ``learning_starts``;
    ``train_experts`` caps the buffer to the per-expert budget."""
    return {
        "learning_rate": 3e-4,
        "buffer_size": 250_000,
        "learning_starts": learning_starts,
        "batch_size": 64,
        "gamma": 0.99,
        "train_freq": 4,
        "target_update_interval": 1000,
        "exploration_fraction": 0.1,
        "exploration_final_eps": 0.1,
        "policy_kwargs": {"net_arch": [128, 128]},
        "device": "cpu",
    }


def experts(n_experts: int, learning_starts: int, steps: int) -> dict[str, float]:
    """``train_experts("ddqn", "ReefAUV-v0", <the first n_experts reef_auv/train tasks>,
    learning_starts + steps)`` with ``chunk_steps = learning_starts``, timed from the chunk
    that ends at ``learning_starts`` to the last one (``on_chunk`` marks the times).

    :return: ``{"seconds", "env_steps"}`` (``n_experts * steps``: all experts together).
    """
    from reef_sb3 import task_set, train_experts

    _one_thread()
    if steps % learning_starts:
        raise ValueError(f"steps ({steps}) must be a multiple of learning_starts")
    tasks = list(task_set(AUV_SPLITS[0]))[:n_experts]
    marks: dict[int, float] = {}

    def on_chunk(_moe: Any, steps_per_policy: int) -> None:
        marks[int(steps_per_policy)] = time.perf_counter()

    train_experts(
        "ddqn", "ReefAUV-v0", tasks, learning_starts + steps,
        hyperparams=experts_hyperparams(learning_starts), chunk_steps=learning_starts, seed=0,
        on_chunk=on_chunk,
    )  # fmt: skip
    seconds = marks[learning_starts + steps] - marks[learning_starts]
    return {"seconds": seconds, "env_steps": len(tasks) * steps}


def learner(algo: str, env_id: str, steps: int) -> float:
    """Training env steps/s of ``algo`` (``"ddqn"``: ``reef_sb3.DDQN``, ``"dqn"``: SB3's
    ``DQN``) on one context-wrapped ``env_id`` (:data:`LEARNER_ENVS`), over the ``steps``
    steps after ``learning_starts`` (:data:`LEARNER_STARTS`); the zoo's cDDQN settings."""
    import gymnasium as gym
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    from reef_sb3 import DDQN, ContextObservation

    _one_thread()
    cls = {"ddqn": DDQN, "dqn": DQN}[algo]
    tasks, net_arch = LEARNER_ENVS[env_id]
    total = LEARNER_STARTS + steps
    model = cls(
        "MlpPolicy", ContextObservation(gym.make(env_id, tasks=tasks)), learning_rate=3e-4,
        buffer_size=max(total, 10_000), learning_starts=LEARNER_STARTS, batch_size=64,
        train_freq=4, target_update_interval=1000, exploration_fraction=0.1,
        exploration_final_eps=0.1, policy_kwargs={"net_arch": net_arch}, seed=0, device="cpu",
    )  # fmt: skip

    class Clock(BaseCallback):
        started_at: float | None = None

        def _on_step(self) -> bool:
            if self.started_at is None and self.num_timesteps >= LEARNER_STARTS:
                self.started_at = time.perf_counter()
            return True

    clock = Clock()
    model.learn(total, callback=clock)
    elapsed = time.perf_counter() - clock.started_at  # type: ignore[operator]
    model.env.close()  # type: ignore[union-attr]
    return (model.num_timesteps - LEARNER_STARTS) / elapsed


def release() -> None:
    """Close and forget the objects :func:`env_step` and :func:`evaluation` built."""
    for value in _CACHE.values():
        closable = value["evaluator"] if isinstance(value, dict) else value
        closable.close()
    _CACHE.clear()


SNIPPETS: dict[str, Callable[..., Any]] = {
    "env_step": env_step,
    "vec_step": vec_step,
    "evaluation": evaluation,
    "experts": experts,
    "learner": learner,
    "release": release,
}
"""The measurements, by name, run on either side."""


# -- the comparison ---------------------------------------------------------------------------
def _alternate(
    old: Baseline, name: str, repeats: int, key: Callable[[Any], float], **kwargs: Any
) -> tuple[Any, Any]:
    """Run snippet ``name`` old, new, old, new, ...; the best (smallest ``key``) of each."""
    best_old = best_new = None
    for _ in range(repeats):
        result = old.call(name, **kwargs)
        if best_old is None or key(result) < key(best_old):
            best_old = result
        result = SNIPPETS[name](**kwargs)
        if best_new is None or key(result) < key(best_new):
            best_new = result
    return best_old, best_new


def _verdict(ratio: float, goal: float) -> str:
    return f">= {goal:g} ({'ok' if ratio >= goal else 'MISSED'})"


def measure(quick: bool = False, commit: str = BASELINE_COMMIT) -> list[dict[str, Any]]:
    """Today's package (``commit``, in a subprocess) against the new one (this process).

    :param quick: shorter runs and fewer repeats (about 1 min instead of about 4).
    :return: rows with ``name``, ``value`` (the new path), ``unit``, ``reference`` (today's
        path, measured alongside), ``ratio`` (the speed-up, new over today) and ``goal``.
    """
    _one_thread()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    rows: list[dict[str, Any]] = []
    today = f"today ({commit})"
    with Baseline(commit) as old:
        # 1. the single env
        steps = 1000 if quick else 3000
        old_s, new_s = _alternate(old, "env_step", 3, float, steps=steps)
        rows.append({
            "name": "ReefAUV-v0 step (random actions)", "value": new_s * 1e6, "unit": "us",
            "reference": f"{today}: {old_s * 1e6:.0f} us", "ratio": old_s / new_s, "goal": "",
        })  # fmt: skip

        # 1b. 20 vehicles: batched in one world (new) against 20 of today's envs
        old_v, new_v = _alternate(old, "vec_step", 3, float, n_envs=20, steps=steps // 5)
        ratio = old_v / new_v
        rows.append({
            "name": "20 AUV vehicles, per env step", "value": new_v * 1e6, "unit": "us",
            "reference": f"{today}: {old_v * 1e6:.0f} us (DummyVecEnv of 20 ReefAUV-v0)",
            "ratio": ratio, "goal": _verdict(ratio, VEC_GOAL),
        })  # fmt: skip

        # 2. the paper's AUV evaluation protocol
        episodes = 3 if quick else 25
        repeats = 3 if quick else 2  # the first evaluation also builds the envs
        old_e, new_e = _alternate(
            old, "evaluation", repeats, lambda r: r["seconds"], episodes=episodes
        )
        protocol = f"37 tasks x {episodes} episodes" + (" (quick; paper: 25)" if quick else "")
        ratio = old_e["seconds"] / new_e["seconds"]
        rows.append({
            "name": "AUV evaluation, untrained cDDQN 2x128", "value": new_e["seconds"],
            "unit": "s/eval",
            "reference": f"{today}: {old_e['seconds']:.1f} s; {protocol}, best of {repeats}",
            "ratio": ratio, "goal": _verdict(ratio, EVAL_GOAL),
        })  # fmt: skip
        old_rate = old_e["env_steps"] / old_e["seconds"]
        new_rate = new_e["env_steps"] / new_e["seconds"]
        old.call("release")
        release()
        rows.append({
            "name": "AUV evaluation: env steps/s", "value": new_rate, "unit": "steps/s",
            "reference": f"{today}: {old_rate:,.0f} steps/s; mean episode "
            f"{new_e['mean_length']:.0f} (today {old_e['mean_length']:.0f}) steps",
            "ratio": new_rate / old_rate, "goal": "",
        })  # fmt: skip

        # 3. 20 AUV experts
        starts, steps = 500, 2000
        # sequential learners run one at a time: in quick mode today's rate is measured on a
        # few of the 20 experts
        n_old, repeats = (4, 1) if quick else (20, 2)
        old_rate = new_rate = 0.0
        for _ in range(repeats):
            x = old.call("experts", n_experts=n_old, learning_starts=starts, steps=steps)
            old_rate = max(old_rate, x["env_steps"] / x["seconds"])
            x = experts(n_experts=20, learning_starts=starts, steps=steps)
            new_rate = max(new_rate, x["env_steps"] / x["seconds"])
        ratio = new_rate / old_rate
        subset = f" (sequential: {n_old} of the 20 measured)" if n_old < 20 else ""
        rows.append({
            "name": "20 AUV experts (train_experts): aggregate steps/s", "value": new_rate,
            "unit": "steps/s",
            "reference": f"{today}: {old_rate:,.0f} steps/s{subset}; {steps} steps/expert "
            f"after learning_starts {starts}, best of {repeats}",
            "ratio": ratio, "goal": _verdict(ratio, EXPERTS_GOAL),
        })  # fmt: skip

        # 4. the cDDQN learner, and SB3's DQN, on both sides
        for env_id, (_, net_arch) in LEARNER_ENVS.items():
            grid = env_id.startswith("ReefGrid")
            steps = (3000 if grid else 1500) if quick else (8000 if grid else 4000)
            repeats = 2 if quick else 3
            speed: dict[tuple[str, str], float] = {}
            for _ in range(repeats):
                for algo in ("dqn", "ddqn"):
                    for side in ("old", "new"):
                        kwargs = {"algo": algo, "env_id": env_id, "steps": steps}
                        sps = old.call("learner", **kwargs) if side == "old" else learner(**kwargs)
                        speed[side, algo] = max(speed.get((side, algo), 0.0), sps)
            arch = "x".join(map(str, net_arch))
            label = f"{env_id} ({arch})"
            new_ddqn = speed["new", "ddqn"]
            ratio = new_ddqn / speed["old", "dqn"]
            rows += [
                {
                    "name": f"DDQN training steps/s, {label}", "value": new_ddqn,
                    "unit": "steps/s",
                    "reference": f"{today} DDQN: {speed['old', 'ddqn']:,.0f} steps/s; "
                    f"{steps} steps after {LEARNER_STARTS}, best of {repeats}",
                    "ratio": new_ddqn / speed["old", "ddqn"], "goal": "",
                },
                {
                    "name": f"DDQN vs today's SB3 DQN, {label}", "value": new_ddqn,
                    "unit": "steps/s",
                    "reference": f"{today} SB3 DQN: {speed['old', 'dqn']:,.0f} steps/s",
                    "ratio": ratio, "goal": _verdict(ratio, LEARNER_GOAL),
                },
                {
                    "name": f"SB3 DQN training steps/s, {label}", "value": speed["new", "dqn"],
                    "unit": "steps/s",
                    "reference": f"{today} SB3 DQN: {speed['old', 'dqn']:,.0f} steps/s "
                    "(the env's share)",
                    "ratio": speed["new", "dqn"] / speed["old", "dqn"], "goal": "",
                },
            ]  # fmt: skip
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs, fewer repeats")
    parser.add_argument("--commit", default=BASELINE_COMMIT, help="today's commit")
    args = parser.parse_args()
    from pipeline_speed import print_rows  # bench/ is sys.path[0]

    start = time.perf_counter()
    rows = measure(quick=args.quick, commit=args.commit)
    print_rows(f"today ({args.commit}) vs new", rows)
    print(f"\n({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
