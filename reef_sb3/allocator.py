"""Keep freed heap memory in the process: glibc's allocator settings for long training runs.

Every update of a learner allocates and frees the same large temporaries (the stacked
experts' activations and gradients: 20 x 64 x 128 float32 is 655 KB, their weight gradients
1.3 MB). By default glibc serves blocks above its dynamic ``mmap`` threshold with fresh
``mmap`` calls and gives the top of the heap back to the system once more than its trim
threshold is free, so the next update's blocks page-fault anew: about 57 minor faults per step
of the 20 AUV experts (~1.7 us each), none with these settings (measured with
``resource.getrusage``). :func:`retain_freed_memory` fixes the ``mmap`` threshold at
:data:`MMAP_THRESHOLD` (larger blocks, such as replay buffers, still get their own mapping)
and the trim threshold at :data:`TRIM_THRESHOLD`, with ``mallopt``; the arithmetic is
unchanged, the process keeps the heap it has used. ``reef-train`` calls it at start.
"""

from __future__ import annotations

import ctypes
import ctypes.util

__all__ = ["MMAP_THRESHOLD", "TRIM_THRESHOLD", "retain_freed_memory"]

MMAP_THRESHOLD = 32 << 20
"""Bytes: smaller blocks come from the heap (glibc's dynamic threshold grows to this at most)."""

TRIM_THRESHOLD = 1 << 30
"""Bytes of free memory at the top of the heap before glibc returns it to the system."""

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # <malloc.h>


def retain_freed_memory() -> bool:
    """Set glibc's ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD`` (module docstring) for this
    process; return whether both were set (False on other C libraries: nothing changes)."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    )
