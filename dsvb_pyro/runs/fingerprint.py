"""What a run folder of `python -m dsvb_pyro.fit` was trained on: its fingerprint (``fingerprint.json``).

The fingerprint holds a content hash of the data the scenario uses (the raw
arrays of every recording of its configurations, the names and units of the
measurements and states, the state groups; not the file's path, so that a
moved file is the same data and an edited one is not), the scenario, the
resolved preset (network sizes, ``train.scaling``, window length and strides,
optimiser), the methods, the DSVB memory cell and the seed. ``--resume``
compares it with the run being asked for and refuses any difference, in one line
saying what differs (:func:`differences`).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from ..methods import RUN_FOLDERS

FILE = "fingerprint.json"
FORMAT = "dsvb_pyro.fingerprint/1"
#: The checkpoints a model's folder may hold: the last epoch's, and those of the stages of two-stage
#: methods (pretraining, the zero-shot half of active labelling, the warm start, an adaptation's joint stage).
CHECKPOINTS = (
    "checkpoint.pt",
    "checkpoint_pretrain.pt",
    "checkpoint_zero_shot.pt",
    "checkpoint_warm.pt",
    "checkpoint_joint.pt",
)
#: Files whose presence means a folder holds a finished or partial run (a stage's checkpoint on its own too).
RUN_FILES = (*CHECKPOINTS, "model.pt", "metrics.json", FILE)


def data_hash(dataset, configurations) -> str:
    """sha256 over the names, units and groups of `dataset` and the arrays of `configurations` (Train and Test)."""
    h = hashlib.sha256()

    def add(obj) -> None:
        h.update(json.dumps(obj, sort_keys=True).encode("utf-8"))
        h.update(b"\0")

    add(
        {
            "measurements": list(dataset.measurement_names),
            "states": list(dataset.state_names),
            "measurement_units": list(dataset.measurement_units),
            "state_units": list(dataset.state_units),
            "state_groups": {k: list(v) for k, v in dataset.state_groups.items()},
        }
    )
    for cfg in configurations:
        for split in ("Train", "Test"):
            add([cfg, split])
            if not dataset.has(cfg, split):
                add(None)
                continue
            rec = dataset.get(cfg, split)
            for name in ("y", "x", "mask", "time"):
                a = np.ascontiguousarray(getattr(rec, name), dtype=bool if name == "mask" else np.float64)
                add([name, list(a.shape)])
                h.update(a.tobytes())
    return h.hexdigest()


def make(dataset, scenario, preset, methods, rnn: str, seed: int) -> dict:
    import dataclasses

    from ..config import to_dict

    return {
        "format": FORMAT,
        "data_hash": data_hash(dataset, scenario.configurations),
        "scenario": dataclasses.asdict(scenario),
        "preset": to_dict(preset),
        "methods": list(methods),
        "rnn": rnn,
        "seed": int(seed),
    }


def read(folder: Path) -> dict | None:
    """The fingerprint recorded in `folder`, None if it records none; DataError for an unreadable file."""
    from ..data.schema import DataError

    path = Path(folder) / FILE
    if not path.is_file():
        return None
    try:
        fp = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DataError(
            f"{path}: not a readable fingerprint ({type(exc).__name__}: {exc}); delete it, or train into another folder"
        ) from None
    if not isinstance(fp, dict) or fp.get("format") != FORMAT:
        raise DataError(
            f"{path}: not a dsvb_pyro run fingerprint (format {fp.get('format') if isinstance(fp, dict) else None!r})"
        )
    return fp


def write(folder: Path, fp: dict) -> Path:
    from ..files.atomic import write_json

    return write_json(Path(folder) / FILE, fp)


def _flat(d, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _show(v) -> str:
    if isinstance(v, (list, tuple)):
        return " ".join(str(x) for x in v) if v else "(none)"
    return str(v)


#: Resolved preset fields that may change on --resume: a longer (or shorter) budget continues the same run.
MAY_CHANGE = ("train.epochs", "train.min_source_batches")
#: Settings this version lacks that older run folders record, and the value that trains as this version does.
REMOVED = {"train.max_steps_per_epoch": 0}


def _preset_defaults() -> dict:
    from ..config import Preset, to_dict

    return _flat(to_dict(Preset("defaults")))


def differences(trained: dict, now: dict) -> list[str]:
    """One phrase per difference between the `trained` fingerprint and the one asked for `now`:
    ``data hash differs``, ``scaling standard, trained with paper``, ..."""
    out = []
    if trained.get("data_hash") != now.get("data_hash"):
        out.append("data hash differs")
    a, b = trained.get("scenario", {}), now.get("scenario", {})
    for k in ("source", "target"):
        if list(a.get(k, ())) != list(b.get(k, ())):
            out.append(f"scenario {k} {_show(b.get(k))}, trained with {_show(a.get(k))}")
    pa, pb = _flat(trained.get("preset", {})), _flat(now.get("preset", {}))
    defaults = _preset_defaults()
    for k in sorted(set(pa) | set(pb)):
        if k in MAY_CHANGE or k == "name":
            continue
        if k not in pa and k in defaults and json.dumps(pb.get(k)) == json.dumps(defaults[k]):
            continue  # a setting added since the run was made, at the default it was trained with
        if k not in pb and k in REMOVED and json.dumps(pa.get(k)) == json.dumps(REMOVED[k]):
            continue  # a setting removed since, at the value this version trains as
        va, vb = pa.get(k), pb.get(k)
        if json.dumps(va) != json.dumps(vb):
            out.append(f"{k.split('.')[-1]} {_show(vb)}, trained with {_show(va)}")
    for k, what in (("methods", "methods"), ("rnn", "rnn"), ("seed", "seed")):
        if json.dumps(trained.get(k)) != json.dumps(now.get(k)):
            out.append(f"{what} {_show(now.get(k))}, trained with {_show(trained.get(k))}")
    return out


def model_mismatch(fp: dict, meta: dict, label: str, folder_name: str = "") -> str | None:
    """How a saved model (its `meta` and `label`) differs from the run whose fingerprint `fp` its folder (named
    `folder_name`) holds, or None: a model.pt copied in from another run, or from another method's folder of
    the same run, is trained on other data, with another seed or method."""
    out = []
    if folder_name in (fp.get("methods") or ()) and folder_name != label:
        out.append(f"a {label} model in the run's {folder_name} folder")
    if meta.get("data_hash") and fp.get("data_hash") and meta["data_hash"] != fp["data_hash"]:
        out.append(f"data {meta['data_hash'][:12]}, the run's {fp['data_hash'][:12]}")
    if "seed" in meta and "seed" in fp and int(meta["seed"]) != int(fp["seed"]):
        out.append(f"seed {meta['seed']}, the run's {fp['seed']}")
    if fp.get("methods") and label not in fp["methods"]:
        out.append(f"method {label}, the run's {_show(fp['methods'])}")
    return "; ".join(out) or None


#: The method subfolders of a run folder (methods.RUN_FOLDERS).
METHOD_DIRS = RUN_FOLDERS


def run_files(folder: Path) -> list[Path]:
    """The files of a finished or partial run in `folder` and its method subfolders (only those:
    `--overwrite` removes what this returns, and nothing else)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = [folder / n for n in RUN_FILES if (folder / n).is_file()]
    for sub in METHOD_DIRS:
        found += [folder / sub / n for n in RUN_FILES if (folder / sub / n).is_file()]
    return found
