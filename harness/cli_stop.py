"""How ``simxval`` stops: Ctrl-C and SIGTERM unwind a run with the true counts of the cases kept, and on the
command line a forked watchdog kills a run stuck in C code and reports a run killed by a signal.

``main`` (``harness.cli``) calls :func:`begin_command`, :func:`sigterm_as_interrupt` and, after a stop,
:func:`stopped_message`; ``simxval run`` calls :func:`start_watchdog` and :func:`announce_run`.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import typer

INTERRUPTED = "interrupted"
TERMINATED = "terminated (SIGTERM)"
NO_HANDLER = object()
#: Seconds a run may take to stop after Ctrl-C or SIGTERM before its watchdog (``start_watchdog``) kills it: an
#: interrupted run stores what finished and stops its workers in about 1 s (a local Dask cluster in up to 6 s:
#: DASK_STOP_TIMEOUT_S, then DASK_CONNECT_TIMEOUT_S); a run stuck in an engine's C code (a MuJoCo compile of a
#: 10^4-link chain took over 400 s) cannot run Python's signal handler at all.
STOP_GRACE_S = 10.0

#: (output folder, case ids) of the run this process is doing, once known (the messages after a stop count them)
_run: list[tuple[str, list[str]]] = []
#: the write end of the pipe to the watchdog of this run (``start_watchdog``), if there is one
_report_fd: list[int] = []
#: whether main() runs as the command line (no argv): only then may ``simxval run`` fork its watchdog
_command_line: list[bool] = [False]


def begin_command(command_line: bool) -> None:
    """Start a command of ``main``: no run announced yet; ``command_line`` (no argv given) lets ``simxval run``
    fork its watchdog."""
    _command_line[0] = command_line
    _run.clear()


def _kept(out_dir: str, case_ids: list[str]) -> int:
    """How many of ``case_ids`` are stored in ``out_dir`` with a final status (what --resume keeps)."""
    from harness.results.store import FINAL_STATUSES, RunFolder

    try:
        folder = RunFolder(out_dir)
    except Exception:  # noqa: BLE001 - a folder that cannot be read keeps nothing
        return 0
    kept = 0
    for case_id in case_ids:
        try:
            record = folder.load_record(case_id)
        except Exception:  # noqa: BLE001 - an unreadable case is not kept
            record = None
        kept += record is not None and record.get("status") in FINAL_STATUSES
    return kept


def _counts(run: tuple[str, list[str]] | None) -> str:
    """'; K of N cases finished and are kept, L are not (--resume runs them)' for ``run``, or '' without one."""
    if run is None:
        return ""
    out_dir, case_ids = run
    kept, total = _kept(out_dir, case_ids), len(case_ids)
    rest = total - kept
    tail = f", {rest} not (--resume runs them)" if rest else ""
    return f"; {kept} of {total} cases finished and are kept{tail}"


def stopped_message(how: str) -> str:
    """The one line after a stop (Ctrl-C, SIGTERM): neutral outside a run, with the true counts inside one."""
    return f"simxval: {how}{_counts(_run[-1] if _run else None)}"


def announce_run(out_dir: str, case_ids: list[str]) -> None:
    """The run's folder and cases, for the message after a stop; also to the watchdog, if there is one."""
    _run.append((out_dir, case_ids))
    _tell_watchdog(["run", out_dir, case_ids])


def _tell_watchdog(message: list) -> None:
    if _report_fd:
        try:
            os.write(_report_fd[0], json.dumps(message).encode() + b"\n")  # the watchdog reads while it waits
        except OSError:
            pass


def _finished() -> None:
    """At a normal interpreter exit (an error or a traceback included): the watchdog has nothing to say."""
    _tell_watchdog(["done"])


def start_watchdog() -> None:
    """On the command line: fork a watchdog of this process for ``simxval run`` (this process does the run).

    Python runs signal handlers only between bytecodes of the main thread, so a run stuck in an engine's C code
    (a MuJoCo compile of a huge model) never stops on Ctrl-C or SIGTERM, and a process that dies of a signal
    (os.abort in a controller of a serial run, a segfault, the OOM killer) says nothing. The watchdog hears of
    every signal at once through ``signal.set_wakeup_fd`` (written by the C-level handler) and of the run's
    folder and cases from ``announce_run``: STOP_GRACE_S after Ctrl-C or SIGTERM it kills a run that has not ended
    (SIGKILL: exit code 137; the workers die with it) and says so in one line; if this process ends without
    exiting normally, it says that in one line, with the cases kept."""
    import atexit
    import signal
    import threading

    if not (_command_line[0] and hasattr(os, "fork")) or threading.current_thread() is not threading.main_thread():
        return
    signals_r, signals_w = os.pipe()
    info_r, info_w = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    if os.fork() == 0:
        code = 0
        try:
            os.close(signals_w)
            os.close(info_w)
            _watchdog(parent, signals_r, info_r)
        except BaseException:  # noqa: BLE001 - the watchdog never prints a traceback of its own
            code = 1
        finally:
            os._exit(code)
    os.close(signals_r)
    os.close(info_r)
    os.set_blocking(signals_w, False)
    signal.set_wakeup_fd(signals_w, warn_on_full_buffer=False)
    _report_fd.append(info_w)
    atexit.register(_finished)


def _watchdog(parent: int, signals_r: int, info_r: int) -> None:
    """The watchdog's loop (see ``start_watchdog``); returns when ``parent`` has ended or been killed."""
    import select
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: it is the run's
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    pidfd = os.pidfd_open(parent) if hasattr(os, "pidfd_open") else None
    info = b""
    stop: tuple[int, float] | None = None
    while True:
        watched = [fd for fd in (signals_r, info_r, pidfd) if fd is not None]
        ready, _, _ = select.select(watched, [], [], 0.1)
        if signals_r in ready:
            for number in os.read(signals_r, 512):
                if stop is None and number in (signal.SIGINT, signal.SIGTERM):
                    stop = (number, time.monotonic())
        if info_r in ready:
            chunk = os.read(info_r, 1 << 16)
            info += chunk
            if not chunk:
                info_r = None
        gone = pidfd in ready if pidfd is not None else os.getppid() != parent
        if gone:
            if info_r is not None:
                os.set_blocking(info_r, False)
                try:
                    while chunk := os.read(info_r, 1 << 16):
                        info += chunk
                except BlockingIOError:
                    pass
            messages = _messages(info)
            if ["done"] not in messages:
                number = _exit_signal(parent)
                what = f"signal {number} ({_signal_name(number)})" if number else "a signal"
                typer.echo(
                    f"simxval: error: the run was killed by {what}, in an engine or controller or from outside "
                    f"(--executor process confines a crash to its case){_counts(_announced(messages))}",
                    err=True,
                )
            return
        if stop is not None and time.monotonic() - stop[1] > STOP_GRACE_S:
            os.kill(parent, signal.SIGKILL)
            how = TERMINATED if stop[0] == signal.SIGTERM else INTERRUPTED
            typer.echo(
                f"simxval: {how}; killed the run, which did not stop within {STOP_GRACE_S:g} s (stuck in an "
                f"engine's code?){_counts(_announced(_messages(info)))}",
                err=True,
            )
            return


def _messages(info: bytes) -> list:
    out = []
    for line in info.splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            pass
    return out


def _announced(messages: list) -> tuple[str, list[str]] | None:
    """The (output folder, case ids) the run announced (``announce_run``), if it got that far."""
    runs = [m for m in messages if isinstance(m, list) and len(m) == 3 and m[0] == "run"]
    return (str(runs[-1][1]), [str(c) for c in runs[-1][2]]) if runs else None


def _exit_signal(pid: int) -> int | None:
    """The signal that ended ``pid``, read from /proc while it is a zombie (Linux), else None."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = int(stat.rsplit(")", 1)[1].split()[49])  # field 52, exit_code (Linux >= 3.5)
    except (OSError, ValueError, IndexError):
        return None
    return (status & 0x7F) or None


def _signal_name(number: int) -> str:
    import signal

    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def sigterm_as_interrupt(received: list[int]) -> object:
    """Make SIGTERM unwind like Ctrl-C: it raises KeyboardInterrupt in the main thread, so the workers are
    stopped and the finished cases stored (further SIGTERMs are ignored meanwhile; SIGKILL still works).
    Returns the previous handler, or NO_HANDLER off the main thread (where none can be installed).

    Python runs the handler only between bytecodes of the main thread: a main thread stuck in C code (an engine
    compiling a huge model for the model check) never runs it; on the command line ``simxval run``'s watchdog
    (``start_watchdog``) kills such a run STOP_GRACE_S after the signal."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return NO_HANDLER

    def on_sigterm(signum, frame):
        received.append(signum)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, on_sigterm)
