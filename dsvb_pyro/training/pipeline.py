"""From a data set and a scenario to the windows every method trains on, and the checks around them.

:func:`prepare` scales and windows the data once (the CLI and the grid train several methods on
one :class:`Prepared`); :func:`every_window`, :func:`labelled_windows`,
:func:`oracle_windows` and :func:`source_windows` are what a trainer sees (trainers.py); :func:`label_target`
gives the target windows a few labelled seconds; the checks refuse, before anything trains, a
window longer than a recording.
Training, prediction and persistence are the estimator's (estimator.py).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch

from ..config import ACTIVE_LABEL_SELECTIONS, Preset
from ..data.checks import check_plausible, drop_columns, near_constant
from ..data.labelling import with_target_labels
from ..data.scaling import Scalers, fit_scalers
from ..data.scenarios import Scenario
from ..data.schema import DataError, RobotDataset
from ..data.windows import WindowSet, build_windows, validation_split
from ..evaluation.point import predict_series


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


def prepare(
    dataset: RobotDataset,
    scenario: Scenario,
    preset: Preset,
    warn=None,
    drop_constant: bool = False,
    max_abs: float | None = None,
    scalers: Scalers | None = None,
) -> Prepared:
    """Scale and window `dataset` for `scenario` under `preset`, after refusing values no robot produces
    (``data.checks``). A source column constant but for a jitter below a millionth of its magnitude is
    refused, or, measurements only, dropped with `drop_constant` (a line to `warn`). `scalers`: those of a
    fitted model (adapting it), instead of scalers fitted on the source Train data."""
    scenario.validate(dataset)
    check_plausible(dataset, max_abs=max_abs)
    constant = near_constant(dataset, scenario.source)
    if constant:
        states = [c for c in constant if c[0] == "state"]
        if states or not drop_constant:
            kind, name, sd, mag = (states or constant)[0]
            hint = "" if states else "; --drop-constant drops such measurement columns"
            raise DataError(
                f"source {kind} {name!r} is constant but for a jitter (std {sd:.3g} against a mean magnitude "
                f"of {mag:.3g}): scaling by that std would multiply the target's differences by "
                f"{1 / sd:.3g}{hint}"
            )
        dataset = drop_columns(dataset, [name for _, name, _, _ in constant])
        if warn is not None:
            warn(
                f"dropped the near-constant source measurements {', '.join(n for _, n, _, _ in constant)} "
                "(--drop-constant)"
            )
    t = preset.train
    check_window_fits(dataset, scenario, t.seq_len)
    scalers = (
        scalers
        if scalers is not None
        else fit_scalers(dataset, scenario, scaling=t.scaling, wrap=t.windows.wrapped_columns)
    )
    prep = Prepared(dataset, scenario, preset, scalers, None, None)
    if t.target_label_s > 0 and t.label_select not in ACTIVE_LABEL_SELECTIONS:  # active ones: chosen by a trained model
        return label_target(
            prep,
            with_target_labels(
                dataset, scenario, t.target_label_s, t.label_select, t.label_segment_s, held_out_s=t.calibration_s
            ),
        )
    return _with_windows(prep, dataset, label_target=False)


def _with_windows(prep: Prepared, dataset: RobotDataset, label_target: bool) -> Prepared:
    """`prep` with training (and validation) windows of `dataset`; target windows keep its labels if `label_target`."""
    t = prep.preset.train
    windows = build_windows(
        dataset,
        prep.scenario,
        prep.scalers,
        split="Train",
        length=t.seq_len,
        stride=t.stride,
        label_target=label_target,
    )
    val = None
    if t.val_share > 0:
        windows, val = validation_split(windows, share=t.val_share)
    return dataclasses.replace(prep, windows=windows, val_windows=val)


def unlabelled_target(prep: Prepared) -> Prepared:
    """`prep` as zero-shot: its target training windows without labels (the source windows as they are)."""
    return dataclasses.replace(_with_windows(prep, prep.dataset, label_target=False), target_labels=None)


def label_target(prep: Prepared, labelled: RobotDataset) -> Prepared:
    """`prep` whose target training windows carry the labels `labelled` keeps (data/labelling.py)."""
    return dataclasses.replace(
        _with_windows(prep, labelled, label_target=True), target_labels=labelled.meta["target_labels"]
    )


def posterior_scores(plan, prep: Prepared) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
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
        post = plan.net.posterior_mean(y)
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


def label_by_posterior(plan, prep: Prepared) -> Prepared:
    """`prep` with the target seconds labelled that the DSVB posterior of `plan` chooses under its preset's
    label settings: where it is least sure of the state (``uncertain``: largest mean posterior std;
    ``diverse``: among those, typical ones unlike each other)."""
    t = prep.preset.train
    scores, features = posterior_scores(plan, prep)
    chosen = with_target_labels(
        prep.dataset,
        prep.scenario,
        t.target_label_s,
        t.label_select,
        t.label_segment_s,
        scores=scores,
        features=features,
        held_out_s=t.calibration_s,
    )
    return label_target(prep, chosen)


def merge_for_adaptation(source: RobotDataset, source_cfgs, new: RobotDataset, target_cfgs) -> RobotDataset:
    """The source configurations of `source` and the target configurations of `new` in one data set, refused
    where the two do not measure and estimate the same names, or where a target is a source configuration."""
    if tuple(new.measurement_names) != tuple(source.measurement_names) or tuple(new.state_names) != tuple(
        source.state_names
    ):
        raise DataError(
            f"the new recordings have measurements {list(new.measurement_names)} and states "
            f"{list(new.state_names)[:4]}...; the model was trained on {list(source.measurement_names)} and "
            f"{list(source.state_names)[:4]}..."
        )
    clash = sorted(set(source_cfgs) & set(target_cfgs))
    if clash:
        raise DataError(
            f"configuration {clash[0]!r} is a source configuration of the run; adapt to configurations it was not "
            "trained on as source"
        )
    recs = {k: v for k, v in source.recordings.items() if k[0] in source_cfgs}
    recs.update({k: v for k, v in new.recordings.items() if k[0] in target_cfgs})
    return RobotDataset(
        recs,
        source.measurement_names,
        source.state_names,
        source.measurement_units,
        source.state_units,
        source.state_groups,
        {**new.meta, "adapted_from_data": source.meta.get("source", "")},
    )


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


def every_window(prep: Prepared) -> WindowSet:
    """DSVB and DANN see every window (target ones unlabelled but for the labelled seconds, if any)."""
    return prep.windows


def labelled_windows(prep: Prepared) -> WindowSet:
    """A regressor's windows: those with a label (source, and target windows that hold labelled seconds)."""
    w = prep.windows
    return w.subset(np.flatnonzero((w.domain == 1) | w.mask.any(axis=(1, 2))))


def oracle_windows(prep: Prepared) -> WindowSet:
    """The oracle's: the source windows and every target window *with* its labels."""
    w = prep.windows
    return w.subset(np.flatnonzero(w.domain == 1)).concat(_labelled_target(prep))


def source_windows(prep: Prepared) -> WindowSet:
    """The source windows alone (the fine-tuned GRU's pretraining)."""
    w = prep.windows
    return w.subset(np.flatnonzero(w.domain == 1))


def fine_tune_windows(prep: Prepared) -> tuple[WindowSet, WindowSet]:
    """The fine-tuned GRU's two stages: the source windows, then the target windows that hold labelled seconds."""
    w = prep.windows
    return w.subset(np.flatnonzero(w.domain == 1)), w.subset(np.flatnonzero((w.domain == 0) & w.mask.any(axis=(1, 2))))


def _labelled_target(prep: Prepared) -> WindowSet:
    t = prep.preset.train
    return build_windows(
        prep.dataset,
        prep.scenario,
        prep.scalers,
        split="Train",
        length=t.seq_len,
        stride=t.stride,
        domains=("target",),
        label_target=True,
    )
