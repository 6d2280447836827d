"""Refuse sizes the machine cannot hold, before allocating them (issue 11, item 3).

Builders and lists estimate the bytes a request needs from measured bytes per
particle / pair and compare it with the memory this process can still get: the
kernel's ``MemAvailable`` (Linux ``/proc/meminfo``), capped by the cgroup limit
(``/sys/fs/cgroup/memory.max`` minus ``memory.current``) when one is set. A request
above it raises :class:`InsufficientMemoryError` naming the size, the estimate, what
is available and what to do; numpy would otherwise fail half-way (or the kernel's OOM
killer would end the job) after minutes of work. Where the available memory cannot be
read (not Linux), nothing is refused.

``ASE_LSM_MEMORY_LIMIT`` (bytes, optional) lowers the limit, e.g. to keep a job
within its share of a shared machine.
"""
import os

GiB = float(2 ** 30)


class InsufficientMemoryError(MemoryError):
    """A requested lattice, packing or list would not fit in the available memory."""


def _read_int(path):
    try:
        with open(path) as fh:
            text = fh.read().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def available_memory():
    """Bytes this process can still allocate, or None when unknown."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    limit = _read_int("/sys/fs/cgroup/memory.max")
    if limit is not None:
        used = _read_int("/sys/fs/cgroup/memory.current") or 0
        room = max(limit - used, 0)
        avail = room if avail is None else min(avail, room)
    env = os.environ.get("ASE_LSM_MEMORY_LIMIT")
    if env:
        try:
            cap = int(float(env))
        except ValueError:
            raise ValueError(f"ASE_LSM_MEMORY_LIMIT must be a number of bytes, got "
                             f"{env!r}") from None
        avail = cap if avail is None else min(avail, cap)
    return avail


def refuse_huge(nbytes, what, fix):
    """Raise InsufficientMemoryError if ``nbytes`` exceed the available memory.

    Parameters
    ----------
    nbytes : float
        Estimated peak bytes of the request.
    what : str
        The request, with its size (e.g. "a triangular lattice of 1e12 particles").
    fix : str
        What to do instead.
    """
    avail = available_memory()
    if avail is None or nbytes <= avail:
        return
    raise InsufficientMemoryError(
        f"{what} needs about {nbytes / GiB:,.3g} GiB ({nbytes:,.0f} bytes), but only "
        f"{avail / GiB:,.3g} GiB are available on this machine: {fix}.")
