"""cDDQN learns the fixed Minigrid reef toy: a real, small training run (about a CPU minute)."""

from __future__ import annotations

import gymnasium as gym
import pytest

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3.ddqn import DDQN
from reef_sb3.evaluation import MultiTaskEvaluator
from reef_sb3.wrappers import ContextObservation

UNTRAINED_AT_MOST = 0.0
"""An untrained policy finds no ball: it turns in place (0) or runs into a wall (-1000);
measured -500 (two tasks each way) for this seed."""
TRAINED_AT_LEAST = 200.0
"""Solving one of the four train tasks in full (1030-1040) already gives a mean above 250;
measured 520 for this seed after 50k steps (about 260-520 over seeds 0-2)."""


@pytest.mark.slow
def test_cddqn_learns_the_fixed_grid_train_tasks():
    env = ContextObservation(gym.make("ReefGrid-Fixed-v0", tasks="reef_grid/train"))
    model = DDQN(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=50_000,
        learning_starts=1_000,
        batch_size=64,
        train_freq=4,
        target_update_interval=500,
        exploration_fraction=0.2,
        exploration_final_eps=0.05,
        n_steps=3,
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
    )
    # The fixed layout and a greedy policy are deterministic: one episode per task is exact.
    evaluator = MultiTaskEvaluator("ReefGrid-Fixed-v0", "reef_grid/train", n_eval_episodes=1)
    untrained = evaluator.evaluate(model, 0)["train"]["mean_return"]
    model.learn(50_000)
    trained = evaluator.evaluate(model, 50_000)["train"]["mean_return"]
    print(f"cDDQN mean train return: untrained {untrained:.1f}, after 50k steps {trained:.1f}")
    assert untrained <= UNTRAINED_AT_MOST
    assert trained >= TRAINED_AT_LEAST, f"mean train return {trained} after 50k steps"
