"""From a data set and a scenario to the windows every method trains on, and the checks around them.

:func:`prepare` scales and windows the data once (the CLI and the grid train several methods on
one :class:`Prepared`); :func:`training_windows` picks what each trainer sees; :func:`label_target`
gives the target windows a few labelled seconds; the checks refuse, before anything trains, a
window longer than a recording and a checkpoint or model file that cannot be resumed or loaded.
Training, prediction and persistence are the estimator's (estimator.py).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .config import ACTIVE_LABEL_SELECTIONS, Preset
from .data.labelling import with_target_labels
from .data.scaling import Scalers, fit_scalers
from .data.windows import WindowSet, build_windows, validation_split
from .data.scenarios import Scenario
from .data.schema import DataError, RobotDataset
from .evaluate import predict_series
from .methods import DSVB_TRAINERS
from .train import make_method


@dataclass
class Prepared:
    dataset: RobotDataset
    scenario: Scenario
    preset: Preset
    scalers: Scalers
    windows: WindowSet  # source (labelled) + target (labels withheld, or a few seconds labelled) training windows
    val_windows: WindowSet | None  # held-out *source* windows, for early stopping
    # Which target stretches are labelled ({"seconds", "select", "segments"}), once chosen; None: zero-shot.
    target_labels: dict | None = None


def prepare(dataset: RobotDataset, scenario: Scenario, preset: Preset) -> Prepared:
    scenario.validate(dataset)
    t = preset.train
    check_window_fits(dataset, scenario, t.seq_len)
    scalers = fit_scalers(dataset, scenario, scaling=t.scaling)
    prep = Prepared(dataset, scenario, preset, scalers, None, None)
    if t.target_label_s > 0 and t.label_select not in ACTIVE_LABEL_SELECTIONS:  # active ones: chosen by a trained model
        return label_target(prep, with_target_labels(dataset, scenario, t.target_label_s, t.label_select, t.label_segment_s))
    return _with_windows(prep, dataset, label_target=False)


def _with_windows(prep: Prepared, dataset: RobotDataset, label_target: bool) -> Prepared:
    """`prep` with training (and validation) windows of `dataset`; target windows keep its labels if `label_target`."""
    t = prep.preset.train
    windows = build_windows(dataset, prep.scenario, prep.scalers, split="Train", length=t.seq_len, stride=t.stride,
                            label_target=label_target)
    val = None
    if t.val_share > 0:
        windows, val = validation_split(windows, share=t.val_share)
    return dataclasses.replace(prep, windows=windows, val_windows=val)


def unlabelled_target(prep: Prepared) -> Prepared:
    """`prep` as zero-shot: its target training windows without labels (the source windows as they are)."""
    return dataclasses.replace(_with_windows(prep, prep.dataset, label_target=False), target_labels=None)


def label_target(prep: Prepared, labelled: RobotDataset) -> Prepared:
    """`prep` whose target training windows carry the labels `labelled` keeps (data/labelling.py)."""
    return dataclasses.replace(_with_windows(prep, labelled, label_target=True), target_labels=labelled.meta["target_labels"])


def posterior_scores(model, prep: Prepared) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per target configuration, from one pass of the DSVB posterior over its Train recording (windows stitched
    as at test time): the posterior's standard deviation per sample (mean over states, scaled units: where the
    model is least sure of the state), and features per sample that say what the robot is doing there (the
    posterior mean state and the scaled measurements, [T, n_x + n_y]) for the ``diverse`` selection.

    The std is NaN (no score) for the first window's samples whose memory holds fewer steps than every later
    sample's (seq_len - eval_stride): the posterior is wide there for want of memory, not of knowledge of the
    configuration, and scored it would make the first seconds look the most uncertain of a recording."""
    t = prep.preset.train
    scores, features = {}, {}

    def loc_and_scale(y):
        post = model.method.net.posterior_mean(y)
        return torch.cat([post["loc"], post["scale"]], dim=-1)

    for cfg in prep.scenario.target:
        rec = prep.dataset.get(cfg, "Train")
        y_s = prep.scalers.y.transform(rec.y)
        both = predict_series(loc_and_scale, y_s, t.seq_len, t.eval_stride)
        pad = rec.length - len(both)  # the stitched series may stop short of the recording's end
        both = np.concatenate([both, np.repeat(both[-1:], pad, axis=0)])
        loc, sd = np.split(both, 2, axis=1)
        scores[cfg] = sd.mean(axis=1)
        scores[cfg][: max(0, t.seq_len - t.eval_stride)] = np.nan
        features[cfg] = np.concatenate([loc, y_s], axis=1)
    return scores, features


def check_window_fits(dataset: RobotDataset, scenario: Scenario, seq_len: int) -> None:
    """Refuse, before anything trains, a window longer than a split of a configuration of the scenario."""
    for cfg in scenario.configurations:
        for split in ("Train", "Test"):
            rec = dataset.get(cfg, split)
            if rec.length < seq_len:
                seconds = f" ({rec.time[-1] - rec.time[0]:.3g} s)" if rec.length > 1 else ""
                raise DataError(
                    f"configuration {cfg!r} ({split}): {rec.length} samples{seconds} is shorter than the window "
                    f"length {seq_len}; choose a shorter --window"
                )


def training_windows(prep: Prepared, method: str) -> WindowSet:
    """DSVB sees every window (target ones unlabelled but for the labelled seconds, if any); baselines
    the windows with a label (source, and target windows that hold labelled seconds); the oracle the
    source windows and every target window *with* its labels."""
    w = prep.windows
    if method in DSVB_TRAINERS:
        return w
    if method == "oracle":
        return w.subset(np.flatnonzero(w.domain == 1)).concat(_labelled_target(prep))
    return w.subset(np.flatnonzero((w.domain == 1) | w.mask.any(axis=(1, 2))))


def fine_tune_windows(prep: Prepared) -> tuple[WindowSet, WindowSet]:
    """The fine-tuned GRU's two stages: the source windows, then the target windows that hold labelled seconds."""
    w = prep.windows
    return w.subset(np.flatnonzero(w.domain == 1)), w.subset(np.flatnonzero((w.domain == 0) & w.mask.any(axis=(1, 2))))


def _labelled_target(prep: Prepared) -> WindowSet:
    t = prep.preset.train
    return build_windows(
        prep.dataset, prep.scenario, prep.scalers, split="Train", length=t.seq_len, stride=t.stride,
        domains=("target",), label_target=True,
    )


#: Entries of a training checkpoint (train.fit writes them every epoch).
CHECKPOINT_KEYS = ("modules", "optimizers", "state", "rng")
STATE_KEYS = ("epoch", "history", "best_val", "best_epoch", "best_weights", "stale")


def _short(exc: BaseException) -> str:
    """`Type: message`, on one line, up to its first sentence and at most 120 characters."""
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    if len(text) > 120 and ". " in text:
        text = text.split(". ")[0]
    return text if len(text) <= 120 else text[:117] + "..."


def check_resumable(prep: Prepared, method: str, rnn: str, out_dir: Path) -> None:
    """Before anything trains: the checkpoint in `out_dir` (if any) can resume `method` (see :func:`check_checkpoint`)."""
    ck = Path(out_dir) / "checkpoint.pt"
    if ck.exists():
        ds = prep.dataset
        check_checkpoint(ck, make_method(method, ds.n_y, ds.n_x, prep.preset.model, prep.preset.train, rnn=rnn))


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


def check_shapes(path: Path, saved: dict, method, what: str, fix: str) -> None:
    """Every module of `method` is in `saved` with the same entries and shapes."""
    if not isinstance(saved, dict) or set(saved) != set(method.modules):
        found = sorted(saved) if isinstance(saved, dict) else type(saved).__name__
        raise DataError(f"{path}: {what} of another method (modules {found}, expected {sorted(method.modules)}); {fix}")
    for k, mod in method.modules.items():
        want, have = mod.state_dict(), saved[k]
        if not isinstance(have, dict):
            raise DataError(f"{path}: {what}: module {k!r} holds a {type(have).__name__}, not weights; {fix}")
        missing, extra = sorted(set(want) - set(have)), sorted(set(have) - set(want))
        if missing or extra:
            name = (missing or extra)[0]
            raise DataError(f"{path}: {what} of another model: {k}.{name} is {'missing' if missing else 'unexpected'} "
                            f"({len(missing)} missing, {len(extra)} unexpected entries); {fix}")
        for name, t in want.items():
            h = have[name]
            if not isinstance(h, torch.Tensor) or tuple(h.shape) != tuple(t.shape):
                shape = list(h.shape) if isinstance(h, torch.Tensor) else type(h).__name__
                raise DataError(f"{path}: {what} of another model: {k}.{name} has shape {shape} there, {list(t.shape)} here "
                                f"(other measurements, states or model settings); {fix}")


def check_checkpoint(path: Path, method) -> dict:
    """Read the training checkpoint `path` once and check that `train.fit` can resume `method` from it.

    Raises :class:`DataError` with one line naming the file for an empty, truncated,
    corrupted or foreign file, missing entries, or weights of other shapes (a model
    of other data or settings). Returns the checkpoint.
    """
    path = Path(path)
    fix = "delete it or train into another folder"
    ck = read_torch_file(path, "training checkpoint")
    missing = [k for k in CHECKPOINT_KEYS if k not in ck]
    if missing:
        raise DataError(f"{path}: not a training checkpoint of dsvb_pyro: no {', '.join(repr(k) for k in missing)} entry; {fix}")
    state = ck["state"]
    if not isinstance(state, dict) or any(k not in state for k in STATE_KEYS):
        raise DataError(f"{path}: incomplete training checkpoint: its 'state' lacks {[k for k in STATE_KEYS if not isinstance(state, dict) or k not in state]}; {fix}")
    check_shapes(path, ck["modules"], method, "checkpoint", fix)
    opts = ck["optimizers"]
    if not isinstance(opts, dict) or set(opts) != set(method.optimizers):
        raise DataError(f"{path}: checkpoint of another method: optimizers {sorted(opts) if isinstance(opts, dict) else opts!r}, "
                        f"expected {sorted(method.optimizers)}; {fix}")
    return ck
