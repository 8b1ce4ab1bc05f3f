"""Run an exported policy file: :class:`OnboardPolicy`.

The ONNX file needs only numpy and onnxruntime; the TorchScript file only torch. The loader
checks each observation before the runtime sees it (onnxruntime's own message for a wrong
width names neither the layout nor the problem's cause) and names the expected layout.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from reef_sb3.deploy.fileformat import (
    EXTRA_FILE,
    INPUT_NAME,
    METADATA_KEY,
    is_torchscript,
    parse_metadata,
    require,
)
from reef_sb3.deploy.layout import Layout

__all__ = ["OnboardPolicy"]


class OnboardPolicy:
    """The greedy policy of a file written by ``reef-export``: ``predict(obs) -> actions``.

    :param path: an ``.onnx`` or TorchScript file (told apart by content, not suffix).
    :param num_threads: onnxruntime's intra-op threads; for TorchScript, torch's threads
        (process-wide) unless ``None``.
    :param max_batch: rows per call of the runtime; larger batches are cut into such chunks
        (a mixture's graph holds one expert's weights per row in memory).
    :raises ValueError: a file without reef-export metadata.
    :raises ImportError: the runtime is missing (``pip install reef-sb3[deploy]``).

    Attributes: ``metadata`` (the dict written by the exporter), ``format`` (``"onnx"`` or
    ``"torchscript"``), ``layout`` (:class:`~reef_sb3.deploy.layout.Layout`), ``width``
    (``n_obs + context_dim``).
    """

    def __init__(
        self, path: str | os.PathLike[str], num_threads: int | None = 1, max_batch: int = 1024
    ) -> None:
        self.path = Path(path)
        self.max_batch = int(max_batch)
        if is_torchscript(self.path):
            self.format = "torchscript"
            text = self._load_torchscript(num_threads)
        else:
            self.format = "onnx"
            text = self._load_onnx(num_threads)
        self.metadata: dict[str, Any] = parse_metadata(text, self.path)
        self.layout = Layout.from_metadata(self.metadata)
        self.width = self.layout.width

    def _load_onnx(self, num_threads: int | None) -> str | None:
        ort = require("onnxruntime")
        options = ort.SessionOptions()
        if num_threads is not None:
            options.intra_op_num_threads = int(num_threads)
            options.inter_op_num_threads = 1
        self._session = ort.InferenceSession(
            os.fspath(self.path), options, providers=["CPUExecutionProvider"]
        )
        return self._session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)

    def _load_torchscript(self, num_threads: int | None) -> str | None:
        th = self._torch = require("torch")
        if num_threads is not None:
            th.set_num_threads(int(num_threads))
        extra = {EXTRA_FILE: ""}
        with warnings.catch_warnings():  # torch 2.13 marks TorchScript deprecated
            warnings.simplefilter("ignore", DeprecationWarning)
            self._module = th.jit.load(os.fspath(self.path), map_location="cpu", _extra_files=extra)
        return extra[EXTRA_FILE] or None

    def check(self, obs: Any) -> np.ndarray:
        """``obs`` as a (batch, width) float32 array, or ``ValueError`` naming the problem:
        a rank other than 1 or 2, the wrong width, a dtype other than float32, or a
        non-finite entry (its row and name)."""
        array = np.asarray(obs)
        if array.ndim not in (1, 2) or array.shape[-1] != self.width:
            raise ValueError(
                f"observation of shape {array.shape}, expected ({self.width},) or "
                f"(batch, {self.width}): {self.layout.describe()}"
            )
        if array.dtype != np.float32:
            raise ValueError(
                f"observation of dtype {array.dtype}, expected float32 (obs.astype(np.float32))"
            )
        batch = array.reshape(-1, self.width)
        bad = ~np.isfinite(batch)
        if bad.any():
            row, col = (int(i[0]) for i in np.nonzero(bad))
            raise ValueError(
                f"observation row {row} holds a non-finite value ({batch[row, col]}) at entry "
                f"{col} ({self.layout.entry_name(col)})"
            )
        return batch

    def _run(self, batch: np.ndarray) -> np.ndarray:
        if self.format == "onnx":
            return self._session.run(None, {INPUT_NAME: batch})[0]
        with self._torch.inference_mode():
            return self._module(self._torch.from_numpy(batch)).numpy()

    def predict(self, obs: Any) -> np.ndarray:
        """The greedy actions: (batch,) int64 for (batch, width) float32 observations, a 0-d
        array for one (width,) observation (as SB3's ``predict`` shapes them).

        :raises ValueError: see :meth:`check`.
        """
        batch = self.check(obs)
        chunks = [
            self._run(np.ascontiguousarray(batch[i : i + self.max_batch]))
            for i in range(0, batch.shape[0], self.max_batch)
        ]
        actions = np.concatenate(chunks) if len(chunks) != 1 else chunks[0]
        return actions.reshape(()) if np.ndim(obs) == 1 else actions
