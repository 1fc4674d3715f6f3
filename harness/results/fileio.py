"""Whole-file writes and safe reads, below any folder layout: a write goes to a hidden temporary
(``.<name>.<pid>.tmp``) and is renamed (a failed write removes its temporary), a read opens regular files only (a
FIFO or a device reads as missing, never hangs), and a lock file is created whole or not at all. ``RunFolder``
(``harness.results.store``) builds on these.
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import os
import stat
from pathlib import Path
from typing import Any, Callable

import numpy as np


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` to a hidden temporary beside ``path``, then rename it to ``path``; on any failure the
    temporary is removed and the error raised (so a full disk leaves nothing behind). Inside an output folder,
    write through ``RunFolder.write_file``, which also refuses symbolic links."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    if tmp.is_symlink():  # a planted link would make write(tmp) write wherever it points
        tmp.unlink()
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def json_default(obj: Any) -> Any:
    """numpy scalars and arrays as their Python values, anything else as its str: ``json.dumps(default=...)``."""
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


def write_json(path: Path, obj: Any) -> None:
    write_atomic(path, lambda tmp: tmp.write_text(json.dumps(obj, indent=2, default=json_default, allow_nan=True)))


class NotARegularFile(OSError):
    """A path that is there but is not a regular file (a FIFO, a device, a socket or a folder)."""


def open_regular(path: str | os.PathLike) -> io.BufferedReader:
    """``path`` opened for binary reading if it is a regular file (symbolic links followed); NotARegularFile (an
    OSError) otherwise. Opened non-blocking and checked on the open handle, so a FIFO never blocks the reader and a
    file swapped after a check is still caught."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise NotARegularFile(f"{path}: not a regular file")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def is_regular_file(path: str | os.PathLike) -> bool:
    """True if ``path`` is a regular file (symbolic links followed); False if missing or anything else."""
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except (OSError, ValueError):
        return False


def read_bytes(path: str | os.PathLike) -> bytes:
    """The content of a regular file; OSError (NotARegularFile for a FIFO, device or folder) otherwise."""
    with open_regular(path) as handle:
        return handle.read()


def read_json(path: Path) -> Any | None:
    """The parsed file, or None if it is missing, not a regular file (never opened: a FIFO does not hang the
    reader) or not whole JSON."""
    try:
        return json.loads(read_bytes(path).decode("utf-8"))
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return None


def sha256_file(path: Path) -> str:
    """The SHA-256 (hex) of a regular file's content, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open_regular(path) as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def pid_alive(pid: int) -> bool:
    """True if a process ``pid`` exists on this machine (one owned by another user counts)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OSError, OverflowError):
        return False
    return True


def create_exclusive(path: Path, data: bytes) -> tuple[int, int]:
    """Create ``path`` holding ``data``, whole from the moment it exists (a hard link to a written temporary);
    FileExistsError if it exists. Where hard links are not supported it is created with O_EXCL and then written.
    Returns its (st_dev, st_ino)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)

    def create(target: Path) -> None:
        fd = os.open(target, flags, 0o644)
        try:
            os.write(fd, data)
        finally:
            os.close(fd)

    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)
    create(tmp)
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.ENOSYS, errno.EXDEV, errno.EMLINK):
            raise
        create(path)
    finally:
        tmp.unlink(missing_ok=True)
    created = os.stat(path, follow_symlinks=False)
    return created.st_dev, created.st_ino


def one_line(exc: OSError) -> str:
    """The first line of an OSError's message (its strerror if any), for a one-line StoreError."""
    return str(exc.strerror or exc).splitlines()[0] if str(exc.strerror or exc) else type(exc).__name__
