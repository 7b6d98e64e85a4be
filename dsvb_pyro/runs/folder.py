"""A folder a command writes its results into: checked before anything is touched, one writer at a time,
and never a file lost that the user had.

* :func:`check` refuses, before any data is read: a path that is a file, a folder holding a run without
  ``--resume`` or ``--overwrite``, a file the package would write over that it did not write itself.
* :class:`Writing` is what a command does with the folder, as a context manager: it takes the folder's
  lock (files/locks.py), and under ``--overwrite`` moves the old run's files aside
  (``.previous-run/``). The old run is deleted once the new one has written its first checkpoint
  (:meth:`Writing.commit`), and put back if the new one fails before that.
* The manifest (``manifest.json``) lists every file the package wrote in the folder; only those are
  moved aside or replaced. A folder written before manifests existed counts its run files
  (``fingerprint.RUN_FILES`` and a ``config.json`` of the package's own form) as the package's.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

from ..files.atomic import ASIDE, write_json
from ..files.locks import LOCK_NAME, WriterLock
from .fingerprint import FILE as FINGERPRINT
from .fingerprint import METHOD_DIRS, RUN_FILES

MANIFEST = "manifest.json"


class RefusedError(ValueError):
    """A folder that may not be written or resumed as asked (exit code 3)."""


def _ours_without_manifest(path: Path) -> bool:
    """A file of a run folder written before manifests: a run file by name, or a config.json of ours."""
    if path.name in RUN_FILES:
        return True
    if path.name == "config.json":
        try:
            d = json.loads(path.read_text())
        except (OSError, ValueError):
            return False
        return isinstance(d, dict) and {"version", "preset", "methods"} <= set(d)
    return False


def package_files(folder: Path, known: tuple[str, ...] | None = None) -> list[Path]:
    """The files in `folder` (and its method subfolders) that the package wrote; `known`: the names the package
    writes in a folder of another kind (a simulated data folder) where there is no manifest."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    manifest = folder / MANIFEST
    if manifest.is_file():
        try:
            names = json.loads(manifest.read_text())["files"]
        except (OSError, ValueError, KeyError, TypeError):
            raise RefusedError(
                f"{manifest}: not a readable manifest of dsvb_pyro; delete it, or choose another --out"
            ) from None
        return [folder / n for n in names if (folder / n).is_file()]
    if known is not None:
        return [folder / n for n in known if (folder / n).is_file()]
    found = [folder / n for n in (*RUN_FILES, "config.json", "history.json") if (folder / n).is_file()]
    for sub in METHOD_DIRS:
        found += [folder / sub / n for n in (*RUN_FILES, "history.json") if (folder / sub / n).is_file()]
    return [f for f in found if _ours_without_manifest(f) or f.name == "history.json"]


def holds_run(folder: Path) -> list[Path]:
    """The files of a finished or partial run in `folder` (its checkpoints, models, metrics, fingerprint)."""
    return [f for f in package_files(folder) if f.name in RUN_FILES]


def lock_run(out: Path) -> WriterLock:
    """Take the writer's lock of the run folder `out` before the command checks it or reads its data.

    Held until the command's last file is written (pass it to :class:`Writing`), so that a second writer
    into `out` is refused at once, naming the first, and never finds the folder as the first left it
    between its check and its writing. Use it as a context manager.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RefusedError(f"--out {out}: is a file, not a folder; give a folder for the run")
    return WriterLock(out, folder=True).acquire()


def restore_interrupted(out: Path, known: tuple[str, ...] | None = None, note=None) -> bool:
    """Put back the old run a replacement left set aside when it was stopped before its first checkpoint (a
    SIGKILL, a power cut): the files the stopped run wrote go, the old run's return. Call it holding the
    folder's lock. Returns whether there was one; `note` gets a line saying so (default: stderr)."""
    out = Path(out)
    aside = out / ASIDE
    if not aside.is_dir():
        return False
    kept = {str(p.relative_to(aside)) for p in aside.rglob("*") if p.is_file()}
    for f in package_files(out, known):  # the stopped run's files, by the manifest it was writing
        if str(f.relative_to(out)) not in kept:
            f.unlink(missing_ok=True)
    for rel in sorted(kept):
        dest = out / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(aside / rel, dest)
    shutil.rmtree(aside, ignore_errors=True)
    (note or (lambda line: print(f"note: {line}", file=sys.stderr, flush=True)))(
        f"{out}: a replacement of its run was stopped before its first checkpoint; the old run is back as it was"
    )
    return True


def check(out: Path, will_write: list[str], resume: bool, overwrite: bool, checkpoints: list[str] = ()) -> None:
    """Refuse, before anything is read or written, what `fit` (or `adapt`) may not do with the folder `out`.

    `will_write`: the files (relative paths) the run will write; `checkpoints`: those of them that
    ``--resume`` continues from (at least one must exist to resume).
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RefusedError(f"--out {out}: is a file, not a folder; give a folder for the run")
    if resume and overwrite:
        raise RefusedError("--resume and --overwrite contradict each other: choose one")
    restore_interrupted(out)  # the caller holds the lock (lock_run): the folder is as its last run left it
    if resume:
        if not any((out / c).is_file() for c in checkpoints):
            raise RefusedError(
                f"--resume: {out} holds no checkpoint ({', '.join(checkpoints)} missing); start without --resume"
            )
        return
    ours = {f.resolve() for f in package_files(out)} | (
        {(out / MANIFEST).resolve()} if (out / MANIFEST).is_file() else set()
    )
    found = [f for f in holds_run(out)]
    if found and not overwrite:
        shown = ", ".join(str(f.relative_to(out)) for f in found[:3]) + (" ..." if len(found) > 3 else "")
        raise RefusedError(
            f"--out {out} holds a run ({shown}): pass --resume to continue it, --overwrite to replace it, "
            "or choose another --out"
        )
    foreign = [n for n in will_write if (out / n).exists() and (out / n).resolve() not in ours]
    if foreign:
        raise RefusedError(
            f"--out {out} holds {', '.join(foreign[:3])}, which dsvb_pyro did not write and would write over: "
            "move it, or choose another --out"
        )


class Writing:
    """The folder `out` while a command writes into it: locked, the old run set aside under `overwrite`,
    every written file in the manifest.

        with Writing(out, overwrite=True) as w:
            ...                 # train; after the first checkpoint: w.commit()
            w.record("config.json", "metrics.json")
    """

    def __init__(
        self, out: Path, overwrite: bool = False, known: tuple[str, ...] | None = None, lock: WriterLock | None = None
    ):
        self.out = Path(out)
        self.overwrite = overwrite
        self.known = known
        # a lock the command took before its checks (`lock_run`) is the caller's to release
        self._own_lock = lock is None
        self.lock = lock or WriterLock(self.out, folder=True)
        self.aside = self.out / ASIDE
        self._moved: list[str] = []
        self._committed = False

    def __enter__(self) -> Writing:
        self.out.mkdir(parents=True, exist_ok=True)
        if self._own_lock:
            self.lock.acquire()
        try:
            restore_interrupted(self.out, self.known)  # a replacement that died before its first checkpoint
            self._before = {str(f.relative_to(self.out)) for f in package_files(self.out, self.known)}
            if self.overwrite:
                self._set_aside()
            self._files = set(self._manifest_names())
        except BaseException:
            if self._own_lock:
                self.lock.release()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None or self._committed:
                self.commit()
            else:
                self._restore()
        finally:
            if self._own_lock:
                self.lock.release()

    # ------------------------------------------------------------------ the manifest
    def _manifest_names(self) -> list[str]:
        return [str(f.relative_to(self.out)) for f in package_files(self.out, self.known)]

    def record(self, *names) -> None:
        """Add files to the manifest: paths relative to the folder, or paths under it (absolute, or relative
        to the working directory, as ``out / name`` is where `out` is relative). The manifest holds them
        relative to the folder, so that it stays true wherever the command ran from."""
        base = self.out.absolute()
        for n in names:
            p = Path(n)
            under = p if p.is_absolute() else Path.cwd() / p
            try:
                rel = under.relative_to(base)
            except ValueError:
                rel = p  # already a name inside the folder
            self._files.add(str(rel))
        self._write_manifest()

    def _write_manifest(self) -> None:
        names = sorted(n for n in self._files if (self.out / n).is_file())
        write_json(self.out / MANIFEST, {"format": "dsvb_pyro.manifest/1", "files": names})

    # ------------------------------------------------------------------ replacing a run
    def _set_aside(self) -> None:
        for f in package_files(self.out, self.known):
            rel = f.relative_to(self.out)
            dest = self.aside / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(f, dest)
            self._moved.append(str(rel))
        manifest = self.out / MANIFEST
        if manifest.is_file():
            os.replace(manifest, self.aside / MANIFEST)
            self._moved.append(MANIFEST)

    def commit(self) -> None:
        """The new run stands (its first checkpoint is written): the old run's files are deleted."""
        if not self._committed:
            self._committed = True
            if self.aside.exists():
                shutil.rmtree(self.aside, ignore_errors=True)
        self._write_manifest()

    def _restore(self) -> None:
        """The new run failed before its first checkpoint: the files it wrote go (a rerun starts clean, not
        from a run without a checkpoint), the old run's come back; the files the folder held when the command
        began (a run it resumed) stay."""
        keep = set(self._moved) | self._before
        for f in package_files(self.out, self.known):
            if f.name != LOCK_NAME and str(f.relative_to(self.out)) not in keep:
                f.unlink(missing_ok=True)
        for rel in self._moved:
            os.replace(self.aside / rel, self.out / rel)
        if self._moved:
            shutil.rmtree(self.aside, ignore_errors=True)
        self._write_manifest()

    def interrupted_line(self) -> str | None:
        """What to do after a run stopped before its first checkpoint, where ``--resume`` would be wrong."""
        if self._committed:
            return None
        if self._moved:
            return (
                "the new run had written no checkpoint, and the run it was replacing is back as it was; rerun "
                "with --overwrite to replace it"
            )
        if not self._before:
            return "no epoch had finished, so there is nothing to resume; rerun the same command to start again"
        return None


__all__ = ["FINGERPRINT", "MANIFEST", "RefusedError", "Writing", "check", "holds_run", "package_files"]
