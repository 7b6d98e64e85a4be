"""Predictions on test recordings and metrics per domain and state group.

Metrics are plain functions of (prediction, truth, mask), in the spirit of
``pyro.contrib.forecast``'s ``eval_rmse``. Test predictions follow the paper's
convention: windows of the training length, stitched back to a series (the whole
first window, then the last `stride` steps of each later window).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from ..data.scenarios import Scenario
from ..data.schema import Recording, RobotDataset
from ..data.windows import make_windows, stitch_windows

Predictor = Callable[[torch.Tensor], torch.Tensor]  # scaled y [B, T, n_y] -> scaled x [B, T, n_x]


def rmse(pred: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Root mean squared error over the elements where `mask` is True (all if None)."""
    err2 = (np.asarray(pred, dtype=np.float64) - np.asarray(truth, dtype=np.float64)) ** 2
    if mask is None:
        return float(np.sqrt(err2.mean()))
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return float("nan")
    return float(np.sqrt(err2[mask].mean()))


@torch.no_grad()
def predict_windows(predict: Predictor, y_windows: np.ndarray, batch: int = 1024) -> np.ndarray:
    out = [
        predict(torch.as_tensor(y_windows[i : i + batch], dtype=torch.float32)).cpu().numpy()
        for i in range(0, len(y_windows), batch)
    ]
    return np.concatenate(out, axis=0)


def predict_series(
    predict: Predictor, y_scaled: np.ndarray, seq_len: int, stride: int = 1, whole: bool = False, full: bool = False
) -> np.ndarray:
    """Scaled state predictions [T', n_x] for a scaled measurement series [T, n_y].

    `whole=False` (the paper's): windows of `seq_len`, stitched; T' = seq_len + (W - 1) * stride.
    `whole=True`: one pass over the whole sequence (the memory is never reset); T' = T.
    `full=True`: every sample gets a prediction (T' = T): a last window ending at the last sample
    covers what the stride leaves over, and a series shorter than a window is one pass.
    """
    if whole or (full and len(y_scaled) < seq_len):
        return predict_windows(predict, y_scaled[None])[0]
    windows = make_windows(y_scaled, seq_len, stride)
    out = stitch_windows(predict_windows(predict, windows), stride=stride)
    if full and len(out) < len(y_scaled):
        last = predict_windows(predict, y_scaled[None, -seq_len:])[0]
        out = np.concatenate([out, last[len(out) - len(y_scaled) :]])
    return out


def evaluate(
    predict: Predictor,
    dataset: RobotDataset,
    scenario: Scenario,
    scalers,
    seq_len: int,
    stride: int = 1,
    split: str = "Test",
    whole: bool = False,
) -> dict:
    """RMSE on scaled states (all, per group) and in physical units per group, for source and target.

    Returns {"source": {...}, "target": {...}, "configurations": {cfg: {...}}}; each
    holds `rmse` (scaled, all states), `rmse_<group>` (scaled) and
    `rmse_<group>_phys` with `unit_<group>` (physical units, where the group's
    states share one unit). Elements without a label are left out.
    """
    y_scaler, x_scaler = scalers
    per_cfg: dict[str, dict] = {}
    pooled: dict[str, list] = {"source": [], "target": []}
    for domain, cfgs in (("source", scenario.source), ("target", scenario.target)):
        for cfg in cfgs:
            rec: Recording = dataset.get(cfg, split)
            y_s = y_scaler.transform(rec.y)
            pred_s = predict_series(predict, y_s, seq_len, stride, whole=whole)
            n = len(pred_s)
            truth = rec.x[:n]
            mask = rec.mask[:n]
            truth_s = x_scaler.transform(np.where(mask, truth, 0.0))
            pred_phys = x_scaler.inverse_transform(pred_s)
            item = (pred_s, truth_s, pred_phys, np.where(mask, truth, 0.0), mask)
            pooled[domain].append(item)
            per_cfg[cfg] = {"domain": domain, "samples": n, **_metrics([item], dataset)}
    return {d: _metrics(items, dataset) for d, items in pooled.items()} | {"configurations": per_cfg}


def outside_ranges(dataset: RobotDataset, scenario: Scenario, scalers, split: str = "Test") -> dict:
    """Per domain, the share of each measurement's values and each state's labelled values that lie
    outside the range its scaler was fitted on: ``{domain: {"measurements": {name: share}, "states": {...}}}``.

    These values are clipped by a clipping scaler and extrapolated by one that does not clip.
    A share is None where a state has no label in that domain.
    """
    y_scaler, x_scaler = scalers
    out = {}
    for domain, cfgs in (("source", scenario.source), ("target", scenario.target)):
        recs = [dataset.get(c, split) for c in cfgs]
        y = np.concatenate([r.y for r in recs])
        x = np.concatenate([r.x for r in recs])
        mask = np.concatenate([r.mask for r in recs])
        shares = {
            "measurements": zip(dataset.measurement_names, y_scaler.outside_share(y)),
            "states": zip(dataset.state_names, x_scaler.outside_share(x, mask)),
        }
        out[domain] = {
            kind: {n: (None if np.isnan(v) else float(v)) for n, v in pairs} for kind, pairs in shares.items()
        }
    return out


def range_warnings(ranges: dict, clip: bool, threshold: float = 0.01, split: str = "Test") -> list[str]:
    """One line per domain and kind (measurements, states) naming each one with more than `threshold`
    of its values outside the range the scaler was fitted on, with that share."""
    fate = "clipped to it" if clip else "extrapolated"
    lines = []
    for domain, kinds in ranges.items():
        for kind, shares in kinds.items():
            over = [
                f"{name} {100 * share:.1f} %"
                for name, share in shares.items()
                if share is not None and share > threshold
            ]
            if over:
                lines.append(
                    f"{domain} {split}: {kind} outside the range the scaler was fitted on ({fate}): {', '.join(over)}"
                )
    return lines


def metric_key(group: str | None = None, physical: bool = False) -> str:
    """The key of an RMSE in :func:`evaluate`'s results: `rmse` (all states, scaled), `rmse_<group>`
    (scaled), `rmse_<group>_phys` (physical units, unit in `unit_<group>`)."""
    if group is None:
        return "rmse"
    return f"rmse_{group}_phys" if physical else f"rmse_{group}"


def _metrics(items: list, dataset: RobotDataset) -> dict:
    pred_s, truth_s, pred_p, truth_p, mask = (np.concatenate(parts, axis=0) for parts in zip(*items))
    out = {metric_key(): rmse(pred_s, truth_s, mask)}
    for group, idx in dataset.state_groups.items():
        idx = list(idx)
        out[metric_key(group)] = rmse(pred_s[:, idx], truth_s[:, idx], mask[:, idx])
        units = {dataset.state_units[i] for i in idx}
        if len(units) == 1:
            out[metric_key(group, physical=True)] = rmse(pred_p[:, idx], truth_p[:, idx], mask[:, idx])
            out[f"unit_{group}"] = units.pop()
    return out
