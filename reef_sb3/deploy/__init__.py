"""On-board export of trained policies (``reef-export``): one ONNX or TorchScript file per policy.

- :func:`export_run` -- from a ``reef-train`` run folder (or a model file), what ``reef-export``
  does;
- :func:`export_policy` -- from a model in memory and the (context-wrapped) env it acts in;
- :class:`OnboardPolicy` -- load an exported file and act (``predict(obs) -> actions``), with
  the input checked against the recorded layout;
- :func:`read_metadata`, :func:`file_weights_sha256` -- what a file says about itself, and its
  weights checksum recomputed.

Names are imported on first use: ``import reef_sb3.deploy`` imports neither torch nor onnx,
and onnx/onnxruntime (the ``deploy`` extra, ``pip install reef-sb3[deploy]``) are imported only
by the functions that need them. Guide: ``docs/deploy.md``.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "ExportError": "reef_sb3.deploy.graph",
    "weights_sha256": "reef_sb3.deploy.graph",
    "export_policy": "reef_sb3.deploy.export",
    "file_weights_sha256": "reef_sb3.deploy.export",
    "export_run": "reef_sb3.deploy.run",
    "OnboardPolicy": "reef_sb3.deploy.loader",
    "Layout": "reef_sb3.deploy.layout",
    "read_metadata": "reef_sb3.deploy.fileformat",
}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'reef_sb3.deploy' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


__all__ = list(_EXPORTS)
