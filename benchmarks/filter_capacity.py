"""How closely DSVB's posterior filter, trained as a regressor on the source labels, fits them, against the GRU.

    python benchmarks/filter_capacity.py --data T --columns T.toml --source a b --target c \
        [--variant y_encoding=128] [--variant y_encoding=128,x_encoding=8] [--steps 600] [--threads 1]

The same loop trains each network on the prepared source windows: Adam at 1e-3, batches of 128 windows
drawn with one seed, the gradient-norm clip of 5, the squared error on the labelled states, `--steps`
steps (600: the GRU's budget in `fast`). The GRU is the baseline (``RecurrentRegressor``); the filter is
``VRNN.filter`` along its mean path (the test-time rule), as the model's settings give it, then once per
`--variant` with those model settings changed. Each prints its RMSE on the training windows (scaled
units) and on the source and target Test splits (physical units of the first state group, as `fit`
scores): a network that cannot fit the labels it is trained on cannot fit the source, whatever the
objective around it. No ELBO, no adversary: the filter's capacity alone.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from time_to_model import first_group_rmse, parser, prepare_run, with_defaults  # noqa: E402


def fit_rmse(net, predict, y, x, mask, steps: int, seed: int) -> tuple[float, float]:
    """(RMSE on the training windows after `steps` Adam steps, seconds)."""
    torch.manual_seed(seed)
    for m in net.modules():
        if hasattr(m, "reset_parameters"):
            m.reset_parameters()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        idx = torch.randint(len(y), (128,), generator=g)
        loss = (((predict(y[idx]) - x[idx]) ** 2) * mask[idx]).sum() / mask[idx].sum()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
    with torch.no_grad():
        sq = sum(
            (((predict(y[i : i + 256]) - x[i : i + 256]) ** 2) * mask[i : i + 256]).sum() for i in range(0, len(y), 256)
        )
    return float((sq / mask.sum()).sqrt()), time.perf_counter() - t0


def test_rmse(predict, prep) -> tuple[float, float, str]:
    """(source, target) RMSE on the Test split in the first state group's physical units, as `fit` scores."""
    from dsvb_pyro.evaluation.point import evaluate

    t = prep.preset.train
    with torch.no_grad():
        m = evaluate(predict, prep.dataset, prep.scenario, prep.scalers, t.seq_len, t.eval_stride)
    return first_group_rmse(m, prep)


def main(argv=None) -> None:
    p = parser(__doc__.split("\n")[0])
    p.add_argument("--variant", action="append", default=[], metavar="NAME=VALUE[,...]")
    p.add_argument("--steps", type=int, default=600)
    a = with_defaults(p.parse_args(argv))
    torch.set_num_threads(a.threads or 1)
    from dsvb_pyro.config import parse_settings, split_settings
    from dsvb_pyro.models.baselines import RecurrentRegressor
    from dsvb_pyro.models.vrnn import VRNN

    prep, where = prepare_run(a)
    w = prep.windows
    src = torch.as_tensor(w.domain == 1)
    y, x = torch.as_tensor(w.y)[src], torch.as_tensor(w.x)[src]
    mask = torch.as_tensor(w.mask)[src].float()
    cfg = prep.preset.model
    print(f"data: {where}; {len(y)} source windows; {a.steps} steps, seed {a.seed}", flush=True)
    gru = RecurrentRegressor(y.shape[-1], x.shape[-1], cfg)
    rmse, wall = fit_rmse(gru, gru, y, x, mask, a.steps, a.seed)
    gru.eval()
    src_t, tgt_t, unit = test_rmse(gru, prep)
    print(
        f"gru: training rmse (scaled) {rmse:.4f} ({wall:.0f} s); "
        f"Test rmse source {src_t:.4f} {unit}, target {tgt_t:.4f} {unit}",
        flush=True,
    )
    for spec in ["", *a.variant]:
        items = [item for item in spec.split(",") if item.strip()]
        over = split_settings(parse_settings(items))["model"]
        vrnn = VRNN(y.shape[-1], x.shape[-1], dataclasses.replace(cfg, **over))
        mean_path = lambda b, v=vrnn: v.filter(b, sample=False)[0]  # noqa: E731
        rmse_v, wall = fit_rmse(vrnn, mean_path, y, x, mask, a.steps, a.seed)
        src_v, tgt_v, _ = test_rmse(mean_path, prep)
        print(
            f"filter {spec or 'as configured'}: training rmse (scaled) {rmse_v:.4f} ({wall:.0f} s); "
            f"ratio filter/gru {rmse_v / rmse:.2f}; "
            f"Test rmse source {src_v:.4f} {unit} ({src_v / src_t:.2f}x the gru's), "
            f"target {tgt_v:.4f} {unit} ({tgt_v / tgt_t:.2f}x)",
            flush=True,
        )


if __name__ == "__main__":
    sys.exit(main())
