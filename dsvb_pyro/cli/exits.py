"""Exit codes and error reporting shared by every command (`fit`, `ppc`, `experiment`, `describe`).

=====  ===========================================================================
code   meaning
=====  ===========================================================================
0      success
1      internal error: an uncaught exception (a bug; the traceback is printed)
2      usage error: unknown flag, missing argument, a flag value of the wrong type,
       not finite or out of range (reported by argparse, with the usage line)
3      data or configuration error: a missing, empty, truncated, corrupt, foreign
       or incompatible file; bad values in the data; an unknown scenario or
       configuration; a refused ``--resume`` or overwrite; an untrusted pickle
4      ``experiment`` only: the grid ran, but some of its runs failed (see failures.log)
130    interrupted (Ctrl-C): what finished is kept, rerun to continue
143    terminated (SIGTERM, as a job scheduler stops a job): as 130
=====  ===========================================================================

Every error other than 1 is one line on stderr, ``error: ...``, naming the file,
column, flag or value at fault; data that are read but look wrong (``DataWarning``) give one
``warning: ...`` line each.
"""

from __future__ import annotations

import argparse
import errno
import math
import os
import signal
import sys
import traceback
import warnings

from ..runs.folder import RefusedError  # noqa: F401  (the commands raise it; exit code 3)

OK = 0
INTERNAL = 1
USAGE = 2
DATA = 3
RUNS_FAILED = 4
INTERRUPTED = 130

EPILOG = (
    "exit codes: 0 ok; 1 internal error (a bug: traceback printed); 2 usage error (bad flag or flag value); "
    "3 data or configuration error (bad or missing file, bad data, refused --resume or overwrite, untrusted pickle, "
    "a file system error); 130 interrupted; 143 terminated (SIGTERM)"
)
EXPERIMENT_EPILOG = EPILOG.replace(
    "; 130 interrupted", "; 4 some runs of the grid failed (see failures.log); 130 interrupted"
)


TERMINATED = 143  # 128 + SIGTERM, as a shell reports a process a job scheduler stopped


class Terminated(KeyboardInterrupt):
    """SIGTERM (a job scheduler's stop), raised where the process is, and handled as Ctrl-C is."""


def data_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that are the user's data or configuration, not a bug: exit code 3."""
    from ..config import ConfigError
    from ..data.schema import DataError
    from ..files.checksums import ChecksumError
    from ..files.locks import LockedError

    return (DataError, ConfigError, RefusedError, LockedError, ChecksumError)


def _what_now(exc: KeyboardInterrupt, interrupted: str) -> str:
    """The interruption line's advice: the command's own, unless what was interrupted set one (a run stopped
    before its first checkpoint has nothing to resume)."""
    return f"interrupted: {exc.args[0]}" if exc.args and isinstance(exc.args[0], str) else interrupted


def _data_warning() -> type[Warning]:
    from ..data.schema import DataWarning

    return DataWarning


#: What an OSError's errno means, said plainly (the path follows).
_REASONS = {
    errno.ENOSPC: "no space left on the device holding",
    errno.EDQUOT: "the disk quota is used up for",
    errno.EROFS: "read-only file system at",
    errno.EACCES: "permission denied for",
    errno.EPERM: "operation not permitted on",
    errno.ENOTDIR: "a part of this path is a file, not a folder:",
    errno.EISDIR: "a folder where a file is expected:",
    errno.ENOENT: "no such file or folder:",
    errno.EEXIST: "already exists:",
    errno.EMFILE: "too many open files (the process's limit) while opening",
    errno.ENFILE: "too many open files (the system's limit) while opening",
    errno.ELOOP: "too many levels of symbolic links (a symlink loop) at",
    errno.ENAMETOOLONG: "the file name is too long:",
    errno.EFBIG: "the file grew beyond the size allowed:",
    errno.EIO: "input/output error (a failing disk or a lost network file system) at",
}


def os_error_line(exc: OSError) -> str:
    """An OSError as one plain line: what went wrong and the path."""
    reason = _REASONS.get(exc.errno)
    if exc.errno == errno.EEXIST and exc.filename is not None and os.path.isfile(exc.filename):
        reason = _REASONS[errno.ENOTDIR]  # mkdir of a folder whose path runs through a regular file
    where = exc.filename if exc.filename is not None else ""
    if exc.filename2 is not None:
        where = f"{where} -> {exc.filename2}"
    if reason is None:
        return one_line(exc)
    return f"{reason} {where}".strip() if where else reason.rstrip(": ").removesuffix(" at").removesuffix(" for")


def one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return " ".join(text.split())


def _on_sigterm(signum, frame):
    raise Terminated()


def guarded(body, interrupted: str = "interrupted", extra_errors: tuple = ()) -> int:
    """Run `body()` (returning an exit code or None) and map what it raises to the exit codes above.

    SIGTERM is handled as Ctrl-C is (atomic writes leave no temporary file, what is finished is kept),
    with its own exit code 143; every OSError is exit 3 with its path and a plain reason."""
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (a notebook's worker): leave the default
        pass
    try:
        data_warning = _data_warning()
        with warnings.catch_warnings():
            warnings.simplefilter("always", data_warning)
            shown = warnings.showwarning
            warnings.showwarning = lambda message, category, *a, **k: (
                print(f"warning: {one_line(message)}", file=sys.stderr, flush=True)
                if issubclass(category, data_warning)
                else shown(message, category, *a, **k)
            )
            rc = body()
        return OK if rc is None else rc
    except data_errors() + tuple(extra_errors) as e:
        print(f"error: {one_line(e)}", file=sys.stderr, flush=True)
        return DATA
    except OSError as e:
        print(f"error: {os_error_line(e)}", file=sys.stderr, flush=True)
        return DATA
    except Terminated as e:
        line = _what_now(e, interrupted)
        print(f"\nterminated (SIGTERM): {line.removeprefix('interrupted: ')}", file=sys.stderr, flush=True)
        return TERMINATED
    except KeyboardInterrupt as e:
        print(f"\n{_what_now(e, interrupted)}", file=sys.stderr, flush=True)
        return INTERRUPTED
    except Exception as e:  # noqa: BLE001 - a bug: say so, with the traceback, and exit 1
        traceback.print_exc(file=sys.stderr)
        print(f"internal error: {type(e).__name__}: {one_line(e)}", file=sys.stderr, flush=True)
        return INTERNAL
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


# ---------------------------------------------------------------------------- argparse types
def _number(kind, text: str, lo=None, hi=None, lo_open: bool = False, hi_open: bool = False):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected {'an integer' if kind is int else 'a number'}, got {text!r}"
        ) from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    below = lo is not None and (value <= lo if lo_open else value < lo)
    above = hi is not None and (value >= hi if hi_open else value > hi)
    if below or above:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        span = f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"
        raise argparse.ArgumentTypeError(f"must be in {span}, got {text}")
    return value


def int_range(lo=None, hi=None):
    """An argparse type: an integer in [lo, hi]."""
    f = lambda text: _number(int, text, lo, hi)  # noqa: E731
    f.__name__ = "int"
    return f


def float_range(lo=None, hi=None, lo_open: bool = False, hi_open: bool = False):
    """An argparse type: a finite number in [lo, hi] (open ends with lo_open / hi_open)."""
    f = lambda text: _number(float, text, lo, hi, lo_open, hi_open)  # noqa: E731
    f.__name__ = "float"
    return f


#: The figure formats matplotlib writes here.
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps")


def plot_path(text: str):
    """An argparse type: a figure's file name, with a suffix matplotlib writes."""
    from pathlib import Path

    p = Path(text)
    if p.suffix.lower() not in PLOT_SUFFIXES:
        raise argparse.ArgumentTypeError(f"{text!r}: a figure needs one of the suffixes {', '.join(PLOT_SUFFIXES)}")
    return p


MAX_SEED = 2**32 - 1
seed_type = int_range(0, MAX_SEED)
positive_int = int_range(1)


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr (exit code 2), not the whole usage."""

    def error(self, message: str):
        self.exit(USAGE, f"{self.prog}: error: {' '.join(message.split())} (see --help)\n")
