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


def test_batched_experts_are_evaluated_by_the_callback_at_steps_per_expert(tmp_path):
    from reef_sb3.evaluation import MultiTaskEvalCallback
    from reef_sb3.moe import BatchedExperts

    trainer = BatchedExperts(
        "MlpPolicy",
        "ReefGrid-Fixed-v0",
        "reef_grid/train",
        learning_starts=50,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
    )
    callback = MultiTaskEvalCallback(
        eval_freq=100,
        verbose=0,
        env_id="ReefGrid-Fixed-v0",
        train_tasks="reef_grid/train",
        test_tasks="reef_grid/test",
        n_eval_episodes=2,
        results_path=tmp_path / "results.npz",
        method="moe",
        best_model_save_path=str(tmp_path),
    )
    trainer.learn(200, callback=callback)
    results = load_results(tmp_path / "results.npz")
    assert results.timesteps.tolist() == [0, 100, 200]  # steps per expert, not all experts'
    assert results.returns.shape == (3, 6, 2)
    assert (tmp_path / "best_model.zip").is_file()
    # the trainer acts as its mixture of experts, episode by episode
    evaluator = MultiTaskEvaluator(
        "ReefGrid-Fixed-v0", "reef_grid/train", "reef_grid/test", n_eval_episodes=2
    )
    as_trainer = evaluator.evaluate(trainer, timesteps=0)
    as_mixture = evaluator.evaluate(trainer.mixture, timesteps=1)
    for key in ("returns", "successes", "lengths"):
        np.testing.assert_array_equal(as_trainer[key], as_mixture[key])
