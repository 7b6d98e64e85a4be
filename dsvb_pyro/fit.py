"""`python -m dsvb_pyro.fit`: train DSVB and baselines on a scenario, evaluate, print the table.

With no arguments: simulate the default PSF data if absent (data/psf_sim), train
DSVB-GRU and the GRU baseline on scenario 1 with the `fast` preset, print source
and target RMSE for both, and say where the models, the resolved config and
metrics.json were written.

Any tidy table works too (no Python needed):

    python -m dsvb_pyro.fit --data my_robot.csv --columns my_robot.toml \\
        --source cfgA cfgB --target cfgC --window 8s --stride 1s

The table leads with physical units. Scaling defaults to standardisation on all
source Train data, never clipped; `--scaling paper` is the paper's convention
(min-max on the first source configuration, clipped), and a warning names every
state or measurement of which more than 1 % of the Test values lie outside the
range the scaler was fitted on.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

from . import __version__
from . import fingerprint
from .atomic import write_json
from .config import ACTIVE_LABEL_SELECTIONS, LABEL_SELECTIONS, LR_SCHEDULES, PRESETS, SCALINGS, get_preset, to_dict, with_overrides
from .data.schema import DataError
from .exits import Parser, EPILOG, RefusedError, float_range, guarded, positive_int, seed_type
from .methods import FIT_CHOICES, fit_label
from .device import device_arg, resolve_device
from .data_options import (
    add_data_options,
    add_scenario_options,
    add_window_options,
    load_data,
    sampling_warnings,
    scenario_from,
    window_overrides,
)



def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.fit",
        description="Train DSVB (Pyro) and RNN baselines for cross-configuration soft-robot state inference.",
        epilog=EPILOG,
    )
    add_scenario_options(p)
    p.add_argument("--method", nargs="+", choices=FIT_CHOICES, default=["dsvb", "gru"],
                   help="methods to train (default: dsvb gru): dsvb = the paper's DSVB; dsvb+ = labels supervise its "
                   "encoder mean too (alpha 10 unless --posterior-label-weight; 100 gave the lower error in most "
                   "measured cells, with worse-calibrated intervals: docs/results.md); gru, lstm = regressors on the "
                   "source labels; oracle = a GRU given every target label too; gru-ft = a GRU pretrained on the source and "
                   "fine-tuned on the labelled target seconds (needs --target-labels); dsvb+-ft = dsvb+, then adapted "
                   "on every target window: the labelled seconds by their labels, the rest by the ELBO")
    p.add_argument("--rnn", choices=("gru", "lstm"), default="gru", help="DSVB's memory cell (default gru)")
    p.add_argument("--preset", choices=tuple(PRESETS), default="fast", help="hyperparameter preset (default fast)")
    add_data_options(p)
    p.add_argument("--scaling", choices=tuple(SCALINGS), default="standard",
                   help="state and measurement scaling: standard = standardised on all source Train data (default); "
                   "minmax = min-max on the same data; neither clips; paper = min-max on the first source "
                   "configuration's Train split, clipped to [0, 1] (the paper's convention)")
    add_window_options(p)
    p.add_argument("--target-labels", type=float_range(0.0), metavar="SECONDS",
                   help="label this many seconds of each target configuration's Train split (default 0: zero-shot)")
    p.add_argument("--label-select", choices=LABEL_SELECTIONS, default="first",
                   help="which target seconds are labelled: first = the first SECONDS; random = segments at random "
                   "places; uncertain = after half the epochs, the segments where DSVB's posterior state std is "
                   "largest (train dsvb first: the other methods then get the same labels; with --labels-after-pretraining, "
                   "after dsvb+-ft's zero-shot first stage); diverse = as uncertain, weighted by how typical a "
                   "segment is of the recording and how unlike the segments picked before (default first)")
    p.add_argument("--label-segment", type=float_range(0.0, lo_open=True), metavar="SECONDS",
                   help="segment length of random, uncertain and diverse label selection (default 10)")
    p.add_argument("--labels-after-pretraining", action="store_true",
                   help="dsvb+-ft: train the first stage zero-shot, then choose the labelled seconds (uncertain, diverse: "
                   "by that model's posterior) and use them in the adaptation only (needs --target-labels)")
    p.add_argument("--labelled-share", type=float_range(0.0, 1.0, hi_open=True), metavar="SHARE",
                   help="draw this share, in [0, 1), of every training batch from the target windows that hold "
                   "labelled seconds (default 0: as often as any other window; needs --target-labels)")
    p.add_argument("--epochs", type=positive_int, help="train exactly this many epochs (>= 1) instead of the preset's (fast: 25, and more on a small table: at least 600 batches of source windows)")
    p.add_argument("--adv-weight", type=float_range(0.0), help="override the adversarial weight (finite, >= 0)")
    p.add_argument("--posterior-label-weight", type=float_range(0.0), metavar="ALPHA",
                   help="labels supervise DSVB's encoder mean too: -ALPHA * sum(mask * (q_loc - x*)^2) joins the "
                   "objective (default 0: the paper's objective; docs/model.md)")
    p.add_argument("--label-scale", type=float_range(0.0), metavar="SIGMA",
                   help="a fixed std (scaled units) for DSVB's label term instead of the prior's learned one "
                   "(default 0: learned, the paper's eq. (11); docs/model.md)")
    p.add_argument("--lr-schedule", choices=LR_SCHEDULES,
                   help="step size over the epochs of each training stage: constant (the preset's, the paper's) or "
                   "cosine, from the full step size down towards 0 (docs/model.md)")
    p.add_argument("--decoder-without-memory", action="store_true",
                   help="DSVB's decoder sees the state only, p(y_n | x_n), not the paper's p(y_n | x_n, h_n) (docs/model.md)")
    p.add_argument("--val-share", type=float_range(0.0, 0.5, lo_open=True, hi_open=True),
                   help="hold out this share, in (0, 0.5), of *source* training windows for early stopping")
    p.add_argument("--patience", type=positive_int, help="early-stopping patience in epochs on the source validation RMSE (needs --val-share)")
    p.add_argument("--seed", type=seed_type, default=0, help="seed for numpy, torch and Pyro, 0 to 2**32-1 (default 0)")
    p.add_argument("--out", type=Path, help="output folder (default runs/<scenario>-<preset>-seed<seed>)")
    p.add_argument("--device", type=device_arg, default="auto",
                   help="torch device: auto (CUDA when torch sees it, else cpu; default), cpu, cuda or cuda:N")
    p.add_argument("--resume", action="store_true",
                   help="continue from the checkpoints in --out; refused when --out was trained on other data or settings")
    p.add_argument("--overwrite", action="store_true", help="replace a finished or partial run in --out (refused without it)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--version", action="version", version=f"dsvb_pyro {__version__}")
    return p


def _table(results: dict, groups) -> str:
    """One row per method and domain: RMSE in physical units per state group first, then in scaled units.
    A metric that is not defined (no labels) is shown as n/a."""
    import pandas as pd

    from .evaluate import metric_key

    rows = []
    for label, m in results.items():
        for domain in ("source", "target"):
            r = m[domain]
            row = {"method": label, "domain": domain}
            for g in groups:
                if metric_key(g, physical=True) in r:  # only groups whose states share one unit
                    row[f"{g} ({r[f'unit_{g}']})"] = r[metric_key(g, physical=True)]
            row["all (scaled)"] = r[metric_key()]
            for g in groups:
                row[f"{g} (scaled)"] = r[metric_key(g)]
            rows.append(row)
    frame = pd.DataFrame(rows)
    return frame.to_string(index=False, float_format=lambda v: f"{v:.4f}", na_rep="n/a")


def _undefined(v) -> bool:
    return v is None or (isinstance(v, float) and not math.isfinite(v))


def metric_notes(results: dict, dataset, scenario, split: str = "Test") -> list[str]:
    """Why a metric of the table is not defined: one line per domain (and state group) without labels."""
    import numpy as np

    notes = []
    for domain, cfgs in (("source", scenario.source), ("target", scenario.target)):
        undefined = {k for m in results.values() for k, v in m[domain].items() if k.startswith("rmse") and _undefined(v)}
        if not undefined:
            continue
        mask = np.concatenate([dataset.get(c, split).mask for c in cfgs])
        if not mask.any():
            notes.append(f"{domain}: no labelled state in the {split} split ({'+'.join(cfgs)}), RMSE not defined")
            continue
        for group, idx in dataset.state_groups.items():
            if not mask[:, list(idx)].any():
                notes.append(f"{domain}: no labelled {group} state in the {split} split ({'+'.join(cfgs)}), its RMSE not defined")
    return notes


def _samples_and_seconds(n: int, interval: float | None) -> str:
    return f"{n} sample{'s' if n != 1 else ''}" + (f" = {n * interval:.3g} s" if interval else "")


def warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr, flush=True)


def check_run_folder(out: Path, labels, resume: bool, overwrite: bool) -> None:
    """Before anything is read or trained: --out must be a folder; --resume needs a checkpoint there;
    a fresh start into a folder that holds a run needs --overwrite (whose run files are then removed)."""
    if out.exists() and not out.is_dir():
        raise RefusedError(f"--out {out}: is a file, not a folder; give a folder for the run")
    if resume and overwrite:
        raise RefusedError("--resume and --overwrite contradict each other: choose one")
    if resume:
        cks = [out / label / "checkpoint.pt" for label in labels]
        if not any(c.is_file() for c in cks):
            raise RefusedError(f"--resume: {out} holds no checkpoint ({', '.join(str(c.relative_to(out)) for c in cks)} missing); "
                               "start without --resume")
        return
    found = fingerprint.run_files(out)
    if found and not overwrite:
        shown = ", ".join(str(f.relative_to(out)) for f in found[:3]) + (" ..." if len(found) > 3 else "")
        raise RefusedError(f"--out {out} holds a run ({shown}): pass --resume to continue it, --overwrite to replace it, "
                           "or choose another --out")
    for f in found + ([out / "config.json"] if (out / "config.json").is_file() else []):
        f.unlink()


def run(args) -> dict:
    from .data.scaling import describe_scaling
    from .data.timing import dataset_interval
    from .evaluate import outside_ranges, range_warnings
    from .estimator import Estimator
    from .pipeline import check_resumable, prepare
    from .train import planned_epochs, source_batches

    device = resolve_device(args.device)
    preset = get_preset(args.preset)
    train_over = {"scaling": args.scaling}
    if args.epochs is not None:  # exactly that many epochs, however few steps they are
        train_over.update(epochs=args.epochs, min_source_batches=0)
    if args.adv_weight is not None:
        train_over["adv_weight"] = args.adv_weight
    if args.posterior_label_weight is not None:
        train_over["posterior_label_weight"] = args.posterior_label_weight
    if args.label_scale is not None:
        train_over["label_scale"] = args.label_scale
    if args.lr_schedule is not None:
        train_over["lr_schedule"] = args.lr_schedule
    if args.val_share is not None:
        train_over["val_share"] = args.val_share
    if args.patience is not None:
        if args.val_share is None:
            raise DataError("--patience needs --val-share: early stopping uses held-out source windows")
        train_over["patience"] = args.patience
    if args.target_labels:
        train_over.update(target_label_s=args.target_labels, label_select=args.label_select)
        if args.label_segment is not None:
            train_over["label_segment_s"] = args.label_segment
        if args.labelled_share:
            train_over["labelled_share"] = args.labelled_share
        if args.labels_after_pretraining:
            train_over["pretrain_labels"] = False
    elif args.labelled_share:
        raise DataError("--labelled-share needs --target-labels: without labelled target seconds there is nothing to share")
    elif args.labels_after_pretraining:
        raise DataError("--labels-after-pretraining needs --target-labels: without labelled target seconds there is nothing to adapt on")
    if args.labels_after_pretraining and "dsvb+-ft" not in args.method:
        raise DataError("--labels-after-pretraining changes dsvb+-ft only (its first stage): add --method dsvb+-ft")
    model_over = {"decoder_memory": False} if args.decoder_without_memory else {}
    scenario = scenario_from(args)
    # The user's settings beat a method's own (dsvb+ --posterior-label-weight 3 trains alpha 3).
    estimators = [Estimator(fit_label(choice, args.rnn), preset=preset, seed=args.seed, device=device, train=dict(train_over))
                  for choice in dict.fromkeys(args.method)]
    labels = [e.label_for(with_overrides(preset, train=train_over)) for e in estimators]
    if len(set(labels)) < len(labels):
        raise RefusedError(f"--method {' '.join(args.method)} names one model twice ({', '.join(labels)}): give each once")
    out = args.out or Path("runs") / f"{scenario.name}-{preset.name}-seed{args.seed}"
    check_run_folder(out, labels, args.resume, getattr(args, "overwrite", False))
    t0 = time.perf_counter()
    progress = not args.no_progress
    dataset, data_path = load_data(args, preset.data, progress=progress)
    scenario.validate(dataset)
    train_over.update(window_overrides(args, dataset, scenario.configurations))
    preset = with_overrides(preset, train=train_over, model=model_over)
    for line in sampling_warnings(dataset, scenario.configurations):
        warn(line)
    mapping_dict = dataset.meta.get("column_mapping")
    prep = prepare(dataset, scenario, preset)
    fp = fingerprint.make(dataset, scenario, preset, labels, args.rnn, args.seed)
    if args.resume:
        trained = fingerprint.read(out)
        if trained is None:
            warn(f"{out} records no {fingerprint.FILE} (a run of an older version): resuming on the checkpoints' own data check only")
        else:
            diffs = fingerprint.differences(trained, fp)
            if diffs:
                raise RefusedError(f"--resume: {out} was trained on other data or settings: {'; '.join(diffs)}; "
                                   "start without --resume in another --out")
    if args.resume:
        for est, label in zip(estimators, labels):
            check_resumable(prep, est.trainer, est.rnn, out / label)
    fingerprint.write(out, fp)
    scaling = describe_scaling(preset.train.scaling, scenario)
    t = preset.train
    try:
        interval = dataset_interval(dataset, scenario.configurations)
    except DataError:
        interval = None
    print(
        f"data: {data_path} ({len(dataset.configurations)} configurations); scenario {scenario.name}: "
        f"source {'+'.join(scenario.source)} -> target {'+'.join(scenario.target)}; preset {preset.name}; seed {args.seed}",
        flush=True,
    )
    print(f"scaling: {scaling}", flush=True)
    if device.type != "cpu":
        print(f"device: {device} (the fused CPU loops give way to the plain autograd recursions there)", flush=True)
    print(
        f"training windows: {prep.windows.n_source} source, {prep.windows.n_target} target "
        f"(length {_samples_and_seconds(t.seq_len, interval)}, stride {_samples_and_seconds(t.stride, interval)}; "
        f"test windows stitched at stride {_samples_and_seconds(t.eval_stride, interval)})",
        flush=True,
    )
    n_source = prep.windows.n_source
    if planned_epochs(t, n_source) > t.epochs:
        print(f"budget: {planned_epochs(t, n_source)} epochs, not {t.epochs}: {n_source} source windows "
              f"make {source_batches(t, n_source)} batches of {t.batch_size} per epoch, and the preset trains at least "
              f"{t.min_source_batches} (--epochs N for exactly N epochs)", flush=True)
    if t.target_label_s:
        when = ""
        if t.label_select in ACTIVE_LABEL_SELECTIONS:
            when = " (chosen after half the epochs)" if t.pretrain_labels else " (chosen after the zero-shot first stage of dsvb+-ft)"
        print(f"target labels: {t.target_label_s:g} s of each target configuration's Train split, "
              f"{t.label_select}{when}; the rest unlabelled", flush=True)
    ranges = outside_ranges(dataset, scenario, prep.scalers)
    for line in range_warnings(ranges, clip=prep.scalers.x.clip):
        warn(line)
    results, summary = {}, {}
    for model, label in zip(estimators, labels):
        mdir = out / label
        model.fit_prepared(prep, out_dir=mdir, resume=args.resume, progress=progress)
        # Where the data came from, so that `python -m dsvb_pyro.ppc --checkpoint DIR` finds them again.
        model.meta.update(data=str(data_path), columns=mapping_dict)
        metrics = model.evaluate()
        model.save(mdir)
        write_json(mdir / "metrics.json", metrics)
        results[model.label] = metrics
        summary[model.label] = {"dir": str(mdir), **model.meta}
    notes = metric_notes(results, dataset, scenario)
    config = {
        "version": __version__,
        "preset": to_dict(preset),
        "scenario": dataclasses.asdict(scenario),
        "seed": args.seed,
        "methods": labels,
        "rnn": args.rnn,
        "data": str(data_path),
        "data_hash": fp["data_hash"],
        "data_meta": dataset.meta,
        "command": " ".join(["python -m dsvb_pyro.fit", *sys.argv[1:]]),
    }
    write_json(out / "config.json", config)
    write_json(out / "metrics.json", {"results": results, "runs": summary, "scaling": scaling, "outside_scaler_range": ranges,
                                      "notes": notes})
    print()
    print(f"RMSE on the Test split, in physical units per state group; scaled columns: {scaling}")
    print(_table(results, dataset.state_groups))
    for note in notes:
        print(f"note: {note}")
    print()
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    print(f"models: {', '.join(s['dir'] + '/model.pt' for s in summary.values())}")
    print(f"resolved config: {out / 'config.json'}")
    print(f"metrics: {out / 'metrics.json'}")
    return results


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body() -> None:
        run(args)

    return guarded(body,
                   interrupted="interrupted: the last finished epoch is in the checkpoint; rerun with --resume to continue")


if __name__ == "__main__":
    sys.exit(main())
