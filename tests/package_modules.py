"""The package's modules by dotted name, read from its files: the walk the architecture and docstring tests share."""

from __future__ import annotations

from pathlib import Path


def package_modules(package: Path) -> dict[str, Path]:
    """Dotted module name (relative to `package`; ``""`` for the package itself) -> its file."""
    mods = {}
    for p in package.rglob("*.py"):
        parts = list(p.relative_to(package).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    return mods
