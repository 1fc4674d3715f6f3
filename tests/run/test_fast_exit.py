"""``simxval run``'s fast exit (``harness.cli._exit_at_once``): after the atexit handlers and flushed output, and
only when no other thread or child process is alive."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from harness import cli

PROGRAM = textwrap.dedent(
    """
    import atexit, sys, threading
    from harness.cli import _exit_at_once
    atexit.register(lambda: print("atexit ran", flush=True))
    sys.stdout.write("buffered, ")  # flushed before the exit
    if sys.argv[1] == "thread":
        release = threading.Event()
        threading.Thread(target=release.wait, daemon=True).start()
        _exit_at_once(3)
        print("went on,", end=" ")
        release.set()
    else:
        _exit_at_once(3)
    print("normal exit")
    """
)


def run(mode: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", PROGRAM, mode], capture_output=True, text=True, timeout=120)


def test_it_exits_with_the_code_after_the_atexit_handlers_and_the_output():
    done = run("alone")
    assert done.returncode == 3, done.stderr
    assert done.stdout == "buffered, atexit ran\n"


def test_another_thread_alive_means_the_normal_exit():
    done = run("thread")
    assert done.returncode == 0, done.stderr
    assert done.stdout == "buffered, went on, normal exit\natexit ran\n"


def test_only_the_command_line_run_exits_early(monkeypatch):
    """main(argv) (tests, scripts) never ends the process: only ``simxval run`` from the command line does."""
    called = []
    monkeypatch.setattr(cli, "_exit_at_once", called.append)
    monkeypatch.setattr(cli, "_run_finished", [True])
    try:
        cli.main(["--help"])
    except SystemExit as exc:
        assert exc.code == 0
    assert called == []
