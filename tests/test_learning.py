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


NOT_MODEL_KEYS = ("n_timesteps", "policy", "policy_kwargs", "env_wrapper", "env_kwargs", "callback")
"""rl_zoo3 config keys that are not keyword arguments of the model."""


def quick_config() -> tuple[dict, dict, int]:
    """``zoo_configs/quick/ddqn.yml``'s fixed-grid entry (what ``make run`` trains): the
    model's keyword arguments, its ``policy_kwargs`` and its budget."""
    import yaml

    from reef_sb3.zoo_configs import CONFIG_DIR

    config = yaml.safe_load((CONFIG_DIR / "quick" / "ddqn.yml").read_text())["ReefGrid-Fixed-v0"]
    assert config["env_wrapper"] == "reef_sb3.ContextObservation"
    hyperparams = {k: v for k, v in config.items() if k not in NOT_MODEL_KEYS}
    policy_kwargs = eval(config["policy_kwargs"], {"dict": dict})  # "dict(net_arch=[...])"
    return hyperparams, policy_kwargs, int(config["n_timesteps"])


@pytest.mark.slow
def test_cddqn_learns_the_fixed_grid_train_tasks():
    """The quick config of ``make run``, read from ``zoo_configs/quick/ddqn.yml``."""
    env = ContextObservation(gym.make("ReefGrid-Fixed-v0", tasks="reef_grid/train"))
    hyperparams, policy_kwargs, budget = quick_config()
    assert budget == 50_000
    model = DDQN("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=0, **hyperparams)
    # The fixed layout and a greedy policy are deterministic: one episode per task is exact.
    evaluator = MultiTaskEvaluator("ReefGrid-Fixed-v0", "reef_grid/train", n_eval_episodes=1)
    untrained = evaluator.evaluate(model, 0)["train"]["mean_return"]
    model.learn(50_000)
    trained = evaluator.evaluate(model, 50_000)["train"]["mean_return"]
    print(f"cDDQN mean train return: untrained {untrained:.1f}, after 50k steps {trained:.1f}")
    assert untrained <= UNTRAINED_AT_MOST
    assert trained >= TRAINED_AT_LEAST, f"mean train return {trained} after 50k steps"


AUV_HYPERPARAMS = (
    "learning_rate", "learning_starts", "batch_size", "gamma", "train_freq",
    "target_update_interval", "exploration_fraction", "exploration_final_eps", "n_steps",
    "reward_scale",
)  # fmt: skip
"""The keys of ``zoo_configs/ddqn.yml``'s ``ReefAUV-v0`` entry the AUV learning test uses."""
AUV_TASK = "none/red"
"""Still water, red organisms of interest: a return above -50 needs organisms found."""
AUV_UNTRAINED_AT_MOST = -45.0
"""An untrained policy finds nothing: it leaves the area (about -1000) or circles in place
for the 500 steps (-0.1 each: -50 at best)."""
AUV_TRAINED_AT_LEAST = -40.0
"""Staying in the area and finding every organism of interest in at least one of the five
evaluation episodes (one success of five gives a mean of about 150; an episode that stays in
the area without finding them all ends at -50 + 1 at best)."""
AUV_EVAL_EVERY = 10_000
"""Steps between the evaluations; the test asserts on the best of them. With one gradient step
per env step the greedy policy of one seed swings between evaluations (seed 0 with the 5-step
config: 218, -26, -581 at 30k, 40k, 50k), so the last point alone would test the seed's phase,
not whether the learner learns."""


@pytest.mark.slow
def test_cddqn_learns_to_search_the_auv_reef_with_the_zoo_config():
    """About two CPU minutes: the committed AUV config (observation scaling, reward scale,
    n-step returns, one update per step) on one task, evaluated every 10k steps by
    ``MultiTaskEvalCallback``. It fails if the learner, the config or the task breaks."""
    import yaml

    from reef_sb3.evaluation import MultiTaskEvalCallback
    from reef_sb3.tasks import task_set
    from reef_sb3.zoo_configs import CONFIG_DIR

    config = yaml.safe_load((CONFIG_DIR / "ddqn.yml").read_text())["ReefAUV-v0"]
    env_kwargs = {k: v for k, v in config["env_kwargs"].items() if k != "tasks"}
    assert env_kwargs == {"normalize_observation": True}
    hyperparams = {key: config[key] for key in AUV_HYPERPARAMS}
    policy_kwargs = eval(config["policy_kwargs"], {"dict": dict})  # "dict(net_arch=[...])"
    task = task_set("reef_auv/train").get(AUV_TASK)
    env = ContextObservation(gym.make("ReefAUV-v0", tasks=task, **env_kwargs))
    model = DDQN("MlpPolicy", env, buffer_size=50_000, policy_kwargs=policy_kwargs, seed=0,
                 **hyperparams)  # fmt: skip
    evaluator = MultiTaskEvaluator("ReefAUV-v0", [task], n_eval_episodes=5,
                                   env_kwargs=env_kwargs)  # fmt: skip
    untrained = evaluator.evaluate(model, 0)["train"]["mean_return"]
    callback = MultiTaskEvalCallback(evaluator, eval_freq=AUV_EVAL_EVERY, eval_at_start=False,
                                     verbose=0)  # fmt: skip
    model.learn(50_000, callback=callback)
    history = evaluator.results  # every evaluation: step 0 (untrained), then the callback's
    rows = zip(history.timesteps, history.returns, strict=True)
    returns = {int(t): float(r.mean()) for t, r in rows if t}
    print(f"cDDQN on {AUV_TASK}: untrained {untrained:.1f}, mean returns {returns}")
    assert untrained <= AUV_UNTRAINED_AT_MOST
    assert sorted(returns) == [10_000, 20_000, 30_000, 40_000, 50_000]
    assert max(returns.values()) >= AUV_TRAINED_AT_LEAST, returns
