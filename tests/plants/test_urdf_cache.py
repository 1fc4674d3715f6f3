"""The URDF cache (``$SIMXVAL_CACHE/urdf/<digest>/``): its files are checked before use and rebuilt when edited;
an unwritable cache is a one-line error naming the folder; a failed write leaves no temporary file behind."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import harness
import plants
from plants import Plant, URDFError
from plants.builtin import pendulum

MODELS = Path(plants.__file__).parent / "models"
REPO = Path(plants.__file__).parent.parent


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    """A fresh, empty cache folder for this test (SIMXVAL_CACHE)."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("SIMXVAL_CACHE", str(folder))
    return folder


def _user_urdf(tmp_path: Path) -> Path:
    """pendulum2's URDF as a user file: its plant is prepared afresh for each test."""
    path = tmp_path / "user_pendulum2.urdf"
    path.write_text((MODELS / "pendulum2.urdf").read_text())
    return path


def _tamper(path: Path) -> str:
    """Double the last link's mass in a cached URDF as a user editing it would; return the original text."""
    original = path.read_text()
    start = original.rindex('<mass value="') + len('<mass value="')
    end = original.index('"', start)
    path.write_text(original[:start] + repr(2 * float(original[start:end])) + original[end:])
    assert path.read_text() != original
    return original


def _run(code: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=REPO,
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=300,
    )


# ------------------------------------------------------------------------------------------------------
# verification


def test_files_land_in_the_cache_folder(cache, tmp_path):
    prepared = Plant.from_urdf(_user_urdf(tmp_path)).prepared
    reference_text, engine_text = prepared.texts
    assert prepared.engine_path.parent.parent == prepared.reference_path.parent.parent == cache / "urdf"
    assert prepared.engine_path.read_text() == engine_text
    assert prepared.reference_path.read_text() == reference_text


def test_edited_file_is_rebuilt_before_the_next_use(cache, tmp_path):
    plant = Plant.from_urdf(_user_urdf(tmp_path))
    for path in (plant.prepared.engine_path, plant.prepared.reference_path):
        original = _tamper(path)
        assert plant.prepared.engine_path.parent == path.parent
        assert path.read_text() == original


def test_engine_built_after_an_edit_sees_the_right_model(cache, tmp_path, tol, make):
    # Engines read plant.prepared.engine_path when they are built: the access itself restores the file,
    # so the engine's M(q) is still the reference's (a doubled mass would be off by tens of percent).
    plant = Plant.from_urdf(_user_urdf(tmp_path))
    _tamper(plant.prepared.engine_path)
    engine = make("mujoco", plant)
    q = np.array([0.4, -0.7])
    m_ref = plant.reference().mass_matrix(q)
    assert np.linalg.norm(engine.mass_matrix(q) - m_ref) / np.linalg.norm(m_ref) <= tol.AUDIT_MASS_REL


def test_deleted_file_is_rebuilt(cache, tmp_path):
    plant = Plant.from_urdf(_user_urdf(tmp_path))
    plant.prepared.engine_path.unlink()
    assert plant.prepared.engine_path.read_text() == plant.prepared.texts[1]


def test_intact_files_are_not_rewritten(cache, tmp_path):
    plant = Plant.from_urdf(_user_urdf(tmp_path))
    paths = (plant.prepared.engine_path, plant.prepared.reference_path)
    before = [os.stat(p) for p in paths]
    for _ in range(3):
        _ = plant.prepared
    again = Plant.from_urdf(plant.urdf, name="again")  # another plant with the same content: same folder
    assert again.prepared.engine_path == paths[0]
    after = [os.stat(p) for p in paths]
    assert [(s.st_ino, s.st_mtime_ns) for s in before] == [(s.st_ino, s.st_mtime_ns) for s in after]


def test_edit_between_runs_is_caught_by_the_next_process(cache, tmp_path):
    # Run 1 prepares the plant; the engine URDF is then edited on disk; run 2 (a new process) must get the
    # original content back, not the edited file.
    urdf = _user_urdf(tmp_path)
    code = f"""
        from plants import Plant
        print(Plant.from_urdf({str(urdf)!r}).prepared.engine_path)
    """
    first = _run(code, {"SIMXVAL_CACHE": str(cache)})
    assert first.returncode == 0, first.stderr
    engine_path = Path(first.stdout.strip())
    original = _tamper(engine_path)
    second = _run(code, {"SIMXVAL_CACHE": str(cache)})
    assert second.returncode == 0, second.stderr
    assert Path(second.stdout.strip()) == engine_path
    assert engine_path.read_text() == original


# ------------------------------------------------------------------------------------------------------
# unwritable cache
# The tests may run as root, for whom a chmod'ed read-only folder is still writable; a cache path that goes
# through a regular FILE is unwritable for everyone (mkdir fails with NotADirectoryError / FileExistsError).


def _assert_cache_error(info, folder: Path) -> None:
    message = str(info.value)
    assert "\n" not in message, message
    assert str(folder) in message, message
    assert "SIMXVAL_CACHE" in message, message


@pytest.fixture
def a_file(tmp_path) -> Path:
    path = tmp_path / "not_a_folder"
    path.write_text("a regular file\n")
    return path


def test_cache_below_a_file(tmp_path, monkeypatch, a_file):
    folder = a_file / "sub"
    monkeypatch.setenv("SIMXVAL_CACHE", str(folder))
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(_user_urdf(tmp_path))
    _assert_cache_error(info, folder)


def test_cache_is_a_file(tmp_path, monkeypatch, a_file):
    monkeypatch.setenv("SIMXVAL_CACHE", str(a_file))
    with pytest.raises(URDFError) as info:
        Plant.from_urdf(_user_urdf(tmp_path))
    _assert_cache_error(info, a_file)


def test_unwritable_home_for_a_builtin_plant(monkeypatch, a_file):
    # No SIMXVAL_CACHE and a HOME that cannot hold ~/.cache: even a built-in plant says what to do.
    monkeypatch.delenv("SIMXVAL_CACHE", raising=False)
    monkeypatch.setenv("HOME", str(a_file))
    with pytest.raises(URDFError) as info:
        pendulum(1)
    _assert_cache_error(info, a_file / ".cache" / "simxval")


def test_registered_builtin_plant_with_an_unwritable_cache(monkeypatch, a_file):
    # a plant already built (and registered) in this process under another cache
    plant = plants.get("pendulum1")
    monkeypatch.setenv("SIMXVAL_CACHE", str(a_file / "sub"))
    with pytest.raises(URDFError) as info:
        harness.audit(plant, "mujoco", samples=1)
    _assert_cache_error(info, a_file / "sub")


def test_readable_complete_cache_needs_no_write(cache, tmp_path, monkeypatch):
    # A cache that holds the right files is used as it is: nothing is written, so it may be read-only.
    plant = Plant.from_urdf(_user_urdf(tmp_path))
    folder = plant.prepared.engine_path.parent
    stats = sorted((p.name, os.stat(p).st_mtime_ns) for p in folder.iterdir())
    monkeypatch.setattr("plants.urdf_cache._write_atomic", _no_write)
    monkeypatch.setattr("plants.urdf_cache._verified_files", {})  # as in a new process: compare the bytes
    assert Plant.from_urdf(plant.urdf, name="again").prepared.engine_path.parent == folder
    assert sorted((p.name, os.stat(p).st_mtime_ns) for p in folder.iterdir()) == stats


def _no_write(path, data):
    raise AssertionError(f"{path} was written although it was intact")


def test_full_disk_leaves_no_temporary_file(tmp_path, monkeypatch):
    # A real failing write: the child process may write files of at most 200 bytes (RLIMIT_FSIZE, SIGXFSZ
    # ignored), so the kernel cuts the cache write short with EFBIG, as a full disk does with ENOSPC.
    cache = tmp_path / "cache"
    urdf = _user_urdf(tmp_path)
    code = f"""
        import resource, signal, sys
        from plants import Plant, URDFError
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
        try:
            Plant.from_urdf({str(urdf)!r})
        except URDFError as exc:
            print(exc)
            sys.exit(3)
    """
    result = _run(code, {"SIMXVAL_CACHE": str(cache)})
    assert result.returncode == 3, (result.stdout, result.stderr)
    message = result.stdout.strip()
    assert "\n" not in message and str(cache) in message and "SIMXVAL_CACHE" in message, message
    assert cache.is_dir()  # the write really started
    leftovers = [p for p in cache.rglob("*") if p.is_file()]
    assert leftovers == [], leftovers
    # and once there is room again, the same cache works
    monkeypatch.setenv("SIMXVAL_CACHE", str(cache))
    plant = Plant.from_urdf(urdf)
    assert plant.prepared.engine_path.read_text() == plant.prepared.texts[1]
