"""The search space of ``reef-train -optimize`` for ``ddqn`` and ``moe`` (the experts' shared
hyperparameters), registered in rl_zoo3's ``HYPERPARAMS_SAMPLER``/``HYPERPARAMS_CONVERTER``
on import; the table is in :mod:`reef_sb3.zoo.tuning`'s docstring."""

from __future__ import annotations

from typing import Any

import optuna
from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER


def convert_ddqn_params(params: dict[str, Any]) -> dict[str, Any]:
    """A trial's params -> DDQN hyperparameters (``net_width`` -> ``policy_kwargs``)."""
    hyperparams = dict(params)
    width = int(hyperparams.pop("net_width"))
    hyperparams["policy_kwargs"] = {"net_arch": [width, width]}
    return hyperparams


RANGES: dict[str, tuple[float, float, bool]] = {
    "learning_rate": (1e-5, 3e-3, True),
    "target_update_interval": (100, 10_000, True),
    "exploration_fraction": (0.05, 0.5, False),
    "exploration_final_eps": (0.01, 0.2, False),
}
"""The search space's numeric params: (low, high, log scale)."""
CHOICES: dict[str, list[Any]] = {
    "batch_size": [32, 64, 128, 256],
    "buffer_size": [10_000, 50_000, 100_000, 500_000, 1_000_000],
    "train_freq": [1, 2, 4, 8],
    "net_width": [32, 64, 128, 256],
    "gamma": [0.98, 0.99, 0.995],
    "n_steps": [1, 3, 5],
    "reward_scale": [0.001, 0.01, 0.1, 1.0],
}
"""The search space's categorical params and their choices."""


def sample_ddqn_params(
    trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """cDDQN's search space (module docstring); also the MoE experts' shared one."""
    params: dict[str, Any] = {}
    for key, (low, high, log) in RANGES.items():
        if key == "target_update_interval":
            params[key] = trial.suggest_int(key, int(low), int(high), log=log)
        else:
            params[key] = trial.suggest_float(key, low, high, log=log)
    for key, choices in CHOICES.items():
        params[key] = trial.suggest_categorical(key, choices)
    return convert_ddqn_params(params)


def config_params(hyperparams: dict[str, Any], n_timesteps: int) -> dict[str, Any]:
    """The search-space params of a config's own hyperparameters (``DQN``'s defaults for the
    keys it leaves out), for those the space holds; a trial with them trains as the config
    does. ``buffer_size`` maps to the smallest choice that is as large as the trial's cap
    (``min(buffer_size, n_timesteps)``), ``policy_kwargs.net_arch = [w, w]`` to ``net_width``.
    """
    import inspect

    from stable_baselines3 import DQN

    defaults = {
        name: p.default
        for name, p in inspect.signature(DQN.__init__).parameters.items()
        if p.default is not inspect.Parameter.empty
    }
    values = {**defaults, "reward_scale": 1.0, **hyperparams}
    rate = values.get("learning_rate")
    if callable(rate):  # rl_zoo3 makes a number a constant schedule; a varying one has no value
        values["learning_rate"] = rate(1.0) if rate(1.0) == rate(0.0) else None
    params: dict[str, Any] = {}
    for key, (low, high, _) in RANGES.items():
        value = values.get(key)
        if isinstance(value, int | float) and not isinstance(value, bool) and low <= value <= high:
            params[key] = value
    values["buffer_size"] = next(
        (c for c in CHOICES["buffer_size"] if c >= min(values["buffer_size"], n_timesteps)), None
    )
    arch = (values.get("policy_kwargs") or {}).get("net_arch")
    if isinstance(arch, list) and len(arch) == 2 and arch[0] == arch[1]:
        values["net_width"] = arch[0]
    for key, choices in CHOICES.items():
        if values.get(key) in choices:
            params[key] = values[key]
    return params


sample_moe_params = sample_ddqn_params
convert_moe_params = convert_ddqn_params


def register_samplers() -> None:
    """Add ``ddqn`` and ``moe`` to rl_zoo3's ``HYPERPARAMS_SAMPLER``/``_CONVERTER``."""
    HYPERPARAMS_SAMPLER["ddqn"] = sample_ddqn_params
    HYPERPARAMS_SAMPLER["moe"] = sample_moe_params
    HYPERPARAMS_CONVERTER["ddqn"] = convert_ddqn_params
    HYPERPARAMS_CONVERTER["moe"] = convert_moe_params


register_samplers()

__all__ = [
    "CHOICES",
    "RANGES",
    "config_params",
    "convert_ddqn_params",
    "register_samplers",
    "sample_ddqn_params",
]
