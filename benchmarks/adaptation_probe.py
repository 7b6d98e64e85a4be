"""Which part of adapting a trained DSVB on the target helps: a probe on a saved model.

    OMP_NUM_THREADS=1 python benchmarks/adaptation_probe.py RUN_DIR --data DATA --variant all|labelled|elbo|encoder \
        [--epochs 10] [--lr 1e-4]

RUN_DIR is a finished DSVB run (a `model.pt` of `fit` or the grid); its preset's target label
budget and selection give the labelled seconds again. The model trains on for `--epochs` on
target training windows with a fresh Adam at `--lr`, the adversarial term and the
discriminator off (one domain), through the package's own training loop:

* ``all``: every target window, labelled seconds with their labels (what `dsvb+-gru-ft` does,
  there with the optimiser state of the first stage kept);
* ``labelled``: only the target windows that hold labelled seconds (DSVB's `gru-ft`);
* ``elbo``: every target window, the labels withheld (the ELBO alone, as zero-shot);
* ``encoder``: every target window with its labels, only the encoder's weights trained.

Prints the target and source RMSE per state group in physical units before and after. For the development data only:
it chooses between ways of adapting.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from dsvb_pyro.data.io import load_dataset
from dsvb_pyro.data.labelling import with_target_labels
from dsvb_pyro.data.windows import build_windows
from dsvb_pyro.estimator import Estimator
from dsvb_pyro.training.loop import fit

VARIANTS = ("all", "labelled", "elbo", "encoder")


def target_windows(model: Estimator, data, variant: str):
    t = model.preset.train
    labelled = t.target_label_s > 0 and variant != "elbo"
    ds = (
        with_target_labels(data, model.scenario, t.target_label_s, t.label_select, t.label_segment_s)
        if labelled
        else data
    )
    w = build_windows(
        ds,
        model.scenario,
        model.scalers,
        split="Train",
        length=t.seq_len,
        stride=t.stride,
        domains=("target",),
        label_target=labelled,
    )
    return w.subset(np.flatnonzero(w.mask.any(axis=(1, 2)))) if variant == "labelled" else w


def errors(model: Estimator, data) -> dict:
    m = model.evaluate(data)
    return {d: [round(m[d]["rmse_force_phys"], 4), round(m[d]["rmse_markers_phys"], 4)] for d in ("source", "target")}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path)
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--variant", choices=VARIANTS, default="all")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--lr", type=float, default=1e-4)
    args = p.parse_args(argv)
    data = load_dataset(args.data)
    model = Estimator.load(args.run)
    if not model.has_posterior:
        raise SystemExit(f"{args.run}: a {model.label} model; the probe adapts a DSVB model")
    method, vrnn = model.plan, model.net.vrnn
    trained = list(vrnn.encoder.parameters()) if args.variant == "encoder" else list(vrnn.parameters())
    for q in vrnn.parameters():
        q.requires_grad_(False)
    for q in trained:
        q.requires_grad_(True)
    method.opt = torch.optim.Adam(trained, lr=args.lr)
    method.adversarial = False
    windows = target_windows(model, data, args.variant)
    if not len(windows):
        raise SystemExit(
            f"{args.run}: no target window holds a label ({model.label} was trained zero-shot); "
            "the labelled variant needs a run given target labels"
        )
    result = {
        "run": str(args.run),
        "variant": args.variant,
        "epochs": args.epochs,
        "lr": args.lr,
        "windows": len(windows),
        "before": errors(model, data),
    }
    print(f"{args.variant}: {len(windows)} target windows; before {result['before']}", flush=True)
    fit(
        method,
        windows,
        model.preset.train.replace(epochs=args.epochs, patience=0, labelled_share=0.0),
        seed=0,
        progress=False,
    )
    result["after"] = errors(model, data)
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
