"""The step loops of the fused recurrences (``fused.py``) compiled from C++, for a GRU memory.

The C++ loops call the same ATen operations, in the same order, as the Python
loops of ``fused.py`` (tests/test_model.py checks both against the plain
recursion), without the interpreter's per-step overhead; with several torch
threads, each thread runs its own block of batch rows through the whole loop
(``fused.row_blocks``).

The C++ is ``fused_loops.cpp``. The build happens once per machine, Python and torch version: the compiled
module is kept in ``~/.cache/dsvb_pyro/`` (``$XDG_CACHE_HOME/dsvb_pyro`` where that is set), named by a hash
of its source and flags, and every later
process, in any virtual environment with the same torch, loads it from there. The build is announced on
stderr with the time it takes; without a compiler the Python loops run, and a warning says why.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

from .backend import current_backend

_NATIVE: dict = {"tried": False, "module": None, "seconds": None, "error": None, "parallel": False}
_LOCK = threading.Lock()  # a second caller waits for the first one's build instead of running the Python loops


def native_loops():
    """The step loops of the fused Functions compiled from C++ (GRU memory), or None.

    Loaded from the build cache (:func:`cache_dir`), or built there once on first use (about a minute,
    announced on stderr). None, and the same loops run in Python, where the backend is not ``compiled``
    (``DSVB_BACKEND=python``) or where building fails (no compiler): a warning says why.
    ``native_status()`` reports the time it took.
    """
    if not current_backend().compiled:
        return None
    with _LOCK:
        _first_use()
    return _NATIVE["module"]


def build_in_background() -> threading.Thread | None:
    """Start :func:`native_loops` on a thread of its own, so that a first build (a compiler's minute) runs
    while the data are simulated or read; the first call in the main thread then waits for it. None where the
    loops are loaded already or not wanted."""
    if _NATIVE["tried"] or not current_backend().compiled:
        return None
    thread = threading.Thread(target=native_loops, name="dsvb-build", daemon=True)
    thread.start()
    return thread


def _first_use() -> None:
    if not _NATIVE["tried"]:
        _NATIVE["tried"] = True
        t0 = time.perf_counter()
        for name, flags, parallel in _BUILDS:
            try:
                _NATIVE["module"] = _load_or_build(name, flags)
                _NATIVE["parallel"], _NATIVE["error"] = parallel, None
                break
            except Exception as e:  # no compiler, no headers, no OpenMP, a failed build: the next build, else Python
                _NATIVE["error"] = f"{type(e).__name__}: {e}"
        if _NATIVE["module"] is None:
            warnings.warn(
                "dsvb_pyro: the compiled step loops are unavailable, using the Python loops "
                f"({_NATIVE['error'][:300]})",
                stacklevel=4,  # the caller of native_loops
            )
        _NATIVE["seconds"] = time.perf_counter() - t0


def cache_dir() -> Path:
    """Where built loops are kept: ``$XDG_CACHE_HOME/dsvb_pyro``, else ``~/.cache/dsvb_pyro``, per Python and
    torch version."""
    import torch

    base = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "dsvb_pyro")
    return Path(base) / f"py{sys.version_info.major}{sys.version_info.minor}-torch{torch.__version__}"


def _build(name: str, flags: tuple[str, ...], target: Path):
    """Compile the loops (announced: about a minute), keep the library at `target` (atomically), load it."""
    from torch.utils.cpp_extension import load_inline

    print(
        f"note: building the compiled step loops once for this machine and torch (about a minute); cached in "
        f"{target.parent}",
        file=sys.stderr,
        flush=True,
    )
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="dsvb_build_") as build:
        module = load_inline(
            name,
            cpp_sources=[_NATIVE_SOURCE],
            extra_cflags=["-O2", *flags],
            extra_ldflags=list(flags),
            functions=["filter_forward", "filter_backward", "gru_forward", "gru_backward"],
            build_directory=build,
        )
        part = target.with_name(f".{target.name}.{os.getpid()}.part")
        shutil.copyfile(Path(build) / f"{name}.so", part)
        os.replace(part, target)
    print(f"note: built the compiled step loops in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    sys.modules[name] = module
    return module


def _load_or_build(name: str, flags: tuple[str, ...]):
    key = hashlib.sha256("\0".join([_NATIVE_SOURCE, *flags]).encode()).hexdigest()[:16]
    target = cache_dir() / f"{name}-{key}.so"
    if not target.is_file():
        from filelock import FileLock

        target.parent.mkdir(parents=True, exist_ok=True)
        # One build per machine: a second process (a grid's other worker) waits here, then loads the first one's.
        with FileLock(str(target.with_name(f".{target.name}.lock"))):
            if not target.is_file():
                return _build(name, flags, target)
    return _load(name, target)


def _load(name: str, target: Path):
    """The built loops at `target`, imported once per process."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, target)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    sys.modules[name] = module
    return module


# With OpenMP the row blocks of a batch run on torch's own threads (at::parallel_for; the extension joins
# the OpenMP runtime torch has loaded); a compiler without it builds the same loops, the blocks run in turn.
_BUILDS = (("dsvb_fused_loops", ("-fopenmp",), True), ("dsvb_fused_loops_serial", (), False))


def native_status() -> dict:
    """{'loaded': bool, 'parallel': whether row blocks run on parallel threads, 'seconds': time the first
    native_loops() call took (compile or load), 'error': str | None}."""
    return {
        "loaded": _NATIVE["module"] is not None,
        "parallel": _NATIVE["module"] is not None and _NATIVE["parallel"],
        "seconds": _NATIVE["seconds"],
        "error": _NATIVE["error"],
    }


# The C++ of the loops, read once; its text (and the flags) name the build in the cache.
_NATIVE_SOURCE = "\n" + (Path(__file__).with_name("fused_loops.cpp")).read_text()
