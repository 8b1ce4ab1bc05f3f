"""The rl_zoo3 hyperparameter files (YAML per algorithm, keyed by env id), installed as the
package ``reef_sb3.zoo_configs`` (``package_dir`` in setup.cfg), so that a wheel install has
them too: :data:`CONFIG_DIR` is the folder, whichever way the package was installed."""

from pathlib import Path

CONFIG_DIR = Path(__file__).resolve().parent
"""The folder of ``ddqn.yml``, ``moe.yml``, ``dqn.yml`` and ``quick/``."""

__all__ = ["CONFIG_DIR"]
