"""Processes: whether one runs, one writer per directory, and workers that end with their parent.

`exclusive_lock` is the lock a study directory (``study.lock``, `studies.grid.study_lock`) and a
training run directory (``train.lock``, `drl.runs.run_lock`) are held with; `process_runs` is
how a lock or a temporary file left by a killed process is told from one in use
(`model.atomic.remove_stale_temporaries`); `end_with_parent` ends a worker process (a study's
cells, SCA/BCD's starts) when the process that started it ends, however it ends.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = ["end_with_parent", "exclusive_lock", "lock_holder", "process_runs"]


def process_runs(pid: int) -> bool:
    """Whether a process `pid` runs on this machine (as any user)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it runs, as another user
        return True
    except (OverflowError, ValueError):
        return False
    return True


def _read_pid(handle: int) -> int | None:
    os.lseek(handle, 0, os.SEEK_SET)
    text = os.read(handle, 64).decode("ascii", "replace").strip()
    return int(text) if text.isdigit() else None


def _who(handle: int) -> str:
    holder = _read_pid(handle)
    return f"pid {holder}" if holder is not None else "a process starting up"


def lock_holder(path) -> str | None:
    """Who holds the lock file `path` ("pid 123"), or None if nobody does (or there is no such
    file), found without taking the lock: for a reader that may not write there."""
    import fcntl

    try:
        handle = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(handle, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _who(handle)
    finally:
        os.close(handle)
    return None


@contextlib.contextmanager
def exclusive_lock(
    path, busy: Callable[[str], Exception], warn: Callable[[str], None] | None = None
) -> Iterator[Path]:
    """Hold the lock file `path` (its parent must exist), writing this process's pid into it.

    The lock is an ``flock`` on the file, which the system drops when its holder ends, however
    it ends: a file left by a holder that was killed is taken over, with a line on stderr. The
    file is removed on release, also on an exception. If another process holds it,
    ``busy(who)`` is raised, `who` naming the holder ("pid 123"). `warn` says the takeover
    (default: a line on stderr).
    """
    import fcntl

    path = Path(path)
    while True:
        handle = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            who = _who(handle)
            os.close(handle)
            raise busy(who) from None
        except BaseException:
            os.close(handle)
            raise
        try:
            same = os.path.samestat(os.fstat(handle), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(handle)  # its holder removed the file as we opened it: take the new one
    try:
        previous = _read_pid(handle)
        if previous is not None and previous != os.getpid():
            state = "no longer runs" if not process_runs(previous) else "no longer holds it"
            message = f"{path} was left by pid {previous}, which {state}; taking the lock over"
            if warn is None:
                print(f"warning: {message}", file=sys.stderr)
            else:
                warn(message)
        os.ftruncate(handle, 0)
        os.lseek(handle, 0, os.SEEK_SET)
        os.write(handle, f"{os.getpid()}\n".encode())
        os.fsync(handle)
        try:
            yield path
        finally:
            # Remove the file before dropping the lock: a process that opened it meanwhile sees
            # that the path no longer names its file and opens a new one.
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
    finally:
        os.close(handle)


def end_with_parent(parent: int) -> None:
    """Make this worker process end when `parent` (the process that started it) does.

    A worker blocked waiting for its next task would otherwise outlive a parent killed with
    SIGKILL, reparented to init and holding its memory. On Linux the kernel sends SIGKILL the
    moment the parent ends (``prctl(PR_SET_PDEATHSIG)``); elsewhere, and as a backstop, a daemon
    thread polls the parent's pid and ends the process when it changes.
    """
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # 1: PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent ended before the prctl took effect
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="end-with-parent", daemon=True).start()
