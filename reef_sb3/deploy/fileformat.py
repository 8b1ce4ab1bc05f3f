"""What an exported policy file is: the format's names and constants, and its metadata.

Light on purpose (numpy-free, no torch): the on-board loader imports it.
"""

from __future__ import annotations

import importlib
import json
import os
import zipfile
from pathlib import Path
from typing import Any

__all__ = [
    "EXTRA_FILE",
    "FORMATS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "INPUT_NAME",
    "METADATA_KEY",
    "OUTPUT_NAME",
    "read_metadata",
    "require",
]

FORMATS: dict[str, str] = {"onnx": ".onnx", "torchscript": ".pt"}
"""The export formats and the suffix of their files."""
FORMAT_NAME = "reef_sb3.deploy"
"""The metadata's ``format`` field."""
FORMAT_VERSION = 1
"""The metadata's ``format_version``."""
METADATA_KEY = "reef_sb3"
"""ONNX ``metadata_props`` key that holds the metadata (JSON text)."""
EXTRA_FILE = f"{METADATA_KEY}.json"
"""TorchScript extra file that holds the metadata."""
INPUT_NAME, OUTPUT_NAME = "obs", "action"
"""Names of the graph's input and output."""


def require(module: str) -> Any:
    """Import an optional dependency of the ``deploy`` extra, or raise ``ImportError`` that
    says how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(
            f"{module} is needed for on-board export and inference: pip install reef-sb3[deploy]"
        ) from exc


def is_torchscript(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a TorchScript file (a zip archive) rather than an ONNX one."""
    return zipfile.is_zipfile(path)


def parse_metadata(text: str | None, path: str | os.PathLike[str]) -> dict[str, Any]:
    """The metadata from its JSON text, or ``ValueError`` for a file that has none."""
    if not text:
        raise ValueError(f"{path} holds no reef-export metadata ({METADATA_KEY!r})")
    metadata = json.loads(text)
    if metadata.get("format") != FORMAT_NAME:
        raise ValueError(f"{path}: the metadata's format is not {FORMAT_NAME!r}")
    return metadata


def read_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The metadata inside an exported file (an ONNX file needs the ``onnx`` package).

    :raises ValueError: a file without reef-export metadata.
    """
    path = Path(path)
    if is_torchscript(path):
        with zipfile.ZipFile(path) as archive:
            members = [n for n in archive.namelist() if n.endswith(f"/extra/{EXTRA_FILE}")]
            text = archive.read(members[0]).decode() if members else None
    else:
        model = require("onnx").load(os.fspath(path), load_external_data=False)
        text = next((p.value for p in model.metadata_props if p.key == METADATA_KEY), None)
    return parse_metadata(text, path)
