"""Files that appear whole: the project's one atomic writer, and its one file hash.

`atomic_path(target)` hands out a temporary name beside `target` (same folder, so the final rename is
atomic; the same suffix, for writers that choose a format by it); when the block ends without an
exception the file gets its mode (the replaced file's, or what the umask leaves of rw-rw-rw-) and is
renamed over `target`, else it is removed. A reader sees the old file or the new one, never half.
Everything that writes a result or a cache entry goes through it (here in `fmu`, the lowest layer
that writes files, so that the build cache and the co-simulation share it).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import stat
import tempfile
from pathlib import Path

__all__ = ["atomic_path", "atomic_write", "file_digest", "new_file_mode"]


def new_file_mode(path) -> int:
    """The mode a written file gets: the old file's, or what the umask leaves of rw-rw-rw-."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


@contextlib.contextmanager
def atomic_path(target, sync: bool = True):
    """A temporary path beside `target` to write to; renamed over `target` if the block succeeds."""
    target = Path(target)
    mode = new_file_mode(target)
    fd, staged = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".partial{target.suffix}", dir=target.parent)
    os.close(fd)
    try:
        yield Path(staged)
        if sync:
            with open(staged, "rb") as f:
                os.fsync(f.fileno())
        os.chmod(staged, mode)
        os.replace(staged, target)
    except BaseException:
        Path(staged).unlink(missing_ok=True)
        raise


def atomic_write(path, data, sync: bool = True) -> None:
    """Write `data` (bytes, or an iterable of bytes chunks, written as they come so that a large result is never
    held whole) to `path` through `atomic_path`."""
    with atomic_path(path, sync=False) as staged:
        with open(staged, "wb") as f:
            for chunk in ([data] if isinstance(data, (bytes, bytearray)) else data):
                f.write(chunk)
            f.flush()
            if sync:
                os.fsync(f.fileno())


def file_digest(path) -> str:
    """SHA-256 of a file's bytes, read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
