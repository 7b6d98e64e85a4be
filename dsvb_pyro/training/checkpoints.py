"""Training checkpoints and model files on disk: atomic writes, reading with ``weights_only=True``,
the RNG state that makes a resumed run continue exactly, and the checks that refuse, in one line
naming the file, a checkpoint or model file that cannot be resumed or loaded."""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

import numpy as np
import pyro
import pyro.util
import torch

from ..data.schema import DataError
from ..files.atomic import atomic_write


def rng_state() -> dict:
    """Pyro's RNG state (torch, Python, numpy), with numpy's key array as a tensor so that the
    checkpoint loads with ``torch.load(weights_only=True)``."""
    s = pyro.util.get_rng_state()
    name, keys, pos, has_gauss, cached = s["numpy"]
    return {
        "torch": s["torch"],
        "numpy": (name, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(cached)),
        "python": s["random"],
    }


def set_rng_state(s: dict) -> None:
    name, keys, pos, has_gauss, cached = s["numpy"]
    pyro.util.set_rng_state(
        {
            "torch": s["torch"],
            "random": tuple(tuple(x) if isinstance(x, list) else x for x in s["python"]),
            "numpy": (name, keys.numpy().astype(np.uint32), pos, has_gauss, cached),
        }
    )


def save_atomic(obj, path: Path) -> None:
    """torch.save to a temporary file, then rename: a crash never leaves half a checkpoint.

    torch's writer reports a failed write (a full disk, a file size limit) as a RuntimeError of its own
    (``[enforce fail at inline_container.cc] ... unexpected pos``); it becomes the OSError it is, naming
    the file, and the temporary file is removed."""
    with atomic_write(path) as tmp:
        try:
            torch.save(obj, tmp)
        except RuntimeError as exc:
            if "inline_container" not in str(exc) and "PytorchStreamWriter" not in str(exc):
                raise
            free = shutil.disk_usage(Path(tmp).parent).free
            code = errno.ENOSPC if free < (1 << 20) else errno.EIO
            raise OSError(code, os.strerror(code), str(path)) from None


def load_checkpoint(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


#: Entries of a training checkpoint (``loop.fit`` writes them every epoch).
CHECKPOINT_KEYS = ("modules", "optimizers", "state", "rng")
STATE_KEYS = ("epoch", "history", "best_val", "best_epoch", "best_weights", "stale")


def _short(exc: BaseException) -> str:
    """`Type: message`, on one line, up to its first sentence and at most 120 characters."""
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    if len(text) > 120 and ". " in text:
        text = text.split(". ")[0]
    return text if len(text) <= 120 else text[:117] + "..."


def read_torch_file(path: Path, what: str) -> dict:
    """torch.load(weights_only=True) of `path`; DataError naming the file for anything that is not a readable dict."""
    try:
        if path.stat().st_size == 0:
            raise DataError(f"{path}: empty file (0 bytes), not a {what}")
        d = torch.load(path, map_location="cpu", weights_only=True)
    except DataError:
        raise
    except Exception as exc:  # noqa: BLE001 - EOFError, UnpicklingError, RuntimeError, OSError, KeyError, ... of a bad file
        detail = _short(exc)
        raise DataError(f"{path}: not a readable {what}: truncated, corrupted or foreign file ({detail})") from None
    if not isinstance(d, dict):
        raise DataError(f"{path}: not a {what}: it holds a {type(d).__name__}, not a dict")
    return d


def check_shapes(path: Path, saved: dict, plan, what: str, fix: str) -> None:
    """Every module of `plan` is in `saved` with the same entries and shapes."""
    if not isinstance(saved, dict) or set(saved) != set(plan.modules):
        found = sorted(saved) if isinstance(saved, dict) else type(saved).__name__
        raise DataError(f"{path}: {what} of another method (modules {found}, expected {sorted(plan.modules)}); {fix}")
    for k, mod in plan.modules.items():
        want, have = mod.state_dict(), saved[k]
        if not isinstance(have, dict):
            raise DataError(f"{path}: {what}: module {k!r} holds a {type(have).__name__}, not weights; {fix}")
        missing, extra = sorted(set(want) - set(have)), sorted(set(have) - set(want))
        if missing or extra:
            name = (missing or extra)[0]
            raise DataError(
                f"{path}: {what} of another model: {k}.{name} is {'missing' if missing else 'unexpected'} "
                f"({len(missing)} missing, {len(extra)} unexpected entries); {fix}"
            )
        for name, t in want.items():
            h = have[name]
            if not isinstance(h, torch.Tensor) or tuple(h.shape) != tuple(t.shape):
                shape = list(h.shape) if isinstance(h, torch.Tensor) else type(h).__name__
                raise DataError(
                    f"{path}: {what} of another model: {k}.{name} has shape {shape} there, {list(t.shape)} here "
                    f"(other measurements, states or model settings); {fix}"
                )


def check_checkpoint(path: Path, plan) -> dict:
    """Read the training checkpoint `path` once and check that ``loop.fit`` can resume `plan` from it.

    Raises :class:`DataError` with one line naming the file for an empty, truncated,
    corrupted or foreign file, missing entries, or weights of other shapes (a model
    of other data or settings). Returns the checkpoint.
    """
    path = Path(path)
    fix = "delete it or train into another folder"
    ck = read_torch_file(path, "training checkpoint")
    missing = [k for k in CHECKPOINT_KEYS if k not in ck]
    if missing:
        raise DataError(
            f"{path}: not a training checkpoint of dsvb_pyro: no {', '.join(repr(k) for k in missing)} entry; {fix}"
        )
    state = ck["state"]
    if not isinstance(state, dict) or any(k not in state for k in STATE_KEYS):
        raise DataError(
            f"{path}: incomplete training checkpoint: its 'state' lacks "
            f"{[k for k in STATE_KEYS if not isinstance(state, dict) or k not in state]}; {fix}"
        )
    check_shapes(path, ck["modules"], plan, "checkpoint", fix)
    opts = ck["optimizers"]
    if not isinstance(opts, dict) or set(opts) != set(plan.optimizers):
        raise DataError(
            f"{path}: checkpoint of another method: optimizers {sorted(opts) if isinstance(opts, dict) else opts!r}, "
            f"expected {sorted(plan.optimizers)}; {fix}"
        )
    return ck
