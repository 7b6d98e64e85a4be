"""The intervals a model gives: set by conformal calibration on held-out labelled target seconds, and said.

* :func:`held_out_conformal`: blocked split-conformal quantiles of the normalised errors on labelled
  target seconds that training did not see (``Estimator.calibrate``; the quantile: ``evaluation.conformal``).
* :func:`calibration_line`, :func:`interval_method`, :func:`coverage_line`: what `fit`, `adapt` and
  `predict` say of a model's intervals.
"""

from __future__ import annotations

import math

import numpy as np

from ..data.labelling import blocks_of, in_stretches
from ..data.schema import DataError, RobotDataset
from .conformal import LEVELS, calibrate_groups
from .scores import normal_quantile

CONFORMAL = "blocked split conformal"
BLOCK_S = 1.0  # seconds: the longest block; neighbouring samples within it share their errors
MIN_BLOCKS = 10  # blocks the held-out seconds are cut into at the least (9 are needed at 0.9)


def auto_block_s(held_out: dict) -> float:
    """The block length for `held_out`: BLOCK_S, shorter where the held-out seconds hold fewer than
    MIN_BLOCKS of them (the blocks then share more of their errors, and the guarantee is weaker)."""
    total = sum(max(b - a, 0.0) for spans in held_out.values() for a, b in spans)
    return BLOCK_S if total <= 0 else min(BLOCK_S, total / MIN_BLOCKS)


def held_out_residuals(est, dataset: RobotDataset, spans: dict, block_s: float) -> dict:
    """Per state group, the errors of `est`'s mean path on the labelled states inside `spans`
    ({configuration: [(first, last) seconds of its Train recording]}): {group: (x - mean [N], std [N],
    block [N])}, the blocks of `block_s` seconds numbered across the configurations. A group with no
    labelled state there is left out."""
    out = {g: ([], [], []) for g in est.state_groups}
    first_block = 0
    for cfg, stretch in spans.items():
        rec = dataset.get(cfg, "Train")
        t = rec.time - rec.time[0]
        block = blocks_of(t, in_stretches(t, stretch), block_s)
        pred = est.predict(rec.y, full=True)
        err = np.nan_to_num(rec.x) - pred.loc
        for g, idx in est.state_groups.items():
            idx = list(idx)
            m = rec.mask[:, idx] & (block >= 0)[:, None]
            out[g][0].append(err[:, idx][m])
            out[g][1].append(pred.scale[:, idx][m] if pred.scale is not None else np.full(int(m.sum()), np.nan))
            out[g][2].append(block[np.nonzero(m)[0]] + first_block)
        first_block += int(block.max()) + 1 if (block >= 0).any() else 0
    return {
        g: tuple(np.concatenate(parts) for parts in (e, sd, b)) for g, (e, sd, b) in out.items() if sum(map(len, e))
    }


def held_out_conformal(
    est, dataset: RobotDataset, held_out: dict, level: float = 0.9, block_s: float | None = None, levels=LEVELS
) -> dict:
    """Blocked split-conformal quantiles of the normalised errors on labelled seconds that training did not see.

    Parameters
    ----------
    est : Estimator
        A fitted DSVB model (its mean path and std, as `predict` gives them).
    dataset : RobotDataset
        Holds the Train recordings of the configurations `held_out` names, with their labels.
    held_out : dict
        {target configuration: [(first, last) seconds of its Train recording]}.
    level : float
        The level whose quantile sets the std factor.
    block_s : float, optional
        Length of the blocks the held-out stretches are cut into (the exchangeable units); default
        :func:`auto_block_s`.
    levels : sequence of float
        Levels to keep a quantile for (``level`` among them).

    Returns
    -------
    dict
        ``{"method", "level", "block_s", "quantiles": {group: {level: q}}, "factors": {group: q / z},
        "labelled": {group: states}, "blocks": {group: blocks}, "held_out"}``: the interval at a kept level L is
        mean +- q_L std; the std factor makes the Gaussian interval at `level` equal to it.
    """
    block_s = auto_block_s(held_out) if block_s is None else float(block_s)
    if not (math.isfinite(block_s) and block_s > 0):
        raise DataError(f"conformal block length must be a positive number of seconds, got {block_s}")
    levels = tuple(sorted({*levels, level}))
    residuals = held_out_residuals(est, dataset, held_out, block_s)
    if not residuals:
        raise DataError(
            f"calibration: no labelled state in the held-out seconds ({', '.join(held_out) or 'none given'}): "
            "nothing to calibrate on"
        )
    with np.errstate(divide="ignore", invalid="ignore"):
        kept = {g: np.abs(err) / std for g, (err, std, _) in residuals.items()}
    n_blocks = {g: len(np.unique(residuals[g][2])) if g in residuals else 0 for g in est.state_groups}
    labelled = {g: int(kept[g].size) if g in kept else 0 for g in est.state_groups}
    quantiles = calibrate_groups(kept, n_blocks, levels)
    z = normal_quantile((1 + level) / 2)
    factors = {}
    for g in est.state_groups:
        q = quantiles.get(g, {})
        if g in kept and level not in q:
            raise DataError(
                f"calibration: state group {g!r} has {n_blocks[g]} held-out block(s) of {block_s:g} s, too few for "
                f"a conformal {level:g} interval; hold out more labelled seconds"
            )
        factors[g] = q[level] / z if g in kept else 1.0
    return {
        "method": CONFORMAL,
        "level": level,
        "block_s": block_s,
        "quantiles": {g: {f"{lv:g}": v for lv, v in q.items()} for g, q in quantiles.items()},
        "factors": factors,
        "labelled": labelled,
        "blocks": n_blocks,
        "held_out": held_out,
    }


def calibration_line(calibration: dict) -> str:
    """What a command says of an ``Estimator.calibrate`` result: how the intervals were set, per group."""
    if calibration.get("method") == CONFORMAL:
        return (
            f"intervals set by {CONFORMAL} on the held-out labelled seconds ({calibration['block_s']:g}-s blocks), "
            "std factor "
            + ", ".join(
                f"{g} {k:.2f} ({calibration['labelled'][g]} labels, {calibration['blocks'][g]} blocks)"
                for g, k in calibration["factors"].items()
            )
        )
    # a model saved with a plain quantile of the held-out scores: it loads, and says what it carries
    return "intervals scaled by a std factor (a plain quantile of held-out scores, no conformal rank correction), " + (
        ", ".join(f"{g} {k:.2f} ({calibration['labelled'][g]} labels)" for g, k in calibration["factors"].items())
    )


def interval_method(meta: dict) -> str:
    """In words, what set a model's intervals (its ``meta``)."""
    calibration = (meta or {}).get("calibration") or {}
    if calibration.get("method") == CONFORMAL:
        return f"{CONFORMAL} on held-out labelled target seconds"
    if calibration:
        return "a std factor on held-out labelled target seconds (no conformal rank correction)"
    return "the model's own std, not calibrated on labels"


GAP_DIFFERS = 0.75  # a domain-gap accuracy from which the target is taken to differ from the source


def coverage_line(label: str, meta: dict, coverage: dict, gap: float | None, level: float = 0.9) -> list[str]:
    """What `fit` says of a DSVB model's intervals: the method that set them, the share of labelled Test
    states they cover per domain and group, and a warning where nothing on the target checked them."""
    parts = [
        f"{domain} {g} {100 * v:.1f} %"
        for domain, groups in coverage.items()
        for g, v in groups.items()
        if np.isfinite(v)
    ]
    lines = [
        f"{label}: {100 * level:g} % intervals set by {interval_method(meta)}; on the labelled Test states they cover "
        + (", ".join(parts) if parts else "nothing (no labelled Test state)")
    ]
    target_checked = any(np.isfinite(v) for v in coverage.get("target", {}).values())
    if gap is not None and gap >= GAP_DIFFERS and not (meta or {}).get("calibration"):
        lines.append(
            f"warning: {label}: the domain-gap line ({gap:.2f}) says the target differs from the source, and no "
            "target label calibrated these intervals: fitted on the source, they tend to cover less on a shifted "
            "target" + ("" if target_checked else "; give --target-labels to check them")
        )
    return lines
