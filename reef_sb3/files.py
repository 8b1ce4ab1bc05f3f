"""Writing files so that a crash, a kill or a full disk never leaves a partial one."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["write_atomically", "write_json_atomically"]


def write_atomically(path: str | os.PathLike[str], write: Callable[[str], Any]) -> None:
    """``write(tmp)`` to a temporary file beside ``path`` (its name starts with ``.<name>.``
    and ends with ``.tmp``), flushed to disk, then renamed over ``path`` (``os.replace``): the
    file at ``path`` is always the old one or the complete new one. The temporary file is
    removed if ``write`` fails; the folder is created if needed.

    :param write: writes the file at the path it is given (e.g. SB3's ``model.save``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_json_atomically(path: str | os.PathLike[str], data: Any) -> None:
    """``data`` as indented JSON (and a final newline) into ``path``, by
    :func:`write_atomically`."""
    text = json.dumps(data, indent=2) + "\n"
    write_atomically(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
