"""reef_sb3.allocator: freed heap memory stays with the process (glibc), so re-used blocks do
not page-fault again; reef-train sets it."""

from __future__ import annotations

import ctypes.util
import json
import subprocess
import sys

import pytest

from reef_sb3.allocator import retain_freed_memory

GLIBC = sys.platform.startswith("linux") and "libc.so.6" in str(ctypes.util.find_library("c"))

SCRIPT = """
import ctypes, ctypes.util, json, resource, sys
from reef_sb3.allocator import retain_freed_memory
set_ = retain_freed_memory() if sys.argv[1] == "retain" else None
libc = ctypes.CDLL(ctypes.util.find_library("c"))
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
def faults(): return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
counts = []
for _ in range(3):  # a 16 MB block, written, freed: what every update does on a smaller scale
    before = faults()
    block = libc.malloc(16 << 20)
    ctypes.memset(block, 1, 16 << 20)
    libc.free(block)
    counts.append(faults() - before)
print(json.dumps({"set": set_, "faults": counts}))
"""


def _faults(mode: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, mode], check=True, capture_output=True, text=True
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.skipif(not GLIBC, reason="mallopt's thresholds are glibc's")
def test_a_freed_block_is_reused_without_page_faults():
    default, retained = _faults("default"), _faults("retain")
    assert retained["set"] is True
    # glibc by default maps the first 16 MB block and unmaps it on free; the second comes
    # from a heap grown anew: its 4 KB pages fault again (huge pages: fewer, larger faults).
    assert default["faults"][1] > 100
    # Kept: after the first block has been written, the same memory serves the next ones.
    assert retained["faults"][1] <= 10 and retained["faults"][2] <= 10


def test_retain_freed_memory_is_idempotent_and_reports_whether_it_applied():
    first = retain_freed_memory()
    assert retain_freed_memory() is first
    assert first is GLIBC


def test_reef_train_retains_freed_memory_before_anything_else(monkeypatch, capsys):
    import reef_sb3.zoo.train as train

    calls: list[int] = []
    monkeypatch.setattr(train, "retain_freed_memory", lambda: calls.append(1) or True)
    with pytest.raises(SystemExit):  # argparse stops at the unknown flag, after the call
        train.main(["--algo", "ddqn", "--env", "ReefGrid-Fixed-v0", "--no-such-flag"])
    assert calls == [1]
    assert "unrecognized arguments: --no-such-flag" in capsys.readouterr().err
