"""The cache of normalised URDFs: a content-addressed folder (``$SIMXVAL_CACHE``, else ``~/.cache/simxval``)
whose files are written atomically and checked before every use (one ``os.stat`` per file while unchanged,
the bytes after any change or in a new process)."""

from __future__ import annotations

import contextlib
import functools
import os
import secrets
from pathlib import Path

from plants.urdf_read import URDFError


def _cache_dir() -> Path:
    """The simxval cache folder: ``$SIMXVAL_CACHE``, else ``~/.cache/simxval`` (read on every call, cheaply)."""
    return _cache_dir_from(os.environ.get("SIMXVAL_CACHE"), os.environ.get("HOME"))


@functools.lru_cache(maxsize=8)
def _cache_dir_from(base: str | None, home: str | None) -> Path:
    if base:
        return Path(base).expanduser()
    try:
        return Path.home() / ".cache" / "simxval"
    except RuntimeError:  # no HOME and no passwd entry
        message = "cannot find a home folder for the URDF cache; set SIMXVAL_CACHE to a writable folder"
        raise URDFError(message) from None


#: path of a cached file -> (inode, size, mtime_ns, ctime_ns) when this process last found it holding the
#: right bytes. ctime cannot be set from user space, so any write or replace changes the signature.
_verified_files: dict[Path, tuple[int, int, int, int]] = {}


def _signature(stat: os.stat_result) -> tuple[int, int, int, int]:
    return (stat.st_ino, stat.st_size, stat.st_mtime_ns, stat.st_ctime_ns)


def _ensure_file(path: Path, text: str) -> None:
    """Make ``path`` hold ``text`` (UTF-8): trust an unchanged signature, else compare, else rewrite."""
    try:
        stat = os.stat(path)
    except OSError:  # missing, or a path through a file (NotADirectoryError): written below
        stat = None
    if stat is not None and _verified_files.get(path) == _signature(stat):
        return
    data = text.encode()
    if stat is not None:
        try:
            intact = stat.st_size == len(data) and path.read_bytes() == data
        except OSError:
            intact = False
        if intact:
            _verified_files[path] = _signature(stat)  # the stat taken before reading: a later edit shows
            return
    try:
        _write_atomic(path, data)
        _verified_files[path] = _signature(os.stat(path))
    except OSError as exc:
        root = path.parent.parent.parent  # <cache>/urdf/<digest>/<file>
        where = f" ({exc.filename})" if exc.filename else ""
        raise URDFError(
            f"cannot write the URDF cache in {root}: {exc.strerror or exc}{where}; set SIMXVAL_CACHE to a "
            "writable folder"
        ) from None


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file next to ``path`` and rename it over ``path``.

    Readers see the old file or the new one, never a part; a failed write (full disk, quota, file size
    limit) removes the temporary file and raises the OSError.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with open(fd, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
