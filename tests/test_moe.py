"""MixtureOfExperts: dispatch, SB3 predict semantics, save/load, lock-step training."""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from sb3_contrib import QRDQN
from stable_baselines3 import DQN
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import reef_sb3  # noqa: F401  (registers the env ids)
from reef_sb3.ddqn import DDQN
from reef_sb3.moe import MixtureOfExperts, MoEFormatError, resolve_algo, train_experts
from reef_sb3.tasks import task_set
from reef_sb3.wrappers import ContextObservation

GRID_ID = "ReefGrid-Fixed-v0"
STEPS, CHUNK = 200, 100
HYPERPARAMS = {
    "learning_starts": 50,
    "exploration_fraction": 1.0,  # linear 1.0 -> 0.05 over the whole per-expert budget
    "policy_kwargs": {"net_arch": [32, 32]},
}


@pytest.fixture(scope="module")
def trained() -> tuple[MixtureOfExperts, list[dict[str, Any]]]:
    """The 4-task grid MoE (DDQN, 200 steps per expert in chunks of 100) and its chunk log."""
    log: list[dict[str, Any]] = []

    def on_chunk(moe: MixtureOfExperts, steps: int) -> None:
        log.append(
            {
                "steps": steps,
                "policy_steps": moe.policy_steps.tolist(),
                "exploration": [m.exploration_rate for m in moe.experts],
            }
        )

    moe = train_experts(
        "ddqn",
        GRID_ID,
        "reef_grid/train",
        steps_per_expert=STEPS,
        hyperparams=HYPERPARAMS,
        chunk_steps=CHUNK,
        on_chunk=on_chunk,
    )
    return moe, log


@pytest.fixture(scope="module")
def grid_moe(trained) -> MixtureOfExperts:
    return trained[0]


def grid_observations(n: int, seed: int = 0) -> np.ndarray:
    """(n, 347) float32 grid observations without the context, from random play."""
    env = gym.make(GRID_ID)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    while len(out) < n:
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
        if terminated or truncated:
            obs, _ = env.reset()
        out.append(obs)
    return np.stack(out).astype(np.float32)


def with_context(base: np.ndarray, context: np.ndarray) -> np.ndarray:
    """Append one context to every row of (n, obs) -> (n, obs + d)."""
    return np.concatenate([base, np.tile(context, (base.shape[0], 1))], axis=1)


class IndexExpert:
    """A stand-in expert whose action is its own index; records what it was given."""

    def __init__(self, index: int) -> None:
        self.index = index
        self.calls: list[np.ndarray] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        obs = np.asarray(observation)
        self.calls.append(obs.copy())
        if obs.ndim == 2:
            return np.full(obs.shape[0], self.index), None
        return np.array(self.index), None


class Spy:
    """Wraps a real expert and records the observation batches it was asked about."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.batches: list[np.ndarray] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.model, name)

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        self.batches.append(np.array(observation))
        return self.model.predict(observation, state, episode_start, deterministic)


def toy_moe(contexts: list[list[float]], dispatch: str = "nearest") -> MixtureOfExperts:
    return MixtureOfExperts(
        [(c, IndexExpert(i)) for i, c in enumerate(contexts)], dispatch=dispatch
    )


def toy_obs(context: list[float]) -> np.ndarray:
    """A flat observation: three junk entries, then the context."""
    return np.concatenate([[9.0, -9.0, 3.0], context]).astype(np.float32)


# ------------------------------------------------------------------------------------------
# Acting
# ------------------------------------------------------------------------------------------
def test_actions_match_each_expert_on_a_mixed_batch(grid_moe):
    base = grid_observations(30)
    contexts = grid_moe.contexts
    batch = np.concatenate([with_context(base, c) for c in contexts])  # (4 * 30, 353)
    owner = np.repeat(np.arange(len(contexts)), base.shape[0])
    shuffle = np.random.default_rng(1).permutation(batch.shape[0])
    batch, owner = batch[shuffle], owner[shuffle]

    actions, state = grid_moe.predict(batch, deterministic=True)

    assert state is None
    assert actions.shape == (batch.shape[0],)
    np.testing.assert_array_equal(grid_moe.last_expert_indices, owner)
    np.testing.assert_array_equal(grid_moe.dispatch_indices(batch), owner)
    expected = [
        int(grid_moe.experts[k].predict(row, deterministic=True)[0])
        for row, k in zip(batch, owner, strict=True)
    ]
    np.testing.assert_array_equal(actions, expected)
    # The check has teeth only if the experts disagree somewhere on this data.
    per_expert = {
        tuple(m.predict(with_context(base, contexts[0]), deterministic=True)[0])
        for m in grid_moe.experts
    }
    assert len(per_expert) > 1


def test_greedy_batches_skip_the_experts_predict_with_their_exact_kernels(grid_moe, monkeypatch):
    """A deterministic batch for lean DQN experts runs each expert's network on its rows
    directly: the same argmax of the same Q-values as each expert's own ``predict`` of its
    rows, without calling it; ``deterministic=False`` still goes through ``predict``."""
    base = grid_observations(25, seed=3)
    contexts = grid_moe.contexts
    owner = np.random.default_rng(2).integers(len(contexts), size=base.shape[0])
    batch = with_context(base, contexts[0])
    batch[:, -contexts.shape[1] :] = contexts[owner]
    expected = np.empty(batch.shape[0], dtype=np.int64)
    for k in np.unique(owner):
        rows = np.flatnonzero(owner == k)
        expected[rows] = grid_moe.experts[k].predict(batch[rows], deterministic=True)[0]
        with th.no_grad():  # and the argmax is of the expert's own Q-network
            q = grid_moe.experts[k].q_net(th.as_tensor(batch[rows]))
        np.testing.assert_array_equal(expected[rows], q.argmax(dim=1).numpy())

    calls: list[int] = []

    def counted(expert: Any) -> Any:
        def predict(*args: Any, **kwargs: Any) -> Any:
            calls.append(1)
            return type(expert).predict(expert, *args, **kwargs)

        return predict

    for expert in grid_moe.experts:
        monkeypatch.setattr(expert, "predict", counted(expert))
    actions, _ = grid_moe.predict(batch, deterministic=True)
    np.testing.assert_array_equal(actions, expected)
    assert actions.dtype == np.int64
    # The instance attribute replaces DQN.predict: the mixture sees a custom predict and uses it.
    assert len(calls) == len(np.unique(owner))
    monkeypatch.undo()
    calls.clear()
    actions, _ = grid_moe.predict(batch, deterministic=True)
    np.testing.assert_array_equal(actions, expected)
    assert not calls


def test_batched_dispatch_equals_row_by_row_dispatch():
    moe = toy_moe([[0, 0], [2, 0], [0, 2]])
    queries = [[0, 0], [1, 0], [1.2, 1.0], [5, -3], [1, 0], [0, 0], [0.2, 1.7], [1.2, 1.0]]
    batch = np.stack([toy_obs(q) for q in queries])
    row_by_row = [int(moe.dispatch_contexts(q)[0]) for q in queries]
    assert moe.dispatch_indices(batch).tolist() == row_by_row == [0, 0, 1, 1, 0, 0, 2, 1]
    exact = toy_moe([[0, 0], [2, 0]], dispatch="exact")
    repeated = np.stack([toy_obs([2, 0]), toy_obs([0, 0]), toy_obs([2, 0]), toy_obs([3, 0])])
    with pytest.raises(ValueError, match=r"no expert for the context \[3\.0, 0\.0\]"):
        exact.dispatch_indices(repeated)
    assert exact.dispatch_indices(repeated[:3]).tolist() == [1, 0, 1]


def test_single_observation_has_dqn_shape(grid_moe):
    obs = with_context(grid_observations(1), grid_moe.contexts[2])[0]
    action, state = grid_moe.predict(obs, deterministic=True)
    reference, _ = grid_moe.experts[2].predict(obs, deterministic=True)
    assert state is None
    assert isinstance(action, np.ndarray) and action.shape == reference.shape == ()
    assert action == reference
    np.testing.assert_array_equal(grid_moe.last_expert_indices, [2])


def test_dict_observations_dispatch_on_the_context_key():
    contexts = task_set("reef_grid/train").contexts[:2]
    experts = []
    for i, context in enumerate(contexts):
        env = ContextObservation(gym.make(GRID_ID, context=context), as_dict=True)
        experts.append((context, DQN("MultiInputPolicy", env, buffer_size=10, seed=i)))
    moe = MixtureOfExperts(experts)
    base = grid_observations(20)
    owner = np.arange(20) % 2
    batch = {"observation": base, "context": contexts[owner]}

    actions, _ = moe.predict(batch, deterministic=True)

    np.testing.assert_array_equal(moe.last_expert_indices, owner)
    for row in range(20):
        single = {"observation": base[row], "context": contexts[owner[row]]}
        expected, _ = experts[owner[row]][1].predict(single, deterministic=True)
        assert actions[row] == expected
        assert moe.predict(single, deterministic=True)[0].shape == ()


def test_rows_are_grouped_so_each_expert_is_called_once_per_batch():
    moe = toy_moe([[0, 0], [1, 0], [0, 1]])
    rows = [[0, 1], [0, 0], [0, 1], [1, 0], [0, 0.9]]
    batch = np.stack([toy_obs(c) for c in rows])

    actions, _ = moe.predict(batch, episode_start=np.ones(5, dtype=bool))

    np.testing.assert_array_equal(actions, [2, 0, 2, 1, 2])
    calls = [len(e.calls) for e in moe.experts]
    assert calls == [1, 1, 1]
    # Experts get the full observations (context included) of their rows only.
    np.testing.assert_array_equal(moe.experts[2].calls[0], batch[[0, 2, 4]])


# ------------------------------------------------------------------------------------------
# Dispatch rules
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "query, expected",
    [
        ([0.0, 0.0], 0),  # exact match = the zero-distance case
        ([2.0, 0.0], 1),
        ([1.9, 0.1], 1),
        ([0.2, 1.7], 2),
        ([1.2, 1.0], 1),  # distances 1.56, 1.28, 1.56
        ([1.0, 0.0], 0),  # tie between experts 0 and 1 -> the earlier one
        ([1.0, 1.0], 0),  # three-way tie
        ([5.0, -3.0], 1),  # far outside the training set: still the nearest
    ],
)
def test_unseen_context_goes_to_the_nearest_expert(query, expected):
    moe = toy_moe([[0, 0], [2, 0], [0, 2]])
    action, _ = moe.predict(toy_obs(query))
    assert int(action) == expected
    np.testing.assert_array_equal(moe.last_expert_indices, [expected])
    np.testing.assert_array_equal(moe.dispatch_contexts(query), [expected])


def test_ties_follow_task_order_not_position_or_float_rounding():
    # [1, 0] is equidistant from [2, 0] and [0, 0]: the first expert listed wins.
    assert toy_moe([[2, 0], [0, 0]]).dispatch_indices(toy_obs([1, 0])).tolist() == [0]
    assert toy_moe([[0, 0], [2, 0]]).dispatch_indices(toy_obs([1, 0])).tolist() == [0]
    # In float32, |0.2 - 0.1| and |0.3 - 0.2| differ by ~1e-8; that is still a tie.
    assert toy_moe([[0.3], [0.1]]).dispatch_indices(toy_obs([0.2])).tolist() == [0]
    assert toy_moe([[0.1], [0.3]]).dispatch_indices(toy_obs([0.2])).tolist() == [0]


def test_exact_rule_serves_training_contexts_and_rejects_unseen_ones():
    moe = toy_moe([[0, 0], [2, 0]], dispatch="exact")
    assert moe.dispatch_indices(np.stack([toy_obs([2, 0]), toy_obs([0, 0])])).tolist() == [1, 0]
    with pytest.raises(ValueError, match=r"no expert for the context \[1\.0, 0\.0\]"):
        moe.predict(toy_obs([1, 0]))
    moe.dispatch = "nearest"
    assert moe.dispatch_indices(toy_obs([1.5, 0])).tolist() == [1]


def test_gating_weights_are_one_hot():
    moe = toy_moe([[0, 0], [2, 0], [0, 2]])
    weights = moe.gating_weights(np.stack([toy_obs([0, 1.9]), toy_obs([3, 0])]))
    np.testing.assert_array_equal(weights, [[0, 0, 1], [0, 1, 0]])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"experts": []}, "at least one"),
        ({"experts": [([0, 0], IndexExpert(0)), ([0, 0, 1], IndexExpert(1))]}, "different"),
        ({"experts": [([0, 0], IndexExpert(0))], "dispatch": "softmax"}, "unknown dispatch"),
        ({"experts": [([0, 0], IndexExpert(0))], "names": ["a", "b"]}, "2 names for 1"),
        (
            {"experts": [([0], IndexExpert(0)), ([1], IndexExpert(1))], "names": ["a", "a"]},
            "unique",
        ),
        ({"experts": [([0], IndexExpert(0)), ([0], IndexExpert(1))]}, "share the context"),
        ({"experts": [([np.nan], IndexExpert(0))]}, "non-finite"),
    ],
)
def test_invalid_construction_raises_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MixtureOfExperts(**kwargs)


def test_observation_shorter_than_the_context_raises():
    moe = toy_moe([[0, 0, 0, 0], [1, 0, 0, 0]])
    with pytest.raises(ValueError, match="3 entries, shorter than the context of length 4"):
        moe.predict(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match="shorter than the context"):
        moe.dispatch_indices(np.zeros((5, 2), dtype=np.float32))


def test_expert_spaces_must_fit_the_context():
    env = ContextObservation(gym.make(GRID_ID))
    model = DQN("MlpPolicy", env, buffer_size=10)
    with pytest.raises(ValueError, match="shorter than the context"):
        MixtureOfExperts([(np.zeros(400), model)])
    # A 7-entry "context" would overlap the grid image, whose bounds are [0, 1].
    with pytest.raises(ValueError, match="outside the observation space's bounds"):
        MixtureOfExperts([([5, 0, 0, 0, 0, 0, 0], model)])
    other = DQN("MlpPolicy", ContextObservation(gym.make("ReefAUV-v0")), buffer_size=10)
    with pytest.raises(ValueError, match="share one observation space"):
        MixtureOfExperts([([1, 0, 0, 0, 0, 0], model), ([0, 1, 0, 0, 0, 0], other)])


# ------------------------------------------------------------------------------------------
# evaluate_policy on a vec env of mixed tasks
# ------------------------------------------------------------------------------------------
def test_evaluate_policy_on_mixed_task_vec_env(grid_moe):
    spies = [Spy(m) for m in grid_moe.experts]
    moe = MixtureOfExperts(list(zip(grid_moe.contexts, spies, strict=True)), names=grid_moe.names)
    contexts = grid_moe.contexts
    order = [2, 0, 3, 1]  # sub-env i runs task order[i]

    def make(context: np.ndarray):
        return lambda: Monitor(ContextObservation(gym.make(GRID_ID, context=context)))

    venv = DummyVecEnv([make(contexts[k]) for k in order])
    rewards, lengths = evaluate_policy(
        moe, venv, n_eval_episodes=4, deterministic=True, return_episode_rewards=True
    )

    assert len(rewards) == len(lengths) == 4
    assert moe.predict(venv.reset(), deterministic=True)[0].shape == (4,)
    np.testing.assert_array_equal(moe.last_expert_indices, order)
    for k, spy in enumerate(spies):
        assert spy.batches, f"expert {k} was never called"
        for batch in spy.batches:  # once per step, with only the rows of its own task
            assert batch.shape == (1, 353)
            np.testing.assert_array_equal(batch[:, -6:], contexts[[k]])
    n_steps = len(spies[0].batches)
    assert n_steps >= max(lengths)


# ------------------------------------------------------------------------------------------
# Save / load
# ------------------------------------------------------------------------------------------
def test_save_load_roundtrip_gives_identical_actions(grid_moe, tmp_path):
    path = grid_moe.save(tmp_path / "moe")
    assert path == tmp_path / "moe.zip"
    assert MixtureOfExperts.disk_size_bytes(path) == path.stat().st_size > 0
    with zipfile.ZipFile(path) as zf:
        manifest = json.loads(zf.read("manifest.json"))
        assert sorted(zf.namelist()) == [
            "experts/000.zip",
            "experts/001.zip",
            "experts/002.zip",
            "experts/003.zip",
            "manifest.json",
            "manifest.sha256",
        ]
        digest = hashlib.sha256(zf.read("manifest.json")).hexdigest()
        assert zf.read("manifest.sha256").decode() == f"{digest}  manifest.json\n"
    assert manifest["format_version"] == 2
    assert manifest["context_dim"] == 6 and manifest["dispatch"] == "nearest"
    assert manifest["steps_per_policy"] == STEPS and manifest["total_steps"] == 4 * STEPS
    assert [e["algo"] for e in manifest["experts"]] == ["ddqn"] * 4

    loaded = MixtureOfExperts.load(path, device="cpu")

    assert loaded.names == grid_moe.names == ("red", "green", "yellow", "grey")
    np.testing.assert_array_equal(loaded.contexts, grid_moe.contexts)
    assert loaded.dispatch == grid_moe.dispatch
    assert (loaded.steps_per_policy, loaded.total_steps) == (STEPS, 4 * STEPS)
    assert all(isinstance(m, DDQN) for m in loaded.experts)
    assert loaded.parameter_count() == grid_moe.parameter_count()
    batch = np.concatenate([with_context(grid_observations(25), c) for c in grid_moe.contexts])
    np.testing.assert_array_equal(
        loaded.predict(batch, deterministic=True)[0], grid_moe.predict(batch, deterministic=True)[0]
    )
    for a, b in zip(loaded.experts, grid_moe.experts, strict=True):
        for p, q in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
            assert th.allclose(p, q)


def rewrite(
    src: Path,
    dst: Path,
    edit: Any = None,
    drop: str | None = None,
    replace: dict[str, bytes] | None = None,
) -> Path:
    """Copy an artefact, editing its manifest (``edit(manifest)``), dropping or replacing
    members. ``manifest.sha256`` follows the manifest (a consistent edit) unless it is itself
    dropped or replaced."""
    members = {name: data for name, data in _members(src).items() if name != drop}
    members.update(replace or {})
    if edit is not None:
        manifest = json.loads(members["manifest.json"])
        edit(manifest)
        members["manifest.json"] = json.dumps(manifest).encode()
    if {"manifest.json", "manifest.sha256"} <= set(members) and "manifest.sha256" not in (
        replace or {}
    ):
        digest = hashlib.sha256(members["manifest.json"]).hexdigest()
        members["manifest.sha256"] = f"{digest}  manifest.json\n".encode()
    with zipfile.ZipFile(dst, "w") as zout:
        for name, data in members.items():
            zout.writestr(name, data)
    return dst


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {name: zf.read(name) for name in zf.namelist()}


def _corrupt(data: bytes) -> bytes:
    return data[: len(data) // 2] + bytes(b ^ 0xFF for b in data[len(data) // 2 :])


def _set_context_dim(manifest: dict, d: int) -> None:
    manifest["context_dim"] = d
    for entry in manifest["experts"]:
        entry["context"] = (entry["context"] + [0.0] * d)[:d]


def _set_contexts(manifest: dict, contexts: np.ndarray) -> None:
    """A consistent manifest edit: other contexts, of another length (undetectable for
    contexts within the observation bounds; the AUV's southward currents are not)."""
    manifest["context_dim"] = contexts.shape[1]
    for entry, context in zip(manifest["experts"], contexts.tolist(), strict=True):
        entry["context"] = context


BROKEN = {
    "missing expert": ({"drop": "experts/001.zip"}, r"'experts/001.zip' is missing"),
    "missing manifest": ({"drop": "manifest.json"}, r"'manifest.json' is missing"),
    "corrupt expert": ({"replace": "experts/002.zip"}, r"experts/002.zip' is corrupt"),
    "expert without checksum": (
        {"edit": lambda m: m["experts"][2].pop("sha256")},
        r"gives no sha256 for the experts \['yellow'\].*allow_unverified=True",
    ),
    "bad expert checksum": (
        {"edit": lambda m: m["experts"][2].update(sha256="abc")},
        r"experts\[2\].sha256 is not a sha256 hex digest",
    ),
    "malformed manifest checksum": (
        {"replace": "manifest.sha256"},
        "manifest.sha256 is not '<sha256>  manifest.json'",
    ),
    "no manifest checksum": (
        {"drop": "manifest.sha256"},
        r"has no manifest.sha256.*allow_unverified=True\)\.save\(path\)",
    ),
    "invalid json": ({"replace": "manifest.json"}, "manifest.json is not valid JSON"),
    "one context too long": (
        {"edit": lambda m: m["experts"][1]["context"].append(0.0)},
        r"experts\[1\] \('green'\) has a context of length 7, but context_dim is 6",
    ),
    "context_dim changed": (
        {"edit": lambda m: m.update(context_dim=7)},
        "has a context of length 6, but context_dim is 7",
    ),
    "contexts longer than the observation": (
        {"edit": lambda m: _set_context_dim(m, 400)},
        "353 entries, shorter than the context of length 400",
    ),
    "AUV contexts on grid experts": (
        {"edit": lambda m: _set_contexts(m, task_set("reef_auv/train").contexts[8:12])},
        "does not fit its experts.*outside the observation space's bounds",
    ),
    "observation shape": (
        {"edit": lambda m: m.update(observation_shape=[50])},
        r"observation_shape \[50\] does not match",
    ),
    "unknown algo": (
        {"edit": lambda m: m["experts"][0].update(algo="nowhere.Algo")},
        r"unknown algorithm 'nowhere.Algo'; allowed: \['a2c', 'ars',",
    ),
    "newer format": ({"edit": lambda m: m.update(format_version=99)}, "format_version 99"),
    "bad dispatch": ({"edit": lambda m: m.update(dispatch="vote")}, "unknown dispatch"),
    "trainer_kwargs not an object": (
        {"edit": lambda m: m.update(trainer_kwargs=["uint8"])},
        "field 'trainer_kwargs' is not an object",
    ),
}


@pytest.fixture(scope="module")
def saved(grid_moe, tmp_path_factory) -> Path:
    return grid_moe.save(tmp_path_factory.mktemp("saved") / "moe.zip")


@pytest.mark.parametrize("case", list(BROKEN))
def test_load_rejects_broken_artefacts(saved, tmp_path, case):
    spec, match = BROKEN[case]
    replace = None
    if "replace" in spec:
        with zipfile.ZipFile(saved) as zf:
            replace = {spec["replace"]: _corrupt(zf.read(spec["replace"]))}
    broken = rewrite(saved, tmp_path / "broken.zip", spec.get("edit"), spec.get("drop"), replace)
    with pytest.raises(MoEFormatError, match=match) as info:
        MixtureOfExperts.load(broken)
    assert str(broken) in str(info.value)  # the message names the artefact


def test_load_rejects_non_artefacts(tmp_path):
    with pytest.raises(FileNotFoundError, match="no saved mixture"):
        MixtureOfExperts.load(tmp_path / "absent.zip")
    (tmp_path / "junk.zip").write_bytes(b"not a zip")
    with pytest.raises(MoEFormatError, match="not a zip file"):
        MixtureOfExperts.load(tmp_path / "junk.zip")


def test_failed_save_keeps_the_previous_artefact(grid_moe, saved, tmp_path):
    path = tmp_path / "moe.zip"
    path.write_bytes(saved.read_bytes())
    with pytest.raises(FileExistsError):
        grid_moe.save(path, overwrite=False)
    with pytest.raises(TypeError, match="not an SB3 model"):
        toy_moe([[0.0], [1.0]]).save(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["moe.zip"]  # no temp file left
    assert MixtureOfExperts.load(path).names == grid_moe.names


# ------------------------------------------------------------------------------------------
# Training
# ------------------------------------------------------------------------------------------
def test_train_experts_runs_in_lock_step_with_budget_sized_float32_buffers(trained):
    moe, log = trained
    assert [entry["steps"] for entry in log] == [CHUNK, 2 * CHUNK]
    for entry in log:
        assert entry["policy_steps"] == [entry["steps"]] * 4
    # Exploration decays over the whole budget, not within each chunk: halfway it is
    # 1 + 0.5 * (0.05 - 1).
    np.testing.assert_allclose(log[0]["exploration"], [0.525] * 4)
    np.testing.assert_allclose(log[1]["exploration"], [0.05] * 4)
    assert (moe.steps_per_policy, moe.total_steps) == (STEPS, 4 * STEPS)
    assert moe.names == task_set("reef_grid/train").names
    np.testing.assert_array_equal(moe.contexts, task_set("reef_grid/train").contexts)
    for model, context in zip(moe.experts, moe.contexts, strict=True):
        buffer = model.replay_buffer
        assert buffer.buffer_size == STEPS
        assert buffer.observations.dtype == buffer.next_observations.dtype == np.float32
        np.testing.assert_array_equal(
            buffer.observations[:STEPS, 0, -6:], np.tile(context, (STEPS, 1))
        )
    assert moe.buffer_nbytes() == sum(
        sum(v.nbytes for v in vars(m.replay_buffer).values() if isinstance(v, np.ndarray))
        for m in moe.experts
    )
    assert [m.seed for m in moe.experts] == [0, 1, 2, 3]


def test_parameter_count_is_the_q_networks(grid_moe):
    q_net = sum(p.numel() for m in grid_moe.experts for p in m.q_net.parameters())
    assert q_net == 4 * ((353 * 32 + 32) + (32 * 32 + 32) + (32 * 3 + 3))
    assert grid_moe.parameter_count() == q_net
    assert grid_moe.parameter_count(include_target=True) == 2 * q_net


def test_qrdqn_backbone_trains_saves_and_loads(tmp_path):
    moe = train_experts(
        "qrdqn",
        GRID_ID,
        {"red": [1, 0, 0, 0, 0, 0], "grey": [0, 0, 0, 0, 0, 1]},
        steps_per_expert=64,
        hyperparams={"learning_starts": 32, "policy_kwargs": {"net_arch": [16], "n_quantiles": 5}},
        chunk_steps=32,
    )
    assert all(isinstance(m, QRDQN) for m in moe.experts)
    assert moe.parameter_count(include_target=True) == 2 * moe.parameter_count()
    loaded = MixtureOfExperts.load(moe.save(tmp_path / "qr.zip"))
    batch = np.concatenate([with_context(grid_observations(10), c) for c in moe.contexts])
    np.testing.assert_array_equal(
        loaded.predict(batch, deterministic=True)[0], moe.predict(batch, deterministic=True)[0]
    )


@pytest.mark.parametrize(
    "name, cls", [("ddqn", DDQN), ("DQN", DQN), ("qrdqn", QRDQN), (DDQN, DDQN)]
)
def test_resolve_algo(name, cls):
    assert resolve_algo(name) is cls


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"algo": "ppo2"}, "unknown algorithm"),
        ({"steps_per_expert": 0}, "must be >= 1"),
        ({"env_kwargs": {"context": "red"}}, "must not set"),
    ],
)
def test_train_experts_rejects_bad_arguments(kwargs, match):
    args: dict[str, Any] = {
        "algo": "ddqn",
        "env_id": GRID_ID,
        "tasks": "reef_grid/train",
        "steps_per_expert": 10,
    }
    with pytest.raises(ValueError, match=match):
        train_experts(**{**args, **kwargs})


def test_dict_mixture_rejects_flat_arrays():
    space = spaces.Dict({"observation": spaces.Box(0, 1, (3,)), "context": spaces.Box(0, 1, (2,))})

    class DictExpert(IndexExpert):
        observation_space = space
        action_space = spaces.Discrete(2)

    moe = MixtureOfExperts([([0, 0], DictExpert(0)), ([1, 1], DictExpert(1))])
    with pytest.raises(ValueError, match="take dict observations"):
        moe.predict(np.zeros(5, dtype=np.float32))
