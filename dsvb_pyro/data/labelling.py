"""A few labelled seconds on the target: which stretches of each target configuration's Train split keep labels.

The practical case of a new set-up is a short motion-capture session: some
seconds of labels on the new configuration, the rest unlabelled. Three ways to
choose them, per target configuration, for a budget of `seconds`:

* ``first``: the first `seconds` of the recording;
* ``random``: segments of `segment_s` at random places (non-overlapping);
* ``uncertain``: the segments where a score, in practice a trained model's
  posterior state standard deviation, is largest on average (active labelling).

:func:`with_target_labels` returns a copy of the data set in which each target
configuration's Train recording keeps its labels only inside the chosen
segments; nothing else changes (Test, source, measurements).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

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


def select_random(rec: Recording, seconds: float, segment_s: float, rng: np.random.Generator) -> np.ndarray:
    bounds = segment_bounds(rec, min(segment_s, seconds))
    keep = np.zeros(rec.length, dtype=bool)
    for k in rng.choice(len(bounds), size=_count(seconds, min(segment_s, seconds), len(bounds)), replace=False):
        a, b = bounds[k]
        keep[a:b] = True
    return keep


def select_uncertain(rec: Recording, seconds: float, segment_s: float, score: np.ndarray) -> np.ndarray:
    """The segments with the largest mean `score` [T] (ties: the earlier segment)."""
    score = np.asarray(score, dtype=np.float64).reshape(-1)
    if score.shape != (rec.length,):
        raise DataError(f"uncertainty score has {score.size} values for a recording of {rec.length} samples")
    seg = min(segment_s, seconds)
    bounds = segment_bounds(rec, seg)
    means = np.array([np.nanmean(score[a:b]) for a, b in bounds])
    order = np.argsort(-means, kind="stable")
    keep = np.zeros(rec.length, dtype=bool)
    for k in order[: _count(seconds, seg, len(bounds))]:
        a, b = bounds[k]
        keep[a:b] = True
    return keep


def with_target_labels(
    dataset: RobotDataset,
    scenario,
    seconds: float,
    select: str = "first",
    segment_s: float = 10.0,
    seed: int = 0,
    scores: dict[str, np.ndarray] | None = None,
) -> RobotDataset:
    """A copy of `dataset` whose target configurations keep Train labels only in `seconds` of chosen segments.

    `scores` (``uncertain`` only): per target configuration, a score per Train sample.
    The chosen stretches are recorded in ``meta["target_labels"]`` (seconds from the start).
    """
    scenario = get_scenario(scenario)
    if select not in SELECTIONS:
        raise DataError(f"label selection must be one of {', '.join(SELECTIONS)}; got {select!r}")
    if not (math.isfinite(seconds) and seconds > 0):
        raise DataError(f"target label budget must be a positive number of seconds; got {seconds}")
    if not (math.isfinite(segment_s) and segment_s > 0):
        raise DataError(f"label segment length must be positive; got {segment_s}")
    if select == "uncertain" and not scores:
        raise DataError("uncertain label selection needs an uncertainty score per target Train sample")
    rng = np.random.default_rng([seed, 2024])
    recordings = dict(dataset.recordings)
    chosen = {}
    for cfg in scenario.target:
        rec = dataset.get(cfg, "Train")
        if select == "first":
            keep = select_first(rec, seconds)
        elif select == "random":
            keep = select_random(rec, seconds, segment_s, rng)
        else:
            if cfg not in scores:
                raise DataError(f"no uncertainty score for target configuration {cfg!r}")
            keep = select_uncertain(rec, seconds, segment_s, scores[cfg])
        mask = rec.mask & keep[:, None]
        recordings[(cfg, "Train")] = replace(rec, x=np.where(mask, rec.x, np.nan), mask=mask)
        t = rec.time - rec.time[0]
        starts = np.flatnonzero(keep & ~np.r_[False, keep[:-1]])
        stops = np.flatnonzero(keep & ~np.r_[keep[1:], False])
        chosen[cfg] = [(round(float(t[a]), 3), round(float(t[b]), 3)) for a, b in zip(starts, stops)]
    meta = dict(dataset.meta)
    meta["target_labels"] = {"seconds": float(seconds), "select": select, "segment_s": float(segment_s), "segments": chosen}
    return RobotDataset(
        recordings=recordings, measurement_names=dataset.measurement_names, state_names=dataset.state_names,
        measurement_units=dataset.measurement_units, state_units=dataset.state_units,
        state_groups=dict(dataset.state_groups), meta=meta,
    )
