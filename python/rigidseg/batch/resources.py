"""What one task may use, and what it used: its OpenMP threads, and its peak memory."""
from __future__ import annotations

import contextlib
import ctypes
import resource
from typing import Iterator, Optional


def _openmp():
    """The OpenMP runtime the C++ core is linked with, or None."""
    from .. import _core  # noqa: F401 - loads the core's libgomp, so the handle below is that one

    for soname in ("libgomp.so.1", "libomp.so", "libiomp5.so"):
        try:
            lib = ctypes.CDLL(soname, mode=ctypes.RTLD_GLOBAL)
            lib.omp_get_max_threads.restype = ctypes.c_int
            return lib
        except (OSError, AttributeError):
            continue
    return None


@contextlib.contextmanager
def capped_threads(threads: int) -> Iterator[None]:
    """Run the body with at most ``threads`` OpenMP threads per parallel region.

    ``omp_set_num_threads`` sets the calling thread's value, so this caps the task's own
    thread (where the core runs) whatever the worker's environment says, and restores it
    for the next task the worker thread runs.
    """
    lib = _openmp()
    if lib is None:
        yield
        return
    before = lib.omp_get_max_threads()
    lib.omp_set_num_threads(int(threads))
    try:
        yield
    finally:
        lib.omp_set_num_threads(before)


def reset_peak_memory() -> bool:
    """Start measuring this process's peak resident memory afresh (Linux: writing 5 to
    ``/proc/self/clear_refs``); False where that is not possible."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def peak_memory_mb() -> Optional[float]:
    """Peak resident memory of this process since the last reset, in MB."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return round(int(line.split()[1]) / 1024.0, 1)
    except OSError:
        pass
    with contextlib.suppress(Exception):
        return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)
    return None
