"""reef-export: parity of the exported files with SB3's predict, their metadata, and the
one-line errors.

The run folders are laid out as ``reef-train`` lays them out (``logs/<algo>/<env>_1/<env>.zip``
and ``<env>/config.yml``, ``args.yml``), with untrained models (parity does not need
learning): cDDQN and a mixture of one expert per training task, on ``ReefGrid-Fixed-v0``
(2 x 32 units, 4 experts) and on ``ReefAUV-v0`` (the zoo configs' 2 x 128 units, 20 experts,
``normalize_observation``). Each is exported through the CLI in both formats once per module.

The observations come from real episodes on every training and test task, with random
actions: the test tasks' contexts are unseen by the mixture, and the AUV's diagonal currents
lie exactly halfway between two training currents, so they exercise the dispatch's tie rule.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from collections import OrderedDict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml

from reef_sb3 import (
    DDQN,
    ContextObservation,
    MixtureOfExperts,
    ReefAUVVecEnv,
    VecContextObservation,
)
from reef_sb3.deploy import ExportError, OnboardPolicy, export_policy, read_metadata
from reef_sb3.deploy.cli import main
from reef_sb3.deploy.export import file_weights_sha256
from reef_sb3.tasks import task_set
from reef_sb3.version import __version__

pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

GRID, AUV = "ReefGrid-Fixed-v0", "ReefAUV-v0"
SETTINGS = {
    GRID: {"tasks": "reef_grid", "net_arch": [32, 32], "env_kwargs": {}},
    AUV: {
        "tasks": "reef_auv",
        "net_arch": [128, 128],
        "env_kwargs": {"normalize_observation": True},
    },
}
N_OBS = 10_000
FORMATS = {"onnx": ".onnx", "torchscript": ".pt"}


def _config(env_id: str) -> dict[str, Any]:
    s = SETTINGS[env_id]
    return {
        "env_kwargs": {"tasks": f"{s['tasks']}/train", **s["env_kwargs"]},
        "env_wrapper": "reef_sb3.ContextObservation",
        "policy": "MlpPolicy",
        "policy_kwargs": f"dict(net_arch={s['net_arch']})",
    }


def _write_run_yml(folder: Path, env_id: str, algo: str, config: dict[str, Any]) -> None:
    """``<run>/<env>/config.yml`` and ``args.yml`` as rl_zoo3 writes them (OrderedDicts)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.yml").write_text(yaml.dump(OrderedDict(sorted(config.items()))))
    args = {"algo": algo, "env": env_id, "env_kwargs": None, "seed": 0}
    (folder / "args.yml").write_text(yaml.dump(OrderedDict(sorted(args.items()))))


def _train_env(env_id: str) -> gym.Env:
    kwargs = _config(env_id)["env_kwargs"]
    return ContextObservation(gym.make(env_id, **kwargs))


def _ddqn(env: gym.Env, env_id: str, seed: int) -> DDQN:
    """An untrained DDQN whose weights are drawn wide (N(0, 0.5)): SB3's initialisation gives
    the sparse grid observations one greedy action almost everywhere."""
    kwargs = {"net_arch": SETTINGS[env_id]["net_arch"]}
    model = DDQN("MlpPolicy", env, buffer_size=1, policy_kwargs=kwargs, seed=seed, device="cpu")
    generator = th.Generator().manual_seed(seed)
    with th.no_grad():
        for param in model.q_net.parameters():
            param.copy_(th.randn(param.shape, generator=generator) * 0.5)
    return model


def _observations(env_id: str) -> np.ndarray:
    """(N_OBS, width) float32 observations of episodes on every train and test task."""
    s = SETTINGS[env_id]
    tasks = [*task_set(f"{s['tasks']}/train"), *task_set(f"{s['tasks']}/test")]
    rng = np.random.default_rng(0)
    if env_id == AUV:
        venv = VecContextObservation(
            ReefAUVVecEnv(len(tasks), tasks=tasks, seed=0, **s["env_kwargs"])
        )
        batches = [venv.reset()]
        while sum(len(b) for b in batches) < N_OBS:
            batches.append(venv.step(rng.integers(0, 5, len(tasks)))[0])
        venv.close()
        return np.concatenate(batches)[:N_OBS]
    rows = []
    for i, task in enumerate(tasks):
        env = ContextObservation(gym.make(env_id, context=task.context))
        obs, _ = env.reset(seed=i)
        while len(rows) < (i + 1) * N_OBS // len(tasks):
            rows.append(obs)
            obs, _, terminated, truncated, _ = env.step(int(rng.integers(3)))
            if terminated or truncated:
                obs, _ = env.reset()
    return np.stack(rows)


def _export(run: Path, fmt: str, out: Path) -> Path:
    main([str(run), "--format", fmt, "-o", str(out)])
    return out


@pytest.fixture(scope="module", params=[GRID, AUV])
def case(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """For one env: the models, their run folders, the exported files and the observations."""
    env_id = request.param
    root = tmp_path_factory.mktemp(env_id)
    env = _train_env(env_id)
    train = task_set(f"{SETTINGS[env_id]['tasks']}/train")
    models = {
        "ddqn": _ddqn(env, env_id, seed=0),
        "moe": MixtureOfExperts([(t, _ddqn(env, env_id, seed=1 + i)) for i, t in enumerate(train)]),
    }
    runs, files = {}, {}
    for algo, model in models.items():
        run = runs[algo] = root / "logs" / algo / f"{env_id}_1"
        run.mkdir(parents=True)
        model.save(run / f"{env_id}.zip")
        _write_run_yml(run / env_id, env_id, algo, _config(env_id))
        for fmt, suffix in FORMATS.items():
            files[algo, fmt] = _export(run, fmt, root / f"{algo}{suffix}")
    env.close()
    return {
        "env_id": env_id,
        "models": models,
        "runs": runs,
        "files": files,
        "obs": _observations(env_id),
    }


@pytest.mark.parametrize("fmt", list(FORMATS))
@pytest.mark.parametrize("algo", ["ddqn", "moe"])
def test_actions_equal_sb3_predict(case: dict, algo: str, fmt: str) -> None:
    obs, model = case["obs"], case["models"][algo]
    expected, _ = model.predict(obs, deterministic=True)
    policy = OnboardPolicy(case["files"][algo, fmt])
    actions = policy.predict(obs)
    assert actions.dtype == np.int64 and actions.shape == (N_OBS,)
    np.testing.assert_array_equal(actions, expected)
    assert len(np.unique(expected)) > 1  # the comparison is not vacuous
    assert policy.predict(obs[0]).shape == ()


def test_dispatch_equals_mixture(case: dict) -> None:
    """The graph's dispatch is the mixture's on every observation, unseen contexts and ties
    included (the TorchScript module keeps ``dispatch`` as a method)."""
    obs, mixture = case["obs"], case["models"]["moe"]
    module = th.jit.load(case["files"]["moe", "torchscript"])
    indices = module.dispatch(th.from_numpy(obs)).numpy()
    np.testing.assert_array_equal(indices, mixture.dispatch_indices(obs))
    contexts = obs[:, -mixture.context_dim :]
    unseen = ~(contexts[:, None, :] == mixture.contexts[None]).all(axis=-1).any(axis=1)
    assert unseen.mean() > 0.2 and len(np.unique(indices)) == mixture.n_experts


def test_onnx_graph(case: dict) -> None:
    """opset >= 17; input ``obs`` (batch, width) float32 and output ``action`` (batch,) int64
    with a dynamic batch axis; onnxruntime runs batches of 1 and 7 without the loader."""
    import onnx
    import onnxruntime as ort

    for algo in ("ddqn", "moe"):
        path = case["files"][algo, "onnx"]
        model = onnx.load(str(path))
        assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
        (inp,), (out,) = model.graph.input, model.graph.output
        width = case["obs"].shape[1]
        assert inp.name == "obs" and inp.type.tensor_type.elem_type == onnx.TensorProto.FLOAT
        assert [d.dim_param or d.dim_value for d in inp.type.tensor_type.shape.dim] == [
            "batch",
            width,
        ]
        assert out.name == "action" and out.type.tensor_type.elem_type == onnx.TensorProto.INT64
        assert [d.dim_param for d in out.type.tensor_type.shape.dim] == ["batch"]
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        for n in (1, 7):
            (actions,) = session.run(None, {"obs": case["obs"][:n]})
            expected, _ = case["models"][algo].predict(case["obs"][:n], deterministic=True)
            np.testing.assert_array_equal(actions, expected)


def test_metadata_and_checksums(case: dict) -> None:
    env_id = case["env_id"]
    n_obs, width = {GRID: (347, 353), AUV: (43, 50)}[env_id]
    for (algo, _), path in case["files"].items():
        meta = read_metadata(path)
        sidecar = json.loads(Path(f"{path}.json").read_text())
        assert sidecar.pop("file_sha256") == hashlib.sha256(path.read_bytes()).hexdigest()
        assert sidecar == meta
        assert meta["weights_sha256"] == file_weights_sha256(path)
        assert (
            meta["weights_sha256"] == read_metadata(case["files"][algo, "onnx"])["weights_sha256"]
        )
        assert meta["reef_sb3_version"] == __version__ and meta["algo"] == algo
        assert meta["env_id"] == env_id and meta["input"]["shape"] == ["batch", width]
        assert meta["output"] == {"name": "action", "dtype": "int64", "shape": ["batch"]}
        assert sum(b["size"] for b in meta["observation_layout"]) == n_obs
        assert [e["index"] for e in meta["context_layout"]] == list(range(n_obs, width))
        assert meta["source"] == str(case["runs"][algo] / f"{env_id}.zip")
        train = task_set(f"{SETTINGS[env_id]['tasks']}/train")
        assert [t["name"] for t in meta["train_tasks"]["tasks"]] == list(train.names)
        np.testing.assert_array_equal(
            [t["context"] for t in meta["train_tasks"]["tasks"]], train.contexts
        )
        assert meta["n_parameters"] == (
            case["models"][algo].parameter_count()
            if algo == "moe"
            else sum(p.numel() for p in case["models"][algo].q_net.parameters())
        )
        assert (meta["dispatch"] is None) == (algo == "ddqn")
    if env_id == AUV:  # the named layout, the env's normalisation, the dispatch rule
        meta = read_metadata(case["files"]["moe", "onnx"])
        assert meta["env_kwargs"] == {"normalize_observation": True}
        assert [b["name"] for b in meta["observation_layout"]] == list("xrvtpln")
        assert meta["context_layout"][0]["name"] == "c_x" and len(meta["observation_scale"]) == 43
        assert meta["dispatch"]["tie_atol"] == 1e-6 and meta["actions"][0] == "forward"


def test_size_ratio_follows_the_experts(case: dict) -> None:
    """The mixture's file is about n_experts times cDDQN's (same architecture per expert)."""
    n = case["models"]["moe"].n_experts
    for fmt in FORMATS:
        ratio = case["files"]["moe", fmt].stat().st_size / case["files"]["ddqn", fmt].stat().st_size
        assert 0.6 * n < ratio <= n


# --------------------------------------------------------------------------------------------
# Run folders and the CLI
# --------------------------------------------------------------------------------------------
def test_cli_default_output_model_file_and_load_best(case: dict, capsys: Any) -> None:
    run = case["runs"]["ddqn"]
    env_id = case["env_id"]
    main([str(run), "--format", "torchscript"])
    assert "reef-export: wrote" in capsys.readouterr().out
    assert read_metadata(run / f"{env_id}.pt")["source"] == str(run / f"{env_id}.zip")
    shutil.copy(run / f"{env_id}.zip", run / "best_model.zip")
    main([str(run), "--format", "torchscript", "--load-best"])
    assert read_metadata(run / "best_model.pt")["source"] == str(run / "best_model.zip")
    main([str(run / "best_model.zip"), "--format", "torchscript", "-o", str(run / "file.pt")])
    assert read_metadata(run / "file.pt")["algo"] == "ddqn"


def _cli_error(argv: list[str], capsys: Any) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("reef-export: error: ")
    return err


def test_cli_run_without_model(case: dict, tmp_path: Path, capsys: Any) -> None:
    env_id = case["env_id"]
    empty = tmp_path / f"{env_id}_1"
    shutil.copytree(case["runs"]["ddqn"] / env_id, empty / env_id)
    err = _cli_error([str(empty)], capsys)
    assert "No model found" in err and str(empty / f"{env_id}.zip") in err


def test_cli_unknown_format(case: dict, capsys: Any) -> None:
    err = _cli_error([str(case["runs"]["ddqn"]), "--format", "tflite"], capsys)
    assert "invalid choice: 'tflite'" in err


def test_cli_refuses_vecnormalize_and_bare_runs(case: dict, tmp_path: Path, capsys: Any) -> None:
    env_id = case["env_id"]
    for name, change in (("norm", {"normalize": True}), ("bare", {"env_wrapper": None})):
        run = tmp_path / name
        shutil.copytree(case["runs"]["ddqn"], run)
        _write_run_yml(run / env_id, env_id, "ddqn", {**_config(env_id), **change})
        err = _cli_error([str(run), "--format", "torchscript"], capsys)
        assert ("VecNormalize" if name == "norm" else "no ContextObservation wrapper") in err


# --------------------------------------------------------------------------------------------
# The loader's checks
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", list(FORMATS))
def test_loader_names_bad_observations(case: dict, fmt: str) -> None:
    policy = OnboardPolicy(case["files"]["moe", fmt])
    width = policy.width
    first_context = policy.metadata["context_layout"][0]["name"]
    with pytest.raises(
        ValueError,
        match=rf"expected \({width},\) or \(batch, {width}\): {width} = .*{first_context}",
    ):
        policy.predict(np.zeros((2, width - 1), np.float32))
    with pytest.raises(ValueError, match="dtype float64, expected float32"):
        policy.predict(np.zeros(width))
    bad = case["obs"][:3].copy()
    bad[2, width - 1] = np.nan
    last = policy.metadata["context_layout"][-1]["name"]
    with pytest.raises(
        ValueError, match=rf"row 2 holds a non-finite value \(nan\) at entry {width - 1} \({last}\)"
    ):
        policy.predict(bad)


def test_torchscript_checks_the_width_itself(case: dict) -> None:
    module = th.jit.load(case["files"]["ddqn", "torchscript"])
    width = case["obs"].shape[1]
    with pytest.raises(
        Exception, match=rf"expected \(batch, {width}\): {width} = {case['env_id']}"
    ):
        module(th.zeros(1, width + 1))


def test_exact_dispatch_is_refused(case: dict, tmp_path: Path) -> None:
    mixture = case["models"]["moe"]
    env = _train_env(case["env_id"])
    exact = MixtureOfExperts(
        list(zip(mixture.contexts, mixture.experts, strict=True)), dispatch="exact"
    )
    with pytest.raises(ExportError, match="dispatch='exact' cannot be exported"):
        export_policy(exact, env, tmp_path / "x.onnx")
    with pytest.raises(ExportError, match="unknown format 'tflite'"):
        export_policy(mixture, env, tmp_path / "x.onnx", "tflite")
    env.close()


def test_missing_onnx_names_the_extra(case: dict, tmp_path: Path, monkeypatch: Any) -> None:
    monkeypatch.setitem(sys.modules, "onnx", None)
    env = _train_env(case["env_id"])
    with pytest.raises(ImportError, match=r"pip install reef-sb3\[deploy\]"):
        export_policy(case["models"]["ddqn"], env, tmp_path / "x.onnx")
    env.close()


def test_import_needs_no_onnx() -> None:
    code = (
        "import sys, reef_sb3, reef_sb3.deploy; reef_sb3.deploy.OnboardPolicy; "
        "heavy = ('onnx', 'onnxruntime', 'onnxscript', 'torch'); "
        "print(sorted(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
