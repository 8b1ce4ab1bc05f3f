"""On-board cost of the exported policies: cDDQN against the 20-expert MoE on ``ReefAUV-v0``.

For each policy and runtime -- onnxruntime (the ``.onnx`` file, a bare ``InferenceSession``),
onnxruntime through :class:`reef_sb3.deploy.OnboardPolicy` (its input checks included),
TorchScript (the ``.pt`` file) and SB3 (``predict(deterministic=True)`` of the model file) --
it prints, as a markdown table:

- parameters (the acting networks: cDDQN's ``q_net``, the experts' summed) and the file size;
- peak RAM of a fresh process that only imports the runtime, loads the file and runs 200
  actions (its ``VmHWM``, see :func:`peak_ram_mib`; SB3's process imports ``reef_sb3`` and
  loads with a 1-transition replay buffer, as ``reef-enjoy`` does);
- p50 and p99 latency of one action (batch 1) on one thread (``torch.set_num_threads(1)``,
  onnxruntime ``intra_op_num_threads=1``), over real observations of episodes on every train
  and test task (so the MoE dispatches to every expert), the runtimes interleaved in rounds;
  and both relative to SB3's ``predict`` in the same process.

Then the MoE/cDDQN size ratios of the exported files (the paper's "20x smaller") and whether
cDDQN meets the goal of <= 20 us p50 with onnxruntime.

Without run folders it uses untrained networks of the zoo configs' shapes
(``zoo_configs/ddqn.yml`` and ``zoo_configs/moe.yml``, ``ReefAUV-v0``: 2 x 128 units, one
expert per task of ``reef_auv/train``); with ``--cddqn RUN_DIR --moe RUN_DIR`` the trained
ones (``--allow-unverified`` for a mixture saved before artefacts had checksums)::

    python bench/onboard.py
    python bench/onboard.py --cddqn experiments/auv-paper/runs/cddqn/seed_0/ddqn/ReefAUV-v0_1 \\
        --moe experiments/auv-paper/runs/moe/seed_0/moe/ReefAUV-v0_1 --allow-unverified
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import onnxruntime as ort
import torch as th
import yaml

import reef_sb3
from reef_sb3 import (
    DDQN,
    ContextObservation,
    MixtureOfExperts,
    ReefAUVVecEnv,
    VecContextObservation,
)
from reef_sb3.deploy import OnboardPolicy, export_policy
from reef_sb3.deploy.run import load_run
from reef_sb3.tasks import task_set
from reef_sb3.zoo_configs import CONFIG_DIR

ENV_ID = "ReefAUV-v0"
GOAL_US = 20.0
"""cDDQN's goal: p50 latency of one action with onnxruntime on one thread [us]."""
RAM_ACTIONS = 200

# The child processes of the RAM column: argv = [-c, file, observations.npy, flags...] with the
# flags "moe" (the file is a mixture artefact) and "unverified" (--allow-unverified).
_RAM_PRELUDE = "import sys\nimport numpy as np\nobs = np.load(sys.argv[2])\n"
_RAM_EPILOGUE = """with open("/proc/self/status") as fh:
    print(next(line.split()[1] for line in fh if line.startswith("VmHWM:")))
"""
_RAM_CHILDREN = {
    "onnxruntime": """import onnxruntime as ort
options = ort.SessionOptions()
options.intra_op_num_threads = options.inter_op_num_threads = 1
session = ort.InferenceSession(sys.argv[1], options, providers=["CPUExecutionProvider"])
for row in obs:
    session.run(None, {"obs": row[None]})
""",
    "TorchScript": """import torch
torch.set_num_threads(1)
module = torch.jit.load(sys.argv[1])
with torch.inference_mode():
    for row in obs:
        module(torch.from_numpy(row[None]))
""",
    "SB3": """import torch
torch.set_num_threads(1)
import reef_sb3
custom = {"buffer_size": 1}
if "moe" in sys.argv[3:]:
    unverified = "unverified" in sys.argv[3:]
    model = reef_sb3.MixtureOfExperts.load(
        sys.argv[1], device="cpu", custom_objects=custom, allow_unverified=unverified
    )
else:
    model = reef_sb3.DDQN.load(sys.argv[1], device="cpu", custom_objects=custom, buffer_size=1)
for row in obs:
    model.predict(row, deterministic=True)
""",
}


# --------------------------------------------------------------------------------------------
# The policies
# --------------------------------------------------------------------------------------------
def zoo_entry(algo: str) -> dict[str, Any]:
    """The ``ReefAUV-v0`` entry of ``zoo_configs/<algo>.yml``, with its ``policy_kwargs``
    string (rl_zoo3's ``"dict(...)"``) read as literals."""
    with open(CONFIG_DIR / f"{algo}.yml", encoding="utf-8") as fh:
        entry = dict(yaml.safe_load(fh)[ENV_ID])
    call = ast.parse(entry["policy_kwargs"], mode="eval").body
    if not (isinstance(call, ast.Call) and getattr(call.func, "id", None) == "dict"):
        raise ValueError(f"zoo_configs/{algo}.yml: policy_kwargs is not dict(...)")
    entry["policy_kwargs"] = {kw.arg: ast.literal_eval(kw.value) for kw in call.keywords}
    return entry


def untrained(algo: str, folder: Path) -> tuple[Any, gym.Env, str]:
    """``(model, env, model file)``: an untrained cDDQN or MoE of the zoo config's shapes."""
    entry = zoo_entry("ddqn" if algo == "cddqn" else "moe")
    env = ContextObservation(gym.make(ENV_ID, **entry["env_kwargs"]))

    def ddqn(seed: int) -> DDQN:
        kwargs = {"policy_kwargs": entry["policy_kwargs"], "buffer_size": 1, "device": "cpu"}
        return DDQN(entry["policy"], env, seed=seed, **kwargs)

    if algo == "cddqn":
        model: Any = ddqn(0)
    else:
        tasks = task_set(entry["env_kwargs"]["tasks"])
        model = MixtureOfExperts([(task, ddqn(i)) for i, task in enumerate(tasks)])
    path = folder / f"{algo}.zip"
    model.save(path)
    return model, env, str(path)


def observations(n: int, seed: int = 0) -> np.ndarray:
    """(n, 50) float32 observations of random-action episodes on every train and test task
    (``normalize_observation``, as the zoo configs)."""
    tasks = [*task_set("reef_auv/train"), *task_set("reef_auv/test")]
    venv = VecContextObservation(
        ReefAUVVecEnv(len(tasks), tasks=tasks, seed=seed, normalize_observation=True)
    )
    rng = np.random.default_rng(seed)
    batches = [venv.reset()]
    while sum(len(b) for b in batches) < n:
        batches.append(venv.step(rng.integers(0, 5, len(tasks)))[0])
    venv.close()
    return np.concatenate(batches)[:n].astype(np.float32)


# --------------------------------------------------------------------------------------------
# Measurements
# --------------------------------------------------------------------------------------------
def runners(files: dict[str, Path], model: Any) -> dict[str, Callable[[np.ndarray], Any]]:
    """One action (batch 1) of each runtime: ``row`` (50,) float32 -> action."""
    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    session = ort.InferenceSession(str(files["onnx"]), options, providers=["CPUExecutionProvider"])
    onboard = OnboardPolicy(files["onnx"], num_threads=1)
    module = th.jit.load(str(files["torchscript"]))

    def torchscript(row: np.ndarray) -> Any:
        with th.inference_mode():
            return module(th.from_numpy(row[None])).numpy()

    return {
        "onnxruntime": lambda row: session.run(None, {"obs": row[None]})[0],
        "onnxruntime + OnboardPolicy": onboard.predict,
        "TorchScript": torchscript,
        "SB3": lambda row: model.predict(row, deterministic=True)[0],
    }


def latencies(
    run: dict[str, Callable[[np.ndarray], Any]], obs: np.ndarray, calls: int, rounds: int = 10
) -> dict[str, np.ndarray]:
    """Per-call wall time [us] of each runtime: ``calls`` calls each, in ``rounds`` rounds
    that take the runtimes in turn (so that the machine's load falls on all alike), after a
    warm-up; call ``i`` acts on ``obs[i % len(obs)]``."""
    times: dict[str, list[float]] = {name: [] for name in run}
    per_round = max(calls // rounds, 1)
    clock = time.perf_counter_ns
    for act in run.values():  # warm-up
        for row in obs[:200]:
            act(row)
    for r in range(rounds):
        for name, act in run.items():
            out = times[name]
            for i in range(r * per_round, (r + 1) * per_round):
                row = obs[i % len(obs)]
                start = clock()
                act(row)
                out.append((clock() - start) / 1000.0)
    return {name: np.asarray(t) for name, t in times.items()}


def peak_ram_mib(runtime: str, path: Path, obs_file: Path, extra: list[str]) -> float:
    """Peak RSS [MiB] of a fresh process that loads ``path`` with ``runtime`` and runs
    :data:`RAM_ACTIONS` actions.

    The child reads its ``VmHWM`` (the peak RSS of its own address space) rather than
    ``ru_maxrss``: Linux carries ``ru_maxrss`` over ``exec``, so a child of this process
    would report this process's RSS (~700 MiB) whatever it loads.
    """
    code = _RAM_PRELUDE + _RAM_CHILDREN[runtime] + _RAM_EPILOGUE
    args = [sys.executable, "-c", code, str(path), str(obs_file), *extra]
    out = subprocess.run(args, capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1]) / 1024.0  # VmHWM is in kB


# --------------------------------------------------------------------------------------------
# Table
# --------------------------------------------------------------------------------------------
def measure(
    name: str, model: Any, env: gym.Env, model_file: str, out: Path, args: argparse.Namespace
) -> list[dict[str, Any]]:
    """Export ``model`` in both formats and measure each runtime: one row per runtime."""
    files = {"onnx": out / f"{name}.onnx", "torchscript": out / f"{name}.pt"}
    metas = [export_policy(model, env, path, fmt, source=model_file) for fmt, path in files.items()]
    obs = observations(args.observations)
    obs_file = out / "observations.npy"
    np.save(obs_file, obs[:RAM_ACTIONS])
    print(f"{name}: exported; timing {args.calls} calls per runtime", file=sys.stderr)
    times = latencies(runners(files, model), obs, args.calls)
    sb3_p50 = float(np.percentile(times["SB3"], 50))
    extra = ["unverified"] if args.allow_unverified else []
    extra += ["moe"] if isinstance(model, MixtureOfExperts) else []
    sources = {
        "onnxruntime": files["onnx"],
        "onnxruntime + OnboardPolicy": files["onnx"],
        "TorchScript": files["torchscript"],
        "SB3": Path(model_file),
    }
    ram = {rt: peak_ram_mib(rt, sources[rt], obs_file, extra) for rt in _RAM_CHILDREN}
    ram["onnxruntime + OnboardPolicy"] = float("nan")
    rows = []
    for runtime, t in times.items():
        p50 = float(np.percentile(t, 50))
        rows.append(
            {
                "policy": name,
                "runtime": runtime,
                "parameters": metas[0]["n_parameters"],
                "file": sources[runtime],
                "bytes": sources[runtime].stat().st_size,
                "ram": ram[runtime],
                "ram_ratio": ram[runtime] / ram["SB3"],
                "p50": p50,
                "p99": float(np.percentile(t, 99)),
                "ratio": p50 / sb3_p50,
            }
        )
    return rows


def _cell(value: float, fmt: str) -> str:
    return "--" if np.isnan(value) else format(value, fmt)


def table(rows: list[dict[str, Any]]) -> str:
    """The markdown table of :func:`measure`'s rows."""
    lines = [
        "| policy | runtime | parameters | file | size [KiB] | peak RAM [MiB] | RAM / SB3 "
        "| p50 [us] | p99 [us] | p50 / SB3 |",
        "|---|---|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['policy']} | {r['runtime']} | {r['parameters']:,} | {r['file'].suffix} "
            f"| {r['bytes'] / 1024:.1f} | {_cell(r['ram'], '.1f')} "
            f"| {_cell(r['ram_ratio'], '.2f')} | {r['p50']:.1f} | {r['p99']:.1f} "
            f"| {r['ratio']:.2f} |"
        )
    return "\n".join(lines)


def summary(rows: list[dict[str, Any]]) -> str:
    """The MoE/cDDQN size ratios and cDDQN's latency goal."""
    by = {(r["policy"], r["runtime"]): r for r in rows}
    ratio = {
        kind: by["MoE", runtime]["bytes"] / by["cDDQN", runtime]["bytes"]
        for kind, runtime in (
            ("ONNX", "onnxruntime"),
            ("TorchScript", "TorchScript"),
            ("SB3 zip", "SB3"),
        )
    }
    params = by["MoE", "SB3"]["parameters"] / by["cDDQN", "SB3"]["parameters"]
    p50 = by["cDDQN", "onnxruntime"]["p50"]
    sizes = ", ".join(f"{kind} file {value:.1f}x" for kind, value in ratio.items())
    verdict = "met" if p50 <= GOAL_US else "NOT met"
    return (
        f"MoE / cDDQN: parameters {params:.1f}x, {sizes}.\n"
        f"Goal cDDQN p50 <= {GOAL_US:.0f} us with onnxruntime on one thread: {verdict} "
        f"({p50:.1f} us)."
    )


def machine() -> str:
    """The CPU, its load and the library versions, for the record."""
    cpu = platform.processor() or platform.machine()
    if os.path.isfile("/proc/cpuinfo"):
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            names = [line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")]
        cpu = f"{names[0]} x {len(names)}" if names else cpu
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return (
        f"{cpu}; load average {load}; reef_sb3 {reef_sb3.__version__}, torch {th.__version__}, "
        f"onnxruntime {ort.__version__}, Python {platform.python_version()}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cddqn", metavar="RUN_DIR", help="a trained cDDQN run folder")
    parser.add_argument("--moe", metavar="RUN_DIR", help="a trained MoE run folder")
    parser.add_argument(
        "--allow-unverified",
        action="store_true",
        help="accept a mixture artefact without checksums (format 1)",
    )
    parser.add_argument("--calls", type=int, default=5000, help="timed calls per runtime")
    parser.add_argument("--observations", type=int, default=2000, help="distinct observations")
    parser.add_argument("-o", "--out", default=None, help="folder for the files (default: temp)")
    args = parser.parse_args()
    th.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out or tmp)
        out.mkdir(parents=True, exist_ok=True)
        rows = []
        for name, algo, run_dir in (("cDDQN", "cddqn", args.cddqn), ("MoE", "moe", args.moe)):
            if run_dir is None:
                model, env, model_file = untrained(algo, out)
            else:
                model, env, model_file = load_run(run_dir, allow_unverified=args.allow_unverified)
            rows += measure(name, model, env, model_file, out, args)
            env.close()
        print(table(rows))
        print()
        print(summary(rows))
        print(f"Machine: {machine()}.")
        print(
            "Sources: "
            + json.dumps({"cDDQN": args.cddqn or "untrained", "MoE": args.moe or "untrained"})
        )


if __name__ == "__main__":
    main()
