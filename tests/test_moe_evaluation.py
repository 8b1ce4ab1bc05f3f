"""The mixture of experts trained in lock-step and evaluated per chunk on train and test tasks."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.logger import configure

from reef_sb3.evaluation import MultiTaskEvaluator, load_results
from reef_sb3.moe import train_experts


def test_moe_learning_curve_is_written_per_chunk_to_the_file_and_tensorboard(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    evaluator = MultiTaskEvaluator(
        "ReefGrid-Fixed-v0",
        "reef_grid/train",
        "reef_grid/test",
        n_eval_episodes=1,
        results_path=tmp_path / "results.npz",
        method="moe",
    )
    logger = configure(str(tmp_path / "tb"), ["tensorboard"])
    moe = train_experts(
        "ddqn",
        "ReefGrid-Fixed-v0",
        "reef_grid/train",
        steps_per_expert=200,
        chunk_steps=100,
        hyperparams={"learning_starts": 50, "policy_kwargs": {"net_arch": [32, 32]}},
        on_chunk=evaluator.on_chunk_hook(logger),
    )
    logger.close()
    results = load_results(tmp_path / "results.npz")
    assert results.timesteps.tolist() == [100, 200]  # per-policy steps, one row per chunk
    assert str(results.method) == "moe" and moe.total_steps == 4 * 200
    assert results.returns.shape == (2, 6, 1)
    assert list(results.names("test")) == ["blue", "purple"]

    (event_dir,) = {p.parent for p in (tmp_path / "tb").rglob("events.out.tfevents.*")}
    accumulator = EventAccumulator(str(event_dir), size_guidance={"scalars": 0})
    accumulator.Reload()
    events = accumulator.Scalars("eval/test/iqm_return")
    assert [e.step for e in events] == [100, 200]
    np.testing.assert_allclose([e.value for e in events], results.iqm("test"), rtol=1e-6)
    red = accumulator.Scalars("eval/train/red/mean_return")
    np.testing.assert_allclose([e.value for e in red], results.task_means("train")[:, 0])
