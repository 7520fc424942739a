"""Atomic file writes: every file jaxcab writes goes through here.

A file is written to a temporary name in its own folder, flushed and ``fsync``-ed, renamed
over the target (``os.replace``, atomic on POSIX) and the folder is ``fsync``-ed, so a process
killed at any point leaves either the old file or the whole new one, never a half-written
file. The file gets the usual mode for a new file (0o666 less the umask, 0o644 typically),
not the 0o600 of ``tempfile.mkstemp``.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Iterator
from pathlib import Path


def _umask() -> int:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    old = os.umask(0o022)  # no /proc: read it by setting it (and put it back at once)
    os.umask(old)
    return old


def fsync_dir(folder: str | Path) -> None:
    """``fsync`` a folder (makes a rename in it durable); a no-op where not supported."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path`` (same suffix); on a clean exit the file written
    there is fsync-ed, given the normal mode and renamed to ``path``; on an error it is removed.

    For writers that take a file name (``np.savez``, astropy ``writeto``)::

        with atomic_path("mock.npz") as tmp:
            np.savez(tmp, ...)
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp{''.join(path.suffixes)}")
    try:
        yield tmp
        if not tmp.is_file():
            raise FileNotFoundError(f"atomic_path: nothing was written to {tmp}")
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    fsync_dir(path.parent)


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see the module docstring)."""
    with atomic_path(path) as tmp, open(tmp, "xb") as fh:
        fh.write(data)


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (see the module docstring)."""
    write_bytes_atomic(path, text.encode("utf-8"))


def save_figure(fig, path: str | Path, **savefig_kw) -> None:
    """``fig.savefig`` to ``path`` atomically (the format from the suffix of ``path``)."""
    fmt = savefig_kw.pop("format", Path(path).suffix.lstrip(".") or None)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, **savefig_kw)
