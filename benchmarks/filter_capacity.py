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

Five keys of a `--variant` change the training or the recursion, not the model's settings:
`feedback_noise=S` trains along a path whose fed-back state is the mean plus Gaussian noise of std S
(scaled units), `weight_decay=W` steps with AdamW, and three diagnostics that are not DSVB:
`feedback=none` holds phi_x's weights at 0 (the memory reads no state), `memory=current` has the memory
read y_n in place of y_{n-1}, as the GRU does, `direct=none` holds the encoder's weights on phi_y(y_n) at
0 (the state read from the memory h_n alone, as the GRU's head reads its state). `encoding=linear` is the
model setting `linear_y_encoding=true` (no ReLU between the measurements and the memory, as in the GRU).
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from time_to_model import first_group_rmse, parser, prepare_run, with_defaults  # noqa: E402


def fit_rmse(
    net, predict, y, x, mask, steps: int, seed: int, train_predict=None, weight_decay: float = 0.0, after_step=None
) -> tuple[float, float]:
    """(RMSE on the training windows after `steps` Adam steps, seconds).

    `train_predict` (default `predict`) is the path trained on; `weight_decay` makes the step AdamW's;
    `after_step(net)` runs after the initialisation and after every step (a constraint on the weights)."""
    torch.manual_seed(seed)
    for m in net.modules():
        if hasattr(m, "reset_parameters"):
            m.reset_parameters()
    train_predict = train_predict or predict
    after_step = after_step or (lambda _net: None)
    after_step(net)
    opt = (
        torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=weight_decay)
        if weight_decay
        else torch.optim.Adam(net.parameters(), lr=1e-3)
    )
    g = torch.Generator().manual_seed(seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        idx = torch.randint(len(y), (128,), generator=g)
        loss = (((train_predict(y[idx]) - x[idx]) ** 2) * mask[idx]).sum() / mask[idx].sum()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
        after_step(net)
    with torch.no_grad():
        sq = sum(
            (((predict(y[i : i + 256]) - x[i : i + 256]) ** 2) * mask[i : i + 256]).sum() for i in range(0, len(y), 256)
        )
    return float((sq / mask.sum()).sqrt()), time.perf_counter() - t0


def plain_path(vrnn, y: torch.Tensor, noise: float, generator: torch.Generator, memory_current: bool) -> torch.Tensor:
    """The filter's means along the plain recursion, with two departures for the screen: the fed-back state
    is the mean plus fixed Gaussian noise of std `noise` (scaled units), and with `memory_current` the
    memory reads phi_y(y_n) in place of phi_y(y_{n-1}) (eq. (8) changed: a diagnostic, not DSVB)."""
    B, T, _ = y.shape
    ey = vrnn.phi_y(y).unbind(1)
    ey_prev = ey if memory_current else vrnn.phi_y(vrnn.shift(y)).unbind(1)
    state = vrnn.memory.initial_state(B, y)
    ex_prev = vrnn.phi_x(y.new_zeros(B, vrnn.n_x))
    locs = []
    for n in range(T):
        state, _, loc, _, _ = vrnn.step(state, ey_prev[n], ex_prev, ey[n], None)
        fed = loc + noise * torch.randn(loc.shape, generator=generator) if noise else loc
        ex_prev = vrnn.phi_x(fed)
        locs.append(loc)
    return torch.stack(locs, dim=1)


def no_feedback(vrnn) -> None:
    """phi_x's first weights held at 0: the memory reads no state, only the measurements (a diagnostic)."""
    with torch.no_grad():
        vrnn.phi_x[0].weight.zero_()


def no_direct_path(vrnn) -> None:
    """The encoder's first weights on phi_y(y_n) held at 0 (its input is [phi_y(y_n), h_n]): the state is read
    from the memory alone (a diagnostic)."""
    with torch.no_grad():
        vrnn.encoder.body[0].weight[:, : vrnn.cfg.y_encoding[-1]].zero_()


def constraints(bench: dict[str, str]):
    """The weight constraints a variant's screen keys ask for, as one `after_step(net)` (None: none)."""
    steps = [f for key, f in (("feedback", no_feedback), ("direct", no_direct_path)) if key in bench]
    return (lambda net: [f(net) for f in steps]) if steps else None


BENCH_KEYS = ("feedback_noise", "weight_decay", "feedback", "memory", "encoding", "direct")
SCREEN_VALUES = (("feedback", "none"), ("memory", "current"), ("encoding", "linear"), ("direct", "none"))


def split_variant(spec: str) -> tuple[dict[str, str], list[str]]:
    """A `--variant` as (the screen's own keys, the model settings NAME=VALUE); a bad value of a screen key
    is refused, naming it."""
    items = [item for item in spec.split(",") if item.strip()]
    bench = dict(item.split("=", 1) for item in items if item.split("=", 1)[0] in BENCH_KEYS)
    for key, allowed in SCREEN_VALUES:
        if bench.get(key, allowed) != allowed:
            raise SystemExit(f"error: --variant {spec!r}: {key}={bench[key]} (the one value is {key}={allowed})")
    settings = [item for item in items if item.split("=", 1)[0] not in BENCH_KEYS]
    return bench, settings + (["linear_y_encoding=true"] if "encoding" in bench else [])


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

    variants = [(spec, *split_variant(spec)) for spec in ["", *a.variant]]  # a bad one refused before any training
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
    for spec, bench, items in variants:
        over = split_settings(parse_settings(items))["model"]
        vrnn = VRNN(y.shape[-1], x.shape[-1], dataclasses.replace(cfg, **over))
        noise = float(bench.get("feedback_noise", 0))
        current = bench.get("memory") == "current"
        g_noise = torch.Generator().manual_seed(a.seed)
        if current:
            mean_path = functools.partial(plain_path, vrnn, noise=0.0, generator=g_noise, memory_current=True)
        else:
            mean_path = lambda b, v=vrnn: v.filter(b, sample=False)[0]  # noqa: E731
        train_path = (
            functools.partial(plain_path, vrnn, noise=noise, generator=g_noise, memory_current=current)
            if noise
            else None
        )
        rmse_v, wall = fit_rmse(
            vrnn,
            mean_path,
            y,
            x,
            mask,
            a.steps,
            a.seed,
            train_predict=train_path,
            weight_decay=float(bench.get("weight_decay", 0)),
            after_step=constraints(bench),
        )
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
