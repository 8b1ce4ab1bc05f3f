"""What makes cDDQN learn ``ReefAUV-v0``: the committed config against itself with one change.

Each variant trains ``reef_sb3.DDQN`` on the 20 AUV train tasks for ``--steps`` steps (one
env, the task drawn per episode, as ``reef-train`` does), starting from
``zoo_configs/ddqn.yml``'s ``ReefAUV-v0`` entry, and evaluates it on the train tasks
(``--episodes`` per task) at ``--evals`` points. It prints, per point, the train IQM and mean
return, the success rate, the share of episodes that left the search area, and the mean
episode length, then a table of the final points.

Variants (``--variants``, default all), each over the committed config:

=============  ==============================================================================
``config``     the committed config: observation scaling, ``reward_scale`` 0.01, 5-step
               returns, one gradient step per env step, final epsilon 0.05
``published``  ``n_steps=3``, ``train_freq=4``: the config of the first paper-budget runs
               (``docs/results/auv``)
``n3``         ``n_steps=3`` (with one update per step)
``tf4``        ``train_freq=4`` (one update per 4 steps, with 5-step returns)
``raw-obs``    ``normalize_observation=False`` (raw SI values, ``t`` up to 250 s)
``no-rscale``  ``reward_scale=1`` (Q-targets of thousands under the Huber loss)
``one-step``   ``n_steps=1``
``eps-0.1``    ``exploration_final_eps=0.1`` (rl-blox's value)
``rl-blox``    every learner-side change undone: the config before the AUV learned
``lr-decay``   candidates for a steadier final policy: the learning rate decays linearly
``polyak``     to 0 over the run; or Polyak target updates (``tau`` 0.005 every step)
``gamma``      ``gamma=0.995``; ``exploration_fraction=0.3``; ``batch_size=256`` (about
``explore``    2.4 times the wall time)
``batch-256``
=============  ==============================================================================

    python bench/auv_learning.py                      # all variants, seed 0, 250k steps
    python bench/auv_learning.py --variants config one-step --seed 1

One seed per variant is a noisy comparison: at the paper's budget cDDQN's final train IQM per
seed spans about 150 with the ``published`` config (−135 to +13 over five seeds,
``docs/results/auv``) and about 390 with this one (−168 to +223, ``docs/results/auv-cddqn``);
give ``--seed`` several values before concluding, or run the paper-budget experiment.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3.common.callbacks import BaseCallback

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3 import DDQN, ContextObservation
from reef_sb3.evaluation import MultiTaskEvaluator
from reef_sb3.zoo_configs import CONFIG_DIR

KEYS = (
    "learning_rate", "learning_starts", "batch_size", "gamma", "train_freq",
    "target_update_interval", "exploration_fraction", "exploration_final_eps", "n_steps",
    "reward_scale",
)  # fmt: skip
VARIANTS: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "config": ({}, {}),
    "published": ({}, {"n_steps": 3, "train_freq": 4}),
    "n3": ({}, {"n_steps": 3}),
    "tf4": ({}, {"train_freq": 4}),
    "raw-obs": ({"normalize_observation": False}, {}),
    "no-rscale": ({}, {"reward_scale": 1.0}),
    "one-step": ({}, {"n_steps": 1}),
    "eps-0.1": ({}, {"exploration_final_eps": 0.1}),
    "rl-blox": (
        {"normalize_observation": False},
        {"reward_scale": 1.0, "n_steps": 1, "exploration_final_eps": 0.1, "train_freq": 4},
    ),
    "lr-decay": ({}, {"learning_rate": "decay"}),
    "polyak": ({}, {"tau": 0.005, "target_update_interval": 1}),
    "gamma": ({}, {"gamma": 0.995}),
    "explore": ({}, {"exploration_fraction": 0.3}),
    "batch-256": ({}, {"batch_size": 256}),
}
"""Variant name -> (env_kwargs changes, hyperparameter changes) over the config."""


def committed_config() -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """(env_kwargs without tasks, hyperparameters, policy_kwargs) of the ReefAUV-v0 entry."""
    config = yaml.safe_load((CONFIG_DIR / "ddqn.yml").read_text())["ReefAUV-v0"]
    env_kwargs = {k: v for k, v in config["env_kwargs"].items() if k != "tasks"}
    policy_kwargs = eval(config["policy_kwargs"], {"dict": dict})  # "dict(net_arch=[...])"
    return env_kwargs, {key: config[key] for key in KEYS}, policy_kwargs


class _Evaluate(BaseCallback):
    """Evaluate on the train tasks every ``interval`` steps and print a row (one ``learn``
    call for the whole run, as ``reef-train`` does: the exploration and learning-rate
    schedules see the whole budget)."""

    def __init__(self, name: str, evaluator: MultiTaskEvaluator, interval: int) -> None:
        super().__init__()
        self.name, self.evaluator, self.interval = name, evaluator, interval
        self.started = time.perf_counter()
        self.row: tuple = ()

    def _on_step(self) -> bool:
        if self.num_timesteps % self.interval == 0:
            out = self.evaluator.evaluate(self.model, self.num_timesteps)
            returns = out["returns"]
            self.row = (
                self.num_timesteps,
                out["train"]["iqm_return"],
                float(returns.mean()),
                float(out["successes"].mean()),
                float((returns < -500).mean()),  # only leaving the area costs -1000
                float(out["lengths"].mean()),
            )
            row = self.row
            print(f"{self.name:10} step {row[0]:>7}: IQM {row[1]:8.1f}  mean {row[2]:8.1f}  "
                  f"success {row[3]:5.0%}  left {row[4]:5.0%}  length {row[5]:5.0f}  "
                  f"({time.perf_counter() - self.started:.0f} s)", flush=True)  # fmt: skip
        return True


def run(name: str, steps: int, evals: int, episodes: int, seed: int) -> tuple:
    env_changes, hyper_changes = VARIANTS[name]
    env_kwargs, hyperparams, policy_kwargs = committed_config()
    env_kwargs.update(env_changes)
    hyperparams.update(hyper_changes)
    if hyperparams["learning_rate"] == "decay":  # SB3 schedule: progress_remaining 1 -> 0
        rate = committed_config()[1]["learning_rate"]
        hyperparams["learning_rate"] = lambda progress: rate * progress
    env = ContextObservation(gym.make("ReefAUV-v0", tasks="reef_auv/train", **env_kwargs))
    model = DDQN("MlpPolicy", env, buffer_size=steps, policy_kwargs=policy_kwargs, seed=seed,
                 **hyperparams)  # fmt: skip
    evaluator = MultiTaskEvaluator("ReefAUV-v0", "reef_auv/train", n_eval_episodes=episodes,
                                   env_kwargs=env_kwargs, seed=1)  # fmt: skip
    callback = _Evaluate(name, evaluator, max(steps // evals, 1))
    model.learn(steps, callback=callback)
    evaluator.close()
    env.close()
    return callback.row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--steps", type=int, default=250_000)
    parser.add_argument("--evals", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(1)
    np.set_printoptions(precision=1)
    rows = {v: run(v, args.steps, args.evals, args.episodes, args.seed) for v in args.variants}
    print(f"\nfinal point, seed {args.seed}, {args.episodes} episodes per train task")
    print("| variant | train IQM | mean return | success | left the area | mean length |")
    print("|---|---|---|---|---|---|")
    for name, row in rows.items():
        print(f"| {name} | {row[1]:.1f} | {row[2]:.1f} | {row[3]:.0%} | {row[4]:.0%} | "
              f"{row[5]:.0f} |")  # fmt: skip


if __name__ == "__main__":
    main()
