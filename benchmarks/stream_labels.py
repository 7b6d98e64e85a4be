"""Streaming with a label every few seconds: does the interval scale keep its coverage, and do labels help?

    python benchmarks/stream_labels.py --model RUN/dsvb+-gru [--every 10] [--window 120] [--warmup 60]
        [--gamma G] [--label-window N] [--offset-half-life ROWS [--fixed-carry]] [--keep-scale]
        [--data DATA --columns COLUMNS] [--csv rows.csv --drift-csv bins.csv --name NAME]

Streams every target recording of the model's scenario (Train, then Test, each from a fresh memory; with
`--keep-scale` the interval scale and the carried share the labels set go on from one recording to the next)
through ``StateEstimator`` twice, in one process:

* zero-shot: no label;
* labelled: the true state revealed on one row every `--every` seconds (``step(y, observed)``, as
  ``stream --labels`` does): it corrects the estimates after it and moves the interval scale online.

Scored only on the rows whose label was not revealed. Per state group it prints

* the running 90 % coverage over the last `--window` seconds, and the share of the time after the first
  `--warmup` seconds (per recording) in which it lies in 0.85-0.95 (the goal: at least 0.9); beside it the
  same share in hindsight, for the labelled stream's intervals times the one factor per recording that
  makes them cover 90 % of it: what the best scale constant over a recording could reach; and the same
  share for an estimator calibrated at every moment whose errors are as correlated in time as these
  (``calibrated_surrogate``): what any calibration, however adaptive, could reach with errors this slow;
* the overall coverage, labelled and zero-shot;
* the RMSE in the 5 s after each label over the zero-shot RMSE of the same rows (the goal: below 1);
* the RMSE and the 90 % coverage against the time since the last label, in 2-s bins, against zero-shot
  on the same rows (drift over a long run).

With `--csv`, one row per state group is appended; with `--drift-csv`, one row per state group and bin.
"""

from __future__ import annotations

import argparse
import datetime
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np
from paired_seeds import append_row  # noqa: E402


def stream(est, rec, every_rows: int | None, keep_scale: bool = False):
    """(means, stds, revealed [T] bool) of one recording streamed from a fresh memory."""
    est.reset(keep_scale=keep_scale)
    means, stds, revealed = [], [], np.zeros(len(rec.y), dtype=bool)
    for t in range(len(rec.y)):
        label = every_rows is not None and t % every_rows == every_rows - 1 and rec.mask[t].any()
        obs = np.where(rec.mask[t], rec.x[t], np.nan) if label else None
        mean, std = est.step(rec.y[t], obs)
        means.append(mean)
        stds.append(std)
        revealed[t] = label
    return np.array(means), np.array(stds), revealed


def calibrated_surrogate(resid: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """[T, D] the normalised errors of an estimator calibrated at every moment, as correlated in time as `resid`.

    A Fourier surrogate: `resid`'s spectrum with random phases (one set for all columns, so that their
    cross-correlation stays), every column scaled to unit variance. The result is stationary and Gaussian,
    so ``|r| <= z`` holds with probability 0.9 on every row; what is left of the running coverage's swing
    is the errors' own correlation in time.
    """
    T = len(resid)
    spectrum = np.fft.rfft(resid - resid.mean(0), axis=0)
    phase = np.exp(2j * np.pi * rng.random(len(spectrum)))
    phase[0] = 1.0
    if T % 2 == 0:
        phase[-1] = 1.0  # the Nyquist term of an even length stays real
    out = np.fft.irfft(spectrum * phase[:, None], n=T, axis=0)
    return out / np.maximum(out.std(0), 1e-12)


def correlation_time(resid: np.ndarray, dt: float) -> float:
    """Seconds until the normalised errors' autocorrelation (mean over columns) first falls below 1/e."""
    r = resid - resid.mean(0)
    f = np.fft.rfft(r, n=2 * len(r), axis=0)
    acf = np.fft.irfft(np.abs(f) ** 2, axis=0)[: len(r)].mean(1)
    below = np.nonzero(acf < acf[0] / np.e)[0]
    return float(below[0] * dt) if len(below) else float(len(r) * dt)


def running_share(hit: np.ndarray, time: np.ndarray, window_s: float) -> np.ndarray:
    """[T] the share of `hit` over the trailing `window_s` seconds (NaN where nothing is scored yet)."""
    out = np.full(len(hit), np.nan)
    valid = ~np.isnan(hit)
    csum = np.cumsum(np.where(valid, hit, 0.0))
    ccnt = np.cumsum(valid)
    start = np.searchsorted(time, time - window_s, side="left")
    for i in range(len(hit)):
        a = start[i]
        n = ccnt[i] - (ccnt[a - 1] if a > 0 else 0)
        if n:
            out[i] = (csum[i] - (csum[a - 1] if a > 0 else 0.0)) / n
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, required=True, help="a DSVB model folder")
    p.add_argument("--data", type=Path, help="default: the data the run was trained on")
    p.add_argument("--columns", type=Path, help="the TOML column mapping of --data; default: the model's")
    p.add_argument("--every", type=float, default=10.0, help="seconds between revealed labels")
    p.add_argument("--window", type=float, default=120.0, help="seconds of the running coverage")
    p.add_argument("--warmup", type=float, default=60.0, help="seconds of each recording not scored for the band")
    p.add_argument("--after", type=float, default=5.0, help="seconds after a label whose error is compared")
    p.add_argument("--gamma", type=float, default=0.05, help="step of the online interval scale")
    p.add_argument(
        "--offset-half-life", type=float, default=50.0, help="rows over which a label's correction halves (0: none)"
    )
    p.add_argument(
        "--fixed-carry",
        action="store_true",
        help="a label's correction halves every --offset-half-life rows throughout",
    )
    p.add_argument("--label-window", type=int, default=100, help="labels whose scores set the online quantile")
    p.add_argument("--keep-scale", action="store_true", help="carry the interval scale from recording to recording")
    p.add_argument("--bin", type=float, default=2.0, help="seconds per bin of the time since the last label")
    p.add_argument("--csv", type=Path)
    p.add_argument("--drift-csv", type=Path)
    p.add_argument("--name", default="")
    args = p.parse_args(argv)

    import torch

    from dsvb_pyro.data.requests import load_data_file
    from dsvb_pyro.data.timing import dataset_interval
    from dsvb_pyro.estimator import Estimator
    from dsvb_pyro.evaluation.model_folders import resolve_dataset
    from dsvb_pyro.evaluation.scores import normal_quantile
    from dsvb_pyro.streaming import StateEstimator

    torch.set_num_threads(1)
    model = Estimator.load(args.model)
    if args.columns is not None:
        data = args.data or Path(model.meta["data"])
        dataset = load_data_file(data, args.columns)
    else:  # the data and the column mapping the model was trained with
        dataset, data = resolve_dataset(model, args.model, args.data)
    dt = dataset_interval(dataset, model.scenario.target)
    every_rows = max(1, round(args.every / dt))
    z = normal_quantile(0.95)
    half_life = args.offset_half_life or None
    carry = "fixed" if args.fixed_carry else "learned"  # the rows' name for the rule
    labelled = StateEstimator(
        model=model,
        online_gamma=args.gamma,
        online_window=args.label_window,
        offset_half_life=half_life,
        learn_carry=not args.fixed_carry,
    )
    zero = StateEstimator(model=model)
    groups = model.state_groups
    rng = np.random.default_rng(0)
    keys = (
        "hit",
        "hit0",
        "in_band",
        "in_band_best",
        "in_band_calibrated",
        "tau",
        "sq",
        "sq0",
        "row_hit",
        "row_hit0",
        "since",
    )
    pooled = {g: {k: [] for k in keys} for g in groups}
    for cfg in model.scenario.target:
        for split in ("Train", "Test"):
            rec = dataset.get(cfg, split)
            m1, s1, revealed = stream(labelled, rec, every_rows, args.keep_scale)
            m0, s0, _ = stream(zero, rec, None)
            t = rec.time - rec.time[0]
            last = np.where(revealed, t, -np.inf)
            since = t - np.maximum.accumulate(last)
            for g, idx in groups.items():
                idx = list(idx)
                m = rec.mask[:, idx] & ~revealed[:, None]
                x = np.nan_to_num(rec.x[:, idx])
                score = np.divide(
                    np.abs(m1[:, idx] - x), z * s1[:, idx], out=np.full_like(x, np.inf), where=s1[:, idx] > 0
                )
                hit, hit0 = score <= 1.0, np.abs(m0[:, idx] - x) <= z * s0[:, idx]
                best = np.quantile(score[m], 0.9) if m.any() else 1.0  # the one factor, in hindsight
                resid = np.divide(x - m1[:, idx], s1[:, idx], out=np.zeros_like(x), where=m & (s1[:, idx] > 0))
                draws = [("in_band", hit), ("in_band_best", score <= best)]
                draws += [("in_band_calibrated", np.abs(calibrated_surrogate(resid, rng)) <= z) for _ in range(20)]
                for key, h in draws:
                    row = np.where(m.any(1), (h & m).sum(1) / np.maximum(m.sum(1), 1), np.nan)
                    share = running_share(row, t, args.window)
                    scored = (t >= args.warmup) & ~np.isnan(share)
                    pooled[g][key].append((share[scored] >= 0.85) & (share[scored] <= 0.95))
                pooled[g]["tau"].append(correlation_time(resid, dt))
                pooled[g]["hit"].append(hit[m])
                pooled[g]["hit0"].append(hit0[m])
                pooled[g]["row_hit"].append(np.where(m, hit, np.nan))
                pooled[g]["row_hit0"].append(np.where(m, hit0, np.nan))
                sq, sq0 = ((m1[:, idx] - x) ** 2), ((m0[:, idx] - x) ** 2)
                pooled[g]["sq"].append(np.where(m, sq, np.nan))
                pooled[g]["sq0"].append(np.where(m, sq0, np.nan))
                pooled[g]["since"].append(since)
    date = datetime.date.today().isoformat()
    rows, drift = [], []
    print(
        f"model {args.model}; data {data}; a label every {args.every:g} s ({every_rows} rows of {dt:.3g} s)"
        + ("; the scale carried across recordings" if args.keep_scale else "")
    )
    for g, d in pooled.items():
        in_band, best = np.concatenate(d["in_band"]), np.concatenate(d["in_band_best"])
        calibrated, tau = np.concatenate(d["in_band_calibrated"]), float(np.median(d["tau"]))
        cov, cov0 = np.concatenate(d["hit"]).mean(), np.concatenate(d["hit0"]).mean()
        sq, sq0 = np.concatenate(d["sq"]), np.concatenate(d["sq0"])
        row_hit, row_hit0 = np.concatenate(d["row_hit"]), np.concatenate(d["row_hit0"])
        since = np.concatenate(d["since"])
        near = (since > 0) & (since <= args.after)
        after = np.sqrt(np.nanmean(sq[near])) / np.sqrt(np.nanmean(sq0[near]))
        print(
            f"{g}: running {100 * 0.9:g} % coverage ({args.window:g} s) in 0.85-0.95 for {in_band.mean():.2f} of the "
            f"time after {args.warmup:g} s (the best constant scale per recording, in hindsight: {best.mean():.2f}; "
            f"calibrated at every moment, errors as slow: {calibrated.mean():.2f}; errors correlated over "
            f"{tau:.3g} s); "
            f"coverage {cov:.3f} (zero-shot {cov0:.3f}); RMSE in the {args.after:g} s after a label / zero-shot: "
            f"{after:.3f}"
        )
        bins = np.arange(0, args.every + args.bin, args.bin)
        parts = []
        for a, b in zip(bins[:-1], bins[1:]):
            w = (since > a) & (since <= b)
            if not np.isfinite(sq[w]).any():
                continue
            rmse, rmse0 = np.sqrt(np.nanmean(sq[w])), np.sqrt(np.nanmean(sq0[w]))
            parts.append(f"{a:g}-{b:g} s {rmse:.4g} ({rmse0:.4g})")
            drift.append(
                {
                    "name": args.name,
                    "group": g,
                    "since_from_s": round(float(a), 3),
                    "since_to_s": round(float(b), 3),
                    "rmse": round(float(rmse), 5),
                    "rmse_zero_shot": round(float(rmse0), 5),
                    "coverage90": round(float(np.nanmean(row_hit[w])), 4),
                    "coverage90_zero_shot": round(float(np.nanmean(row_hit0[w])), 4),
                    "unit": model.state_units[list(groups[g])[0]],
                    "keep_scale": args.keep_scale,
                    "carry": carry,
                    "date": date,
                }
            )
        print(f"  RMSE by time since the last label (zero-shot on the same rows): {'; '.join(parts)}")
        rows.append(
            {
                "name": args.name,
                "model": str(args.model),
                "group": g,
                "every_s": args.every,
                "window_s": args.window,
                "keep_scale": args.keep_scale,
                "gamma": args.gamma,
                "label_window": args.label_window,
                "offset_half_life": args.offset_half_life,
                "carry": carry,
                "in_band_share": round(float(in_band.mean()), 4),
                "in_band_share_hindsight": round(float(best.mean()), 4),
                "in_band_share_calibrated": round(float(calibrated.mean()), 4),
                "correlation_time_s": round(tau, 3),
                "coverage90": round(float(cov), 4),
                "coverage90_zero_shot": round(float(cov0), 4),
                "rmse_after_label_ratio": round(float(after), 4),
                "date": date,
            }
        )
    if args.csv:
        for row in rows:
            append_row(args.csv, row, list(rows[0]))
    if args.drift_csv:
        for row in drift:
            append_row(args.drift_csv, row, list(drift[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
