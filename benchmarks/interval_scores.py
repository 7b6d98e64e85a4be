"""Interval scores of DSVB models with labelled target seconds: conformal against the model's own std.

    python benchmarks/interval_scores.py --models RUN/.../dsvb+-gru-ft/seed0 [more model folders]
        [--data DATA --columns COLUMNS] [--csv rows.csv --name NAME]

For each model folder (a DSVB model trained with held-out labelled seconds, ``calibration_s > 0``) it
sets the intervals again with this version's calibration (``Estimator.calibrate`` on the held-out
seconds its ``meta["target_labels"]["calibration"]`` names: no retraining), then scores, on the labelled
target Test states, per state group:

* the coverage of the central 50 %, 80 % and 90 % intervals (the wanted shares: the levels);
* their mean width, in the group's unit;
* the 90 % interval (Winkler) score, in the group's unit (lower is better);

for the conformal intervals and for the model's own std (uncalibrated). With `--csv`, one row per model,
group and kind is appended.

``--against`` names a point model for each DSVB model (``gru-ft`` trained with the same held-out seconds):
split-conformal intervals on its absolute residuals on the DSVB model's held-out seconds (one half-width
per state group and level, blocked as the package's calibration blocks them) are scored the same way, and
the DSVB model's mean 90 % width is printed against theirs.

``--scores`` also compares, at 90 % and on the same held-out seconds, three conformal scores: the
package's normalised error |x - mean| / std, the absolute error |x - mean| (intervals of one width per
state), and |x - mean| / (std + the median held-out std of the state); it prints the coverage and the
mean width each gives on the labelled target Test states.
"""

from __future__ import annotations

import argparse
import copy
import datetime
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from paired_seeds import append_row  # noqa: E402

LEVELS = (50.0, 80.0, 90.0)


def scores(est, dataset) -> dict:
    """{group: {coverage_L, width_L, interval_score_90}} on the labelled target Test states."""
    from dsvb_pyro.evaluation.states import split_scores

    return split_scores(est, dataset, est.scenario.target, levels=LEVELS)


def score_halves(tests, idx, half_of, level: float) -> tuple[float, float, float]:
    """(coverage, mean width, mean interval score) on the labelled states `idx` of `tests` [(recording,
    prediction)] of the intervals mean +- half_of(mean, std) (both and the half-widths [T, len(idx)]; std None
    for a point model) at `level`."""
    import numpy as np

    from dsvb_pyro.evaluation.scores import interval_score

    hits, widths, iscore = [], [], []
    for rec, pred in tests:
        m = rec.mask[:, idx]
        x, loc = np.nan_to_num(rec.x[:, idx]), pred.loc[:, idx]
        half = half_of(loc, None if pred.scale is None else pred.scale[:, idx])
        hits.append((np.abs(x - loc) <= half)[m])
        widths.append((2 * half)[m])
        iscore.append(interval_score(loc - half, loc + half, x, level)[m])
    return tuple(float(np.concatenate(v).mean()) for v in (hits, widths, iscore))


def point_conformal_scores(est, point, dataset) -> dict:
    """{group: {coverage_L, width_L, interval_score_90}} on the labelled target Test states of `point`'s mean
    with split-conformal half-widths from its absolute residuals on `est`'s held-out seconds."""
    import numpy as np

    from dsvb_pyro.evaluation.conformal import conformal_quantile
    from dsvb_pyro.evaluation.target_intervals import auto_block_s, held_out_residuals

    held = est.meta["target_labels"]["calibration"]
    mine = (point.meta.get("target_labels") or {}).get("calibration")
    if mine != held:
        print(f"warning: the point model held out {mine}, the DSVB model {held}; using the DSVB's", file=sys.stderr)
    residuals = held_out_residuals(point, dataset, held, auto_block_s(held))
    tests = [(rec, point.predict(rec.y)) for rec in (dataset.get(c, "Test") for c in est.scenario.target)]
    out = {}
    for g, (err, _, block) in residuals.items():
        idx, n = list(point.state_groups[g]), len(np.unique(block))
        entry = {"unit": point.state_units[idx[0]]}
        for lv in LEVELS:
            q = conformal_quantile(np.abs(err), lv / 100.0, n)
            cover, width, iscore = score_halves(tests, idx, lambda loc, _, q=q: np.full_like(loc, q), lv / 100.0)
            entry[f"coverage_{lv:g}"], entry[f"width_{lv:g}"], entry[f"interval_score_{lv:g}"] = cover, width, iscore
        out[g] = entry
    return out


def compare_scores(est, dataset, level: float = 0.9) -> list[str]:
    """Coverage and mean width on the target Test states of three conformal scores on the held-out seconds."""
    import numpy as np

    from dsvb_pyro.evaluation.conformal import conformal_quantile
    from dsvb_pyro.evaluation.target_intervals import auto_block_s, held_out_residuals

    held = est.meta["target_labels"]["calibration"]
    residuals = held_out_residuals(est, dataset, held, auto_block_s(held))
    recs = [dataset.get(cfg, "Test") for cfg in est.scenario.target]
    tests = [(rec, est.predict(rec.y, full=True)) for rec in recs]  # once, for every score and group
    lines = []
    for g, (err, s_, block) in residuals.items():
        idx = list(est.state_groups[g])
        e, n = np.abs(err), len(np.unique(block))  # n: the blocks, as the package's calibration counts them
        floor = float(np.median(s_))
        variants = {
            "normalised": (e / s_, lambda sc, q: q * sc),
            "absolute": (e, lambda sc, q: np.full_like(sc, q)),
            "normalised + median std": (e / (s_ + floor), lambda sc, q, floor=floor: q * (sc + floor)),
        }
        for name, (score, half_of) in variants.items():
            q = conformal_quantile(score, level, n)
            cover, width, _ = score_halves(tests, idx, lambda _, sc, q=q, f=half_of: f(sc, q), level)
            lines.append(f"{g} {name}: coverage {cover:.3f}, mean width {width:.4g}")
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--models", type=Path, nargs="+", required=True)
    p.add_argument("--data", type=Path, help="default: the data each model was trained on")
    p.add_argument("--columns", type=Path, help="the TOML column mapping of a table")
    p.add_argument("--csv", type=Path)
    p.add_argument("--name", default="")
    p.add_argument("--scores", action="store_true", help="also compare three conformal scores at 90 %%")
    p.add_argument("--against", type=Path, nargs="+", help="a point model folder (gru-ft) per DSVB model")
    args = p.parse_args(argv)
    if args.against and len(args.against) != len(args.models):
        p.error(f"--against names {len(args.against)} model(s) for {len(args.models)} --models")

    import torch

    from dsvb_pyro.data.requests import load_data_file
    from dsvb_pyro.estimator import Estimator

    torch.set_num_threads(1)
    rows, date = [], datetime.date.today().isoformat()
    for i, folder in enumerate(args.models):
        est = Estimator.load(folder)
        held = (est.meta.get("target_labels") or {}).get("calibration")
        if not held:
            print(f"{folder}: no held-out labelled seconds (calibration_s 0): skipped", file=sys.stderr)
            continue
        dataset = load_data_file(args.data or Path(est.meta["data"]), args.columns)
        own = copy.copy(est)
        own.meta = {k: v for k, v in est.meta.items() if k not in ("std_scale", "calibration")}
        cal = est.calibrate(dataset, held)
        if args.scores:
            for line in compare_scores(est, dataset):
                print(f"{folder} {line}")
        kinds = [("conformal", scores(est, dataset)), ("own std", scores(own, dataset))]
        if args.against:
            point = Estimator.load(args.against[i])
            kinds.append((f"{point.label} conformal", point_conformal_scores(est, point, dataset)))
            for g, s in kinds[-1][1].items():
                mine = kinds[0][1][g]["width_90"]
                print(
                    f"{folder} {g}: mean 90 % width {mine:.4g} against {s['width_90']:.4g} {s['unit']} of "
                    f"{point.label}'s conformal intervals ({mine / s['width_90']:.2f}x)"
                )
        for kind, by_group in kinds:
            for g, s in by_group.items():
                cover = ", ".join(f"{lv:g} % {s[f'coverage_{lv:g}']:.3f}" for lv in LEVELS)
                print(
                    f"{folder} {g} {kind}: coverage {cover}; width 90 % {s['width_90']:.4g} {s['unit']}; "
                    f"interval score 90 % {s['interval_score_90']:.4g}"
                    + (
                        f" (std factor {cal['factors'][g]:.2f}, {cal['blocks'][g]} blocks)"
                        if kind == "conformal"
                        else ""
                    )
                )
                rows.append(
                    {
                        "name": args.name,
                        "scenario": est.scenario.number if est.scenario.number is not None else est.scenario.name,
                        "model": str(folder),
                        "group": g,
                        "intervals": kind,
                        **{f"coverage{lv:g}": round(s[f"coverage_{lv:g}"], 4) for lv in LEVELS},
                        **{f"width{lv:g}": round(s[f"width_{lv:g}"], 5) for lv in LEVELS},
                        "interval_score90": round(s["interval_score_90"], 5),
                        "unit": s["unit"],
                        "date": date,
                    }
                )
    if args.csv and rows:
        for row in rows:
            append_row(args.csv, row, list(rows[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
