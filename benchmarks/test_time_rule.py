"""Which test-time rule reads a trained DSVB best: a probe on saved models, nothing retrained.

    python benchmarks/test_time_rule.py RUN_DIR [RUN_DIR ...] --data DATA

RUN_DIR is a finished DSVB run (a `model.pt` of `fit` or the grid). Two rules, both along the
path of encoder means fed back into the memory (the paper's recursion at test time):

* ``encoder``: the encoder mean mu^xy_n = f_enc(phi_y(y_n), h_n), the paper's rule and the package's;
* ``prior``: the prior mean mu^x_n = f_prior(h_n) at the same memory. The paper's labels supervise
  this prior (eq. (11)); the encoder gets them through the KL alone (and through alpha in DSVB+).

Prints the Test RMSE per domain and state group in physical units for each rule, and the prior
rule's ratio to the encoder rule. For the development data: it chooses a rule, it reports none.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from dsvb_pyro.data.io import load_dataset
from dsvb_pyro.estimator import Estimator
from dsvb_pyro.evaluation.point import evaluate

RULES = ("encoder", "prior")


def rule_predictor(model: Estimator, rule: str):
    """Scaled states [B, T, n_x] of scaled measurement windows under `rule`."""
    vrnn = model.net.vrnn

    @torch.no_grad()
    def predict(y: torch.Tensor) -> torch.Tensor:
        loc, _, _, h = vrnn.filter(y, sample=False)
        return loc if rule == "encoder" else vrnn.prior_along(h)[0]

    return predict


def rule_errors(model: Estimator, data) -> dict[str, dict[str, float]]:
    """{rule: {"source force": RMSE, ...}} in the state groups' physical units."""
    t = model.preset.train
    out = {}
    for rule in RULES:
        m = evaluate(rule_predictor(model, rule), data, model.scenario, model.scalers, t.seq_len, t.eval_stride)
        out[rule] = {
            f"{d} {g}": float(m[d][f"rmse_{g}_phys"]) for d in ("source", "target") for g in model.state_groups
        }
    return out


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="+")
    p.add_argument("--data", type=Path, required=True)
    args = p.parse_args(argv)
    data = load_dataset(args.data)
    results = []
    for run in args.runs:
        model = Estimator.load(run)
        if not model.has_posterior:
            raise SystemExit(f"{run}: {model.label} has no posterior; give DSVB runs")
        errs = rule_errors(model, data)
        results.append({"run": str(run), **errs})
        print(f"{run} ({model.label}, scenario {model.scenario.name})")
        for key in errs["encoder"]:
            enc, pri = errs["encoder"][key], errs["prior"][key]
            print(f"  {key:16s} encoder {enc:.4f}  prior {pri:.4f}  prior/encoder {pri / enc:.2f}")
    return results


if __name__ == "__main__":
    main()
