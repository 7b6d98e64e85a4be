"""One writer per folder or file: a lock that a second writer meets with one line naming the holder.

The lock is an OS file lock (``filelock.FileLock`` on ``.dsvb.lock``): the operating system releases it
when its process ends, however it ends, so a lock can never outlive its holder. Beside it, the holder
writes who it is (``.dsvb.lock.json``: pid, host, command, start time), for the message a second
writer gets. A holder file whose lock is free is what a killed holder left: it is taken over with a
note that says whose it was.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import socket
import sys
from pathlib import Path

from filelock import FileLock, Timeout

LOCK_NAME = ".dsvb.lock"


class LockedError(RuntimeError):
    """Another process holds the lock of a folder or file this command would write (exit code 3)."""


def _holder_text(info: dict) -> str:
    return (
        f"process {info.get('pid', '?')} on {info.get('host', '?')} ({info.get('command', '?')}, "
        f"since {info.get('since', '?')})"
    )


class WriterLock:
    """The lock of `target`: a folder (`folder=True`: the lock lives in it) or a file (beside it).

    ``acquire()`` returns at once or raises :class:`LockedError` naming the holder; use it as a
    context manager. `note` receives the line about a taken-over holder file. The (empty) lock file
    stays when released: removing it could let two writers lock two files of one name.
    """

    def __init__(self, target: Path, folder: bool = True, note=None):
        target = Path(target)
        self.target = target
        self.path = target / LOCK_NAME if folder else target.with_name(f".{target.name}.lock")
        self.info_path = self.path.with_name(self.path.name + ".json")
        self._lock = FileLock(str(self.path), timeout=0)
        self._note = note or (lambda line: print(f"note: {line}", file=sys.stderr, flush=True))

    def holder(self) -> dict | None:
        try:
            return json.loads(self.info_path.read_text())
        except (OSError, ValueError):
            return None

    def acquire(self) -> WriterLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._lock.acquire()
        except Timeout:
            who = self.holder()
            raise LockedError(
                f"{self.target} is being written by {_holder_text(who) if who else 'another process'}: "
                "wait for it to finish, or write elsewhere"
            ) from None
        left = self.holder()
        if left and left.get("pid") != os.getpid():
            self._note(f"{self.target}: taking over the lock left by {_holder_text(left)}, whose process has ended")
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": " ".join([os.path.basename(sys.argv[0]), *sys.argv[1:]])[:200],
            "since": _dt.datetime.now().isoformat(timespec="seconds"),
        }
        self.info_path.write_text(json.dumps(info))
        return self

    def release(self) -> None:
        if self._lock.is_locked:
            try:
                self.info_path.unlink()
            except OSError:
                pass
            self._lock.release()

    def __enter__(self) -> WriterLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def writer_of(folder: Path) -> str | None:
    """Who is writing `folder` now (the holder of its lock, as a phrase), or None where no process holds it.

    Only a folder that holds a lock file is probed (a reader leaves no file where there was none)."""
    path = Path(folder) / LOCK_NAME
    if not path.is_file():
        return None
    probe = FileLock(str(path), timeout=0)
    try:
        probe.acquire()
    except Timeout:
        info = WriterLock(Path(folder)).holder()
        return _holder_text(info) if info else "another process"
    except OSError:
        return None  # a read-only folder: nobody writes it
    probe.release()
    return None
