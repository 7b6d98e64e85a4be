"""A few labelled seconds on the target: which stretches of each target configuration's Train split keep labels.

The practical case of a new set-up is a short motion-capture session: some
seconds of labels on the new configuration, the rest unlabelled. Three ways to
choose them, per target configuration, for a budget of `seconds`:

* ``first``: the first `seconds` of the recording;
* ``random``: segments of `segment_s` at random places (non-overlapping);
* ``uncertain``: the segments where a score, in practice a trained model's
  posterior state standard deviation, is largest on average (active labelling);
* ``diverse``: uncertain segments that are also typical of the recording and
  unlike each other (information density with a redundancy penalty), so that
  the labels do not all fall in one regime, e.g. contact, where the posterior
  std is large because the state varies most.

:func:`with_target_labels` returns a copy of the data set in which each target
configuration's Train recording keeps its labels only inside the chosen
segments; nothing else changes (Test, source, measurements).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..config import ACTIVE_LABEL_SELECTIONS as ACTIVE
from ..config import LABEL_SELECTIONS as SELECTIONS
from .scenarios import get_scenario
from .schema import DataError, Recording, RobotDataset


def segment_bounds(rec: Recording, segment_s: float) -> list[tuple[int, int]]:
    """The recording cut into consecutive segments of `segment_s` seconds: [(start, stop)) sample indices."""
    t = rec.time - rec.time[0]
    edges = np.searchsorted(t, np.arange(0.0, t[-1] + segment_s, segment_s), side="left")
    edges = np.unique(np.append(edges, rec.length))
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def _count(seconds: float, segment_s: float, available: int) -> int:
    return min(available, max(1, int(round(seconds / segment_s))))


def select_first(rec: Recording, seconds: float) -> np.ndarray:
    """[T] bool: the samples in the first `seconds` of the recording."""
    return (rec.time - rec.time[0]) < seconds


def _keep(rec: Recording, bounds: list[tuple[int, int]], picked) -> np.ndarray:
    """[T] bool: the samples of the segments `picked` (indices into `bounds`)."""
    keep = np.zeros(rec.length, dtype=bool)
    for k in picked:
        a, b = bounds[k]
        keep[a:b] = True
    return keep


def select_random(rec: Recording, seconds: float, segment_s: float, rng: np.random.Generator) -> np.ndarray:
    bounds = segment_bounds(rec, min(segment_s, seconds))
    return _keep(
        rec, bounds, rng.choice(len(bounds), size=_count(seconds, min(segment_s, seconds), len(bounds)), replace=False)
    )


def _score_of(rec: Recording, score: np.ndarray) -> np.ndarray:
    """`score` as [T] float64, refused unless it has one value per sample of `rec`."""
    score = np.asarray(score, dtype=np.float64).reshape(-1)
    if score.shape != (rec.length,):
        raise DataError(f"uncertainty score has {score.size} values for a recording of {rec.length} samples")
    return score


def _segment_scores(score: np.ndarray, bounds: list[tuple[int, int]]) -> np.ndarray:
    """[K] mean `score` per segment; -inf for a segment with a sample without a score (NaN): a mean over a
    few samples would be noisier than the others, so such a segment is picked only when nothing else is left."""
    return np.array([-np.inf if np.isnan(score[a:b]).any() else score[a:b].mean() for a, b in bounds])


def select_uncertain(rec: Recording, seconds: float, segment_s: float, score: np.ndarray) -> np.ndarray:
    """The segments with the largest mean `score` [T] (NaN: no score; a segment with an unscored sample
    comes last); ties: the first in time."""
    seg = min(segment_s, seconds)
    bounds = segment_bounds(rec, seg)
    order = np.argsort(-_segment_scores(_score_of(rec, score), bounds), kind="stable")
    return _keep(rec, bounds, order[: _count(seconds, seg, len(bounds))])


def _segment_summaries(features: np.ndarray, bounds: list[tuple[int, int]]) -> np.ndarray:
    """[K, 2F]: per segment, the mean and std of each feature column standardised over the recording."""
    f = np.asarray(features, dtype=np.float64)
    f = (f - f.mean(axis=0)) / np.where(f.std(axis=0) > 0, f.std(axis=0), 1.0)
    return np.array([np.r_[f[a:b].mean(axis=0), f[a:b].std(axis=0)] for a, b in bounds])


def segment_similarity(summaries: np.ndarray) -> np.ndarray:
    """[K, K] similarity exp(-d2 / mean d2) of segment summaries (d2: squared distance; the bandwidth is the
    mean over distinct pairs, so that it follows the spread of the recording and needs no setting)."""
    d2 = ((summaries[:, None, :] - summaries[None, :, :]) ** 2).sum(axis=-1)
    off = d2[~np.eye(len(d2), dtype=bool)]
    scale = off.mean() if off.size and off.mean() > 0 else 1.0
    return np.exp(-d2 / scale)


def select_diverse(
    rec: Recording, seconds: float, segment_s: float, score: np.ndarray, features: np.ndarray
) -> np.ndarray:
    """Uncertain, typical and unlike each other: pick k maximises u_k * d_k * (1 - max_c s_kc), where u_k is
    segment k's mean `score`, d_k its mean similarity to every segment of the recording (information
    density: an outlier counts less), s the similarity of `features` [T, F] summarised per segment, and c
    runs over the segments picked before (none for the first pick: the factor is 1). Ties: the first in time."""
    features = np.asarray(features, dtype=np.float64)
    if features.ndim != 2 or features.shape[0] != rec.length:
        raise DataError(
            f"label-selection features have shape {features.shape}; want ({rec.length}, F) for this recording"
        )
    seg = min(segment_s, seconds)
    bounds = segment_bounds(rec, seg)
    u = _segment_scores(_score_of(rec, score), bounds)
    sim = segment_similarity(_segment_summaries(features, bounds))
    value = np.where(np.isfinite(u), u, 0.0) * sim.mean(axis=1)
    picked: list[int] = []
    for _ in range(_count(seconds, seg, len(bounds))):
        redundancy = sim[:, picked].max(axis=1) if picked else np.zeros(len(bounds))
        gain = value * (1.0 - redundancy)
        left = [k for k in range(len(bounds)) if k not in picked]
        candidates = [k for k in left if np.isfinite(u[k])] or left  # unscored segments come last
        picked.append(max(candidates, key=lambda k: gain[k]))  # ties: the first in time
    return _keep(rec, bounds, picked)


def held_out_tail(keep: np.ndarray, share: float) -> np.ndarray:
    """[T] bool: the last `share` of the samples `keep` marks, in time order (none where share is 0)."""
    idx = np.flatnonzero(keep)
    n = int(round(share * len(idx)))
    held = np.zeros_like(keep, dtype=bool)
    if n > 0:
        held[idx[-n:]] = True
    return held


def stretches(keep: np.ndarray, t: np.ndarray) -> list[tuple[float, float]]:
    """The runs of `keep` [T] as (first, last) times of `t` [T], seconds rounded to the millisecond."""
    starts = np.flatnonzero(keep & ~np.r_[False, keep[:-1]])
    stops = np.flatnonzero(keep & ~np.r_[keep[1:], False])
    return [(round(float(t[a]), 3), round(float(t[b]), 3)) for a, b in zip(starts, stops)]


def blocks_of(time: np.ndarray, keep: np.ndarray, block_s: float) -> np.ndarray:
    """[T] int: the block of each sample that `keep` marks (-1 elsewhere): runs of `keep` cut every `block_s` s."""
    keep = np.asarray(keep, dtype=bool)
    out = np.full(len(keep), -1, dtype=np.int64)
    starts = np.flatnonzero(keep & ~np.r_[False, keep[:-1]])
    stops = np.flatnonzero(keep & ~np.r_[keep[1:], False])
    block = 0
    for a, b in zip(starts, stops):
        t = time[a : b + 1] - time[a]
        cut = np.maximum(np.floor(t / block_s - 1e-6), 0).astype(np.int64)  # a sample on a boundary closes its block
        out[a : b + 1] = block + cut
        block += int(cut.max()) + 1
    return out


def split_alternate_blocks(keep: np.ndarray, t: np.ndarray, block_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Two disjoint halves of the samples `keep` marks: its even and its odd `block_s`-second blocks (blocks_of)."""
    block = blocks_of(t, keep, block_s)
    return keep & (block % 2 == 0), keep & (block % 2 == 1)


def in_stretches(t: np.ndarray, spans) -> np.ndarray:
    """[T] bool: the samples of `t` [T] inside the (first, last) stretches of :func:`stretches`, whose times
    are rounded to the millisecond: a sample within half a millisecond of an end is inside."""
    inside = np.zeros(len(t), dtype=bool)
    for a, b in spans:
        inside |= (t >= a - 5e-4) & (t <= b + 5e-4)
    return inside


def with_target_labels(
    dataset: RobotDataset,
    scenario,
    seconds: float,
    select: str = "first",
    segment_s: float = 10.0,
    seed: int = 0,
    scores: dict[str, np.ndarray] | None = None,
    features: dict[str, np.ndarray] | None = None,
    held_out_s: float = 0.0,
) -> RobotDataset:
    """A copy of `dataset` whose target configurations keep Train labels only in `seconds` of chosen segments.

    `scores` (``uncertain``, ``diverse``): per target configuration, a score per Train sample;
    `features` (``diverse``): per target configuration, features [T, F] per Train sample whose
    segment summaries say how alike two segments are.
    `held_out_s`: of the chosen samples, the last ones in time, `held_out_s` seconds' worth, lose their
    labels in the copy too: held out from training. Their odd 1-s blocks set the model's intervals
    afterwards (``"calibration"``), their even ones choose the model to deploy (``"choice"``): disjoint,
    so that the choice does not bias the intervals' quantile.
    The chosen stretches are recorded in ``meta["target_labels"]`` (seconds from the start).
    """
    scenario = get_scenario(scenario)
    if select not in SELECTIONS:
        raise DataError(f"label selection must be one of {', '.join(SELECTIONS)}; got {select!r}")
    if not (math.isfinite(seconds) and seconds > 0):
        raise DataError(f"target label budget must be a positive number of seconds; got {seconds}")
    if not (math.isfinite(segment_s) and segment_s > 0):
        raise DataError(f"label segment length must be positive; got {segment_s}")
    if select in ACTIVE and not scores:
        raise DataError(f"{select} label selection needs an uncertainty score per target Train sample")
    if select == "diverse" and not features:
        raise DataError("diverse label selection needs features per target Train sample")
    if not (math.isfinite(held_out_s) and 0 <= held_out_s < seconds):
        raise DataError(f"held-out label seconds must be in [0, {seconds:g}) of the {seconds:g} s; got {held_out_s}")
    rng = np.random.default_rng([seed, 2024])
    recordings = dict(dataset.recordings)
    chosen, held_out, choice = {}, {}, {}
    for cfg in scenario.target:
        rec = dataset.get(cfg, "Train")
        if select == "first":
            keep = select_first(rec, seconds)
        elif select == "random":
            keep = select_random(rec, seconds, segment_s, rng)
        else:
            if cfg not in scores:
                raise DataError(f"no uncertainty score for target configuration {cfg!r}")
            if select == "uncertain":
                keep = select_uncertain(rec, seconds, segment_s, scores[cfg])
            elif cfg not in features:
                raise DataError(f"no label-selection features for target configuration {cfg!r}")
            else:
                keep = select_diverse(rec, seconds, segment_s, scores[cfg], features[cfg])
        t = rec.time - rec.time[0]
        held = held_out_tail(keep, held_out_s / seconds)
        if held.any():
            # disjoint halves, so that choosing the model to deploy does not bias the intervals' quantile
            choose, calibrate = split_alternate_blocks(held, t)
            held_out[cfg] = stretches(calibrate, t)
            choice[cfg] = stretches(choose, t)
            keep = keep & ~held
        mask = rec.mask & keep[:, None]
        recordings[(cfg, "Train")] = replace(rec, x=np.where(mask, rec.x, np.nan), mask=mask)
        chosen[cfg] = stretches(keep, t)
    meta = dict(dataset.meta)
    meta["target_labels"] = {
        "seconds": float(seconds),
        "select": select,
        "segment_s": float(segment_s),
        "segments": chosen,
    }
    if held_out:
        meta["target_labels"].update(calibration_s=float(held_out_s), calibration=held_out, choice=choice)
    return RobotDataset(
        recordings=recordings,
        measurement_names=dataset.measurement_names,
        state_names=dataset.state_names,
        measurement_units=dataset.measurement_units,
        state_units=dataset.state_units,
        state_groups=dict(dataset.state_groups),
        meta=meta,
    )
