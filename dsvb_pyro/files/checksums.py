"""A checksum kept beside every saved model, checked when it is loaded: damaged or edited bytes are refused.

``model.pt.sha256`` holds one line in the format of ``sha256sum`` (``<hex>  model.pt``), so that
``sha256sum -c model.pt.sha256`` checks it too. A model saved without one still loads.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from .atomic import atomic_write

SUFFIX = ".sha256"


class ChecksumError(ValueError):
    """A saved file whose bytes differ from the checksum kept beside it (exit code 3)."""


def checksum_path(path: Path) -> Path:
    """The checksum file of `path`: ``model.pt`` -> ``model.pt.sha256``."""
    path = Path(path)
    return path.with_name(path.name + SUFFIX)


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def write_checksum(path: Path) -> Path:
    """Write the checksum of `path` beside it (atomically) and return its path."""
    out = checksum_path(path)
    with atomic_write(out) as tmp:
        Path(tmp).write_text(f"{file_sha256(path)}  {Path(path).name}\n")
    return out


def verify_checksum(path: Path) -> None:
    """Refuse `path` where its checksum file exists and its bytes differ from it (ChecksumError naming both)."""
    side = checksum_path(path)
    if not side.is_file():
        return
    try:
        want = side.read_text().split()[0]
    except (OSError, UnicodeDecodeError, IndexError):
        raise ChecksumError(f"{side}: not a checksum file (one line: <sha256>  {Path(path).name})") from None
    if file_sha256(path) != want:
        raise ChecksumError(
            f"{path}: its bytes differ from the checksum saved with it ({side.name}): it is edited or damaged "
            "since it was saved; restore it, or train it again"
        )
