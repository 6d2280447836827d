"""The process heap, set once so that a step's array temporaries are reused.

ASE's dynamics allocate a few arrays of N x 3 doubles every step (``get_momenta``,
``r + dt * p / m``, the copy of the forces each ``get_forces`` hands back) and free
them again. glibc serves such a block from the heap only after it has seen one of
that size freed, and gives the top of the heap back to the kernel whenever more than
twice that size lies free there. A step's temporaries are several such blocks, so
the heap is given back and taken again every step: each 4 kB page of them faults in
anew. Measured with plain ASE VelocityVerlet on the 256 x 256 triangular lattice of
``python -m ase_lsm.bench lammps``: 2,016 page faults per step, 4 ms of kernel time in
a 9.7 ms step; with the settings below 0 faults and 7.4 ms (the same shared machine,
minutes apart).

:func:`keep_step_temporaries` fixes glibc's thresholds at the values its own dynamic
adjustment tends to (32 MiB, the most it adapts to, and twice that for the trim):
blocks below 32 MiB come from the heap, and up to 64 MiB may stay free at its top.
Larger arrays (a ten-million-particle run's) are mapped as before. Nothing is
changed where the user set glibc's ``MALLOC_*`` variables, where
``ASE_LSM_KEEP_HEAP=0``, or off glibc.
"""
import ctypes
import os
import sys

__all__ = ["keep_step_temporaries", "MMAP_THRESHOLD", "TRIM_THRESHOLD",
           "USER_SETTINGS"]

#: glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: blocks below this come from the heap (glibc's DEFAULT_MMAP_THRESHOLD_MAX)
MMAP_THRESHOLD = 32 << 20
#: free memory at the heap's top beyond this is given back (2 x the above, as glibc)
TRIM_THRESHOLD = 64 << 20
#: environment variables by which a user tunes glibc's heap (then left alone)
USER_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_",
                  "MALLOC_TOP_PAD_", "MALLOC_MMAP_MAX_", "GLIBC_TUNABLES")
_state = {"done": False, "set": False}


def keep_step_temporaries():
    """Set glibc's mmap and trim thresholds once per process (see the module text).
    Returns True if they are set (now or before), False if left as they were."""
    if _state["done"]:
        return _state["set"]
    _state["done"] = True
    if (not sys.platform.startswith("linux")
            or os.environ.get("ASE_LSM_KEEP_HEAP", "1") == "0"
            or any(k in os.environ for k in USER_SETTINGS)):
        return False
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version           # (present in glibc only)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    _state["set"] = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)
                         and mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _state["set"]
