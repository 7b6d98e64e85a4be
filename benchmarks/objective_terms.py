"""Which terms of DSVB's objective pull on a trained model's posterior filter, on its own training windows.

    python benchmarks/objective_terms.py --model runs/NAME/dsvb+-gru --data T --columns T.toml \
        --source a b --target c [--set NAME=VALUE ...] [--windows 256] [--threads 1]

The data options are those the model was trained with (the same windows, scaled by the model's
scalers). For the source windows (labelled) and the target windows it prints, along one posterior path
(seed 0):

- the RMSE of the encoder mean and of the prior mean against the labels (scaled units), and the median
  encoder and prior std: the estimate the test-time rule reads, and the one the KL term pulls it toward;
- for each term of the objective (the decoder's likelihood, the KL, the prior's label term, DSVB+'s
  alpha term), the norm of its gradient in the encoder, in the measurement encoding phi_y and in the
  memory. At a trained model the terms' gradients cancel; their sizes say which terms hold the filter
  where it is against the labels' pull.

The recursion runs on the plain autograd loop (``DSVB_BACKEND=plain``), whose graph the gradients of
single terms need.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ["DSVB_BACKEND"] = "plain"  # before the package reads it

import torch  # noqa: E402
from torch.distributions import Normal  # noqa: E402
from torch.distributions.kl import kl_divergence  # noqa: E402

from dsvb_pyro.evaluation.point import rmse  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from time_to_model import parser, prepare_run, with_defaults  # noqa: E402

PARTS = ("encoder", "phi_y", "memory")


def term_pulls(net, y, x, mask) -> tuple[dict, dict]:
    """(summary of the means and stds, {term: {part: gradient norm}}) along one posterior path of `net`."""
    vr = net.vrnn
    torch.manual_seed(0)
    loc, sd, path, h = vr.filter(y, sample=True)
    p_loc, p_sd = vr.prior_along(h)
    y_loc, y_sd = vr.likelihood_along(path, h)
    terms = {
        "decoder": -Normal(y_loc, y_sd).log_prob(y).sum(),
        "kl": kl_divergence(Normal(loc, sd), Normal(p_loc, p_sd)).sum(),
    }
    if mask.any():
        terms["prior label"] = -torch.where(mask, Normal(p_loc, p_sd).log_prob(x), 0.0).sum()
        if net.posterior_label_weight > 0:
            terms["alpha"] = net.posterior_label_weight * torch.where(mask, (loc - x) ** 2, 0.0).sum()
    pulls = {}
    for name, term in terms.items():
        pulls[name] = {}
        for part in PARTS:
            params = list(getattr(vr, part).parameters())
            grads = torch.autograd.grad(term, params, retain_graph=True, allow_unused=True)
            pulls[name][part] = sum(float((g**2).sum()) for g in grads if g is not None) ** 0.5
    summary = {
        "rmse_encoder": rmse(loc.detach(), x, mask),
        "rmse_prior": rmse(p_loc.detach(), x, mask),
        "sd_encoder": float(sd.detach().median()),
        "sd_prior": float(p_sd.detach().median()),
    }
    return summary, pulls


def main(argv=None) -> None:
    p = parser(__doc__.split("\n")[0])
    p.add_argument("--model", type=Path, required=True, help="a trained DSVB's folder or model file")
    p.add_argument("--windows", type=int, default=256, help="windows of each domain (the first ones)")
    a = with_defaults(p.parse_args(argv))
    torch.set_num_threads(a.threads or 1)
    from dsvb_pyro.estimator import Estimator

    est = Estimator.load(a.model)
    if not est.has_posterior:
        raise SystemExit(f"{a.model}: {est.label} has no posterior filter")
    net = est.net.requires_grad_(True)
    prep, where = prepare_run(a)
    w = prep.windows
    print(f"model: {a.model} ({est.label}); data: {where}", flush=True)
    for domain, name in ((1, "source"), (0, "target")):
        pick = torch.as_tensor(w.domain == domain)
        y, x, mask = (torch.as_tensor(v)[pick][: a.windows] for v in (w.y, w.x, w.mask))
        if not len(y):
            continue
        summary, pulls = term_pulls(net, y, x, mask)
        labelled = (
            f"rmse (scaled) encoder mean {summary['rmse_encoder']:.4f}, prior mean {summary['rmse_prior']:.4f}; "
            if mask.any()
            else ""
        )
        print(
            f"{name} ({len(y)} windows): {labelled}median std encoder {summary['sd_encoder']:.4f}, "
            f"prior {summary['sd_prior']:.4f}",
            flush=True,
        )
        for term, parts in pulls.items():
            print(f"  {term:>11}: " + ", ".join(f"{part} {v:.3g}" for part, v in parts.items()), flush=True)


if __name__ == "__main__":
    sys.exit(main())
