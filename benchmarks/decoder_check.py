"""What a trained DSVB's measurement model p(y_n | x_n, h_n) says about the states (docs/results.md).

For each saved DSVB run, on the Test windows of each domain, print the mean
log-likelihood per step of the measurements under the decoder for four state
paths, all with the memory h_n of the posterior-mean path:

* ``posterior``: the posterior-mean path itself (what training optimises);
* ``truth``: the true states (labels; on the target these are never seen in training);
* ``shuffled``: the posterior path of another window (does the decoder use x at all?);
* ``constant``: every state at the middle of its scaled source range.

If ``shuffled`` is close to ``posterior``, the decoder explains y from h_n and
ignores x (the measurements then tell the encoder nothing about the state). If
``truth`` is well below ``posterior`` on the target, the sensor model learned on
the source does not hold for the target's true states, and the measurement
likelihood pulls the target posterior away from them.

It also prints the scaled RMSE (on these windows, not stitched) of the encoder
mean (the paper's test-time rule) and of the label-supervised prior mean
p(x_n | h_n) along the same path, for all states and the force states.

    python benchmarks/decoder_check.py RUN [RUN ...] [--data data/psf_sim]

RUN: a run folder with model.pt (e.g. runs/experiment/fast/1/dsvb-gru/seed0).
"""

from __future__ import annotations

import argparse

import torch

from dsvb_pyro.data.io import load_dataset
from dsvb_pyro.data.windows import build_windows
from dsvb_pyro.estimator import Estimator
from dsvb_pyro.evaluation.point import rmse


def loglik_per_step(vrnn, y: torch.Tensor, x: torch.Tensor, h: torch.Tensor) -> float:
    loc, scale = vrnn.likelihood_along(x, h)
    return torch.distributions.Normal(loc, scale).log_prob(y).sum(-1).mean().item()


def check(run: str, data: str, stride: int = 50) -> list[dict]:
    model = Estimator.load(run)
    if not model.has_posterior:
        raise SystemExit(f"error: {run} holds a {model.label!r} model; this check needs a DSVB run")
    dataset = load_dataset(data)
    vrnn = model.net.vrnn
    seq_len = model.preset.train.seq_len
    xs = model.scalers.x
    mid = xs.transform(((xs.data_min_ + xs.data_max_) / 2)[None])[0]  # 0.5 under min-max, near 0 when standardised
    force = list(model.state_groups.get("force", ())) or slice(None)  # indices of the force states
    rows = []
    for domain in ("source", "target"):
        w = build_windows(
            dataset,
            model.scenario,
            model.scalers,
            split="Test",
            length=seq_len,
            stride=stride,
            domains=(domain,),
            label_target=True,
        )
        y, truth = torch.as_tensor(w.y), torch.as_tensor(w.x)
        with torch.no_grad():
            loc, _, _, h = vrnn.filter(y, sample=False)
            other = loc[torch.randperm(len(y), generator=torch.Generator().manual_seed(0))]
            paths = {
                "posterior": loc,
                "truth": truth,
                "shuffled": other,
                "constant": torch.as_tensor(mid, dtype=loc.dtype).expand_as(loc),
            }
            loglik = {k: loglik_per_step(vrnn, y, x, h) for k, x in paths.items()}
            enc_loc, prior_loc = loc.numpy(), vrnn.prior(h)[0].numpy()
        rows.append(
            {
                "domain": domain,
                "windows": len(y),
                **loglik,
                "rmse_encoder": rmse(enc_loc, w.x),
                "rmse_prior": rmse(prior_loc, w.x),
                "rmse_force_encoder": rmse(enc_loc[..., force], w.x[..., force]),
                "rmse_force_prior": rmse(prior_loc[..., force], w.x[..., force]),
            }
        )
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="DSVB run folders (with model.pt)")
    p.add_argument("--data", default="data/psf_sim", help="data set the runs were trained on (default data/psf_sim)")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    print("mean log p(y_n | x_n, h_n) per step on Test windows (stride 50), x from:")
    print(
        f"{'run':60s} {'domain':7s} {'posterior':>9s} {'truth':>9s} {'shuffled':>9s} {'constant':>9s}"
        f" | RMSE enc / prior: {'all':>15s} {'force':>15s}"
    )
    for run in args.runs:
        for r in check(run, args.data):
            print(
                f"{run:60s} {r['domain']:7s} {r['posterior']:9.3f} {r['truth']:9.3f} {r['shuffled']:9.3f} "
                f"{r['constant']:9.3f}"
                f" | {'':17s} {r['rmse_encoder']:.4f} / {r['rmse_prior']:.4f} {r['rmse_force_encoder']:.4f} / "
                f"{r['rmse_force_prior']:.4f}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
