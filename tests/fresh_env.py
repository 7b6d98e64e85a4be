"""The environment of a new user's shell, for commands that must run with nothing of ours set."""

from __future__ import annotations

from pathlib import Path


def new_user_env(home: Path) -> dict:
    """A bare environment (PATH, one thread) with `home` as HOME, and the machine's own build cache of the
    compiled step loops: a new user's first command builds them once per machine (a minute), so each such
    command here would build them again in its fresh HOME; sharing the cache builds them once per machine,
    as a user's second command finds them."""
    from dsvb_pyro.models.native import cache_dir

    return {
        "OMP_NUM_THREADS": "1",
        "PATH": "/usr/bin:/bin",
        "HOME": str(home),
        "XDG_CACHE_HOME": str(cache_dir().parents[1]),
    }
