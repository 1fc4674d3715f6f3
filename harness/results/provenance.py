"""Provenance: what produced a result (code revision, library versions, machine)."""

from __future__ import annotations

import functools
import platform
import subprocess
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from harness.engines.table import engine_packages

_REPO = Path(__file__).resolve().parents[2]
#: the distributions whose versions a result records: simxval, every built-in engine's (drake included), the stack
_PACKAGES = tuple(dict.fromkeys(("simxval", *engine_packages(), "numpy", "scipy", "pandas")))


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=_REPO, capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


@functools.lru_cache(maxsize=1)
def git_revision() -> dict[str, Any]:
    """``{"revision": sha or None, "dirty": bool or None}`` of the simxval checkout."""
    sha = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {"revision": sha, "dirty": None if status is None else bool(status)}


@functools.lru_cache(maxsize=1)
def package_versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in _PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def provenance() -> dict[str, Any]:
    """Everything needed to say what produced a result, JSON-friendly."""
    return {
        "git": git_revision(),
        "packages": package_versions(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "machine": platform.machine(),
    }
