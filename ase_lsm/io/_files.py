"""File safety shared by every writer: no silent overwrite, atomic replace, clear errors.

A *new* output file is refused if the path exists, unless ``overwrite=True``
(ASE's ``Trajectory`` truncates silently; a lost multi-day run is worth one keyword).
Checkpoints are written to a temporary file in the same directory and moved into
place with :func:`os.replace`, which is atomic on POSIX and Windows, so a crash or an
exception during the write leaves the previous checkpoint untouched.
"""
import os
import tempfile
from contextlib import contextmanager


class LSMFileError(ValueError):
    """A file cannot be read as what it claims to be (corrupt, truncated, foreign).

    The message always names the file and what is wrong with it.
    """

    def __init__(self, path, what):
        self.path = os.fspath(path)
        self.what = what
        super().__init__(f"{self.path}: {what}")


def check_new_path(path, overwrite):
    """Raise FileExistsError if ``path`` exists and ``overwrite`` is false."""
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise FileExistsError(
            f"{path} exists; refusing to overwrite it (pass overwrite=True to replace "
            "it, or choose another file name)")
    return path


def _remove_leftovers(d, prefix, age=60.0):
    """Temporary files of an earlier write of the same target that was killed
    mid-write (SIGKILL leaves them; any other failure removes its own), older than
    ``age`` seconds (a concurrent writer's fresh one is left alone)."""
    import time
    try:
        names = os.listdir(d)
    except OSError:
        return
    now = time.time()
    for name in names:
        if name.startswith(prefix) and name.endswith(".tmp"):
            p = os.path.join(d, name)
            try:
                if now - os.path.getmtime(p) > age:
                    os.remove(p)
            except OSError:
                pass


@contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path``; on success move it onto ``path``.

    On any exception the temporary file is removed and ``path`` is left as it was;
    leftovers of a write that was killed (``.<name>.*.tmp``, older than a minute)
    are removed first.
    """
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    prefix = "." + os.path.basename(path) + "."
    _remove_leftovers(d, prefix)
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=".tmp", dir=d)
    os.close(fd)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise


def check_new_path_on_root(path, overwrite, comm=None):
    """:func:`check_new_path` on rank 0, raised on every rank (no rank left waiting).

    Returns the path on rank 0 and None elsewhere.
    """
    if comm is None or getattr(comm, "size", 1) == 1:
        return check_new_path(path, overwrite)
    err = None
    if comm.rank == 0:
        try:
            check_new_path(path, overwrite)
        except FileExistsError as e:
            err = str(e)
    err = comm.bcast(err, root=0)
    if err is not None:
        raise FileExistsError(err)
    return os.fspath(path) if comm.rank == 0 else None
