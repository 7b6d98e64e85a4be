"""Which model folders and which data a check of a trained run uses.

A run folder of ``python -m dsvb_pyro.fit`` holds one DSVB model (``dsvb-*/``) and
baselines beside it; its checkpoint names the data it was trained on, which are
found again (or simulated again) and compared with the run's recorded provenance.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..data.schema import DataError, RobotDataset, provenance_differences
from ..methods import RUN_FOLDERS
from .deploy import FILE as DEPLOY_FILE

#: The run-folder names of point-estimate models: every one but DSVB's.
BASELINE_FOLDERS = frozenset(name for name in RUN_FOLDERS if not name.startswith("dsvb"))


def find_model_dirs(checkpoint: Path) -> tuple[Path, dict[str, Path]]:
    """(the DSVB model folder, {label: baseline model folder}) for a run folder or a model folder.

    In a run folder of several DSVB models: the run's choice to deploy where it is one of them, else the
    paper's DSVB first, then DSVB+."""
    checkpoint = Path(checkpoint)
    if not checkpoint.exists():
        raise FileNotFoundError(f"checkpoint {checkpoint} does not exist")
    if checkpoint.is_file():
        checkpoint = checkpoint.parent
    if (checkpoint / "model.pt").is_file():
        dsvb_dir, run_dir = checkpoint, checkpoint.parent
    else:
        # the paper's DSVB first, then DSVB+
        found = sorted(p.parent for p in checkpoint.glob("dsvb-*/model.pt")) + sorted(
            p.parent for p in checkpoint.glob("dsvb+*/model.pt")
        )
        if not found:
            raise FileNotFoundError(
                f"{checkpoint} holds no model.pt and no dsvb-*/model.pt (give a run folder of "
                "`python -m dsvb_pyro.fit` or its dsvb-gru folder)"
            )
        chosen = _deploy_choice(checkpoint)
        dsvb_dir = checkpoint / chosen if chosen and checkpoint / chosen in found else found[0]
        run_dir = checkpoint
    # Baselines are the sibling folders named by a method label (a grid's seed folders are not).
    baselines = {
        p.parent.name: p.parent
        for p in sorted(run_dir.glob("*/model.pt"))
        if p.parent.name in BASELINE_FOLDERS and p.parent != dsvb_dir
    }
    return dsvb_dir, baselines


def _note(line: str) -> None:
    print(f"note: {line}", file=sys.stderr, flush=True)


def _deploy_choice(run: Path) -> str | None:
    """The label of the run's choice to deploy (``evaluation.deploy``), None where it made none."""
    try:
        return json.loads((run / DEPLOY_FILE).read_text()).get("method")
    except (OSError, ValueError, AttributeError):
        return None


def _refuse_unfinished(path: Path) -> None:
    """Say why a run folder (or a model folder in one) holds no model yet: a writer at work on it, or a
    replacement of its run that was killed, its old run set aside."""
    from ..files.atomic import ASIDE
    from ..files.locks import writer_of

    for folder in (path, path.parent):
        who = writer_of(folder)
        if who:
            raise DataError(
                f"--model {path}: no model.pt yet: {folder} is being written by {who}; wait for it to finish"
            )
        if (folder / ASIDE).is_dir():
            raise DataError(
                f"--model {path}: no model.pt: a replacement of the run in {folder} was stopped before its first "
                f"checkpoint, and its old run is set aside in {folder / ASIDE}; the next fit or adapt into {folder} "
                f"puts it back (fit --out {folder} --resume continues the old run)"
            )


def find_model(path: Path, note=None) -> Path:
    """The model folder `path` names: a ``model.pt``, the folder holding it, or a run folder holding exactly
    one model. A run folder of several uses the run's choice to deploy where it made one, and says so
    through `note` (default: a line on stderr); otherwise it names them: pass one."""
    path = Path(path)
    if not path.exists():
        raise DataError(f"--model {path}: no such file or folder")
    if path.is_file():
        if path.name != "model.pt":
            # the folder's model.pt is not the file named: a checkpoint or a copy would be silently swapped
            raise DataError(
                f"--model {path}: not a saved model (a model is a folder holding model.pt); give {path.parent} "
                "or its model.pt"
            )
        return path.parent
    if (path / "model.pt").is_file():
        return path
    found = sorted(p.parent for p in path.glob("*/model.pt"))
    if len(found) == 1:
        return found[0]
    chosen = _deploy_choice(path)
    if chosen is not None and (path / chosen / "model.pt").is_file():
        (note or _note)(
            f"--model {path} holds {len(found)} models; using {chosen}, the run's choice to deploy ({DEPLOY_FILE}); "
            f"name a model folder to use another"
        )
        return path / chosen
    if not found:
        _refuse_unfinished(path)
        raise DataError(
            f"--model {path}: holds no model.pt, and no folder in it does (give a model folder, e.g. RUN/dsvb+-gru)"
        )
    raise DataError(
        f"--model {path}: holds {len(found)} models ({', '.join(p.name for p in found)}); give one, e.g. {found[0]}"
    )


def run_config(model_dir: Path) -> dict:
    """The run's config.json beside `model_dir` ({} if there is none); DataError naming it if it is unreadable."""
    config = Path(model_dir).parent / "config.json"
    if not config.is_file():
        return {}
    try:
        d = json.loads(config.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DataError(f"{config}: not readable JSON ({type(exc).__name__}: {exc})") from None
    if not isinstance(d, dict):
        raise DataError(f"{config}: holds a {type(d).__name__}, not the run's configuration")
    return d


def data_mismatch(dataset: RobotDataset, model_dir: Path) -> list[str]:
    """How `dataset` differs from the data the run was trained on, per the run's config.json (simulated data: version,
    seed, lengths, parameters)."""
    trained = run_config(model_dir).get("data_meta") or {}
    return provenance_differences(trained, dataset.meta)


def resolve_dataset(
    loaded,
    model_dir: Path,
    data: Path | None = None,
    progress: bool = False,
    trust_pickle: bool | None = None,
    flag: str = "--data",
) -> tuple[RobotDataset, str]:
    """The data a checkpoint was trained on: `data` if given, else the path in its meta.

    A relative path is looked up from the working directory, then from the run
    folder and its parents. Simulated PSF data that are absent are simulated
    again with the preset's parameters (``ensure_simulated``, deterministic).
    `flag`: the command's option that names these data, for the messages that say how to fix them.
    """
    from ..data.columns import ColumnMapping
    from ..data.io import load_dataset

    cols = loaded.meta.get("columns")
    mapping = ColumnMapping.from_dict(cols) if cols else None
    if data is not None:
        ds = load_dataset(data, mapping, trust_pickle=trust_pickle)
        for problem in data_mismatch(ds, model_dir):
            print(f"warning: {data}: {problem}", file=sys.stderr)
        return ds, str(data)
    raw = loaded.meta.get("data")
    if not raw:
        raise DataError(f"the checkpoint in {model_dir} does not say which data it was trained on; pass {flag} PATH")
    p = Path(raw)
    candidates = [p] if p.is_absolute() else [p] + [parent / p for parent in Path(model_dir).resolve().parents]
    for c in candidates:
        if c.exists():
            ds = load_dataset(c, mapping, trust_pickle=trust_pickle)
            problems = data_mismatch(ds, model_dir)
            if problems:
                raise DataError(
                    f"the data at {c} are not those the model was trained on ({'; '.join(problems)}); "
                    f"pass {flag} PATH to use these (or other) data anyway"
                )
            return ds, str(c)
    simulated = (run_config(model_dir).get("data_meta") or {}).get("source") == "simulator" or p.name.startswith(
        "psf_sim"
    )
    if simulated and mapping is None:
        from ..data.simulator import ensure_simulated

        d = loaded.preset.data
        ds = ensure_simulated(p, seed=d.sim_seed, train_len=d.train_len, test_len=d.test_len, progress=progress)
        problems = data_mismatch(ds, model_dir)
        if problems:
            raise DataError(
                f"data {raw!r} not found, and simulating them again gives other data ({'; '.join(problems)}); "
                f"pass {flag} PATH"
            )
        return ds, str(p)
    raise DataError(
        f"data {raw!r} named by the checkpoint not found (looked in the working directory and above {model_dir}); "
        f"pass {flag} PATH where they are now"
    )
