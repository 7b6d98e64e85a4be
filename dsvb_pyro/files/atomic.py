"""Atomic file writes: a crash, Ctrl-C or SIGTERM never leaves half a file behind, and the file gets the
permissions the user's umask gives any new file (not the temporary file's 0600)."""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

#: Where a folder's old files wait while a command replaces them (``--overwrite``), until the new ones stand
#: (runs/folder.Writing): found there, they are a replacement that was stopped, and are put back.
ASIDE = ".previous-run"


@contextmanager
def atomic_write(path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; when the block succeeds, rename it over `path`.

    The rename is atomic on one file system, so readers see the old file or the
    new one, never a partial one; on an error the temporary file is removed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # The name is chosen before the file exists and the file is made inside the ``try``: a signal that
    # lands just after the file is made (where ``tempfile.mkstemp`` would still be returning) is raised
    # inside the block, and the ``finally`` removes the file.
    tmp = path.with_name(f"{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _umask() -> int:
    """The process's umask (reading it means setting it: set it straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def strict_json(obj):
    """`obj` with every NaN and infinity replaced by None, numpy scalars and arrays as Python values,
    tuples as lists and other objects (paths, ...) as their ``str``: what :func:`json.dumps` writes with
    ``allow_nan=False``."""
    import math

    if isinstance(obj, dict):
        return {(k if isinstance(k, (str, int, bool)) else str(k)): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, (str, int)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    tolist = getattr(obj, "tolist", None)  # numpy scalars and arrays, torch tensors
    if callable(tolist):
        return strict_json(tolist())
    return str(obj)


def json_text(obj, indent: int | None = 2) -> str:
    """Strict JSON text of `obj` (NaN and infinities as null, see :func:`strict_json`)."""
    import json

    return json.dumps(strict_json(obj), indent=indent, allow_nan=False)


def write_json(path, obj, indent: int | None = 2) -> Path:
    """Write `obj` as strict JSON to `path`, atomically: NaN and infinities become ``null``."""
    text = json_text(obj, indent=indent) + "\n"
    path = Path(path)
    with atomic_write(path) as tmp:
        tmp.write_text(text)
    return path
