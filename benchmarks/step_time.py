"""Time one DSVB training step at the paper's sizes: the training step against the same math in plain torch.

    python benchmarks/step_time.py [--batch 128] [--seq 100] [--repeats 20] [--threads N] [--rnn gru] [--device cpu]
        [--profile N]

Every step does: loss (one particle), backward, global-norm clipping at 5, Adam.

* reference: `models.dsvb.reference_loss`, the objective written in plain torch over the same recursion;
* pyro: the SVI step, `TraceMeanField_ELBO.differentiable_loss(model, guide)`, with Pyro's stock ELBO and
  its per-site validation on (training runs `models.elbo.MeanFieldELBO` without it);
* whole: `training.dsvb_plan.DSVBPlan.train_step`, the SVI step plus the discriminator step as training runs them.

The steps alternate in one process so that machine noise hits them alike; medians are printed, then
the load average. The last line is `ratio whole-step/eager-reference: X.XX`.

With `--profile N`, N more whole steps run under torch's profiler after the timed ones, and a table says
where their wall time went: the calling thread's outermost calls (each autograd node's backward, the
optimiser, ...) in ms per step, summed by name, and the time between them (Python, Pyro). The profiler
slows every call: its per-step total is above the median printed before it.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import platform
import statistics
import time

import torch
from pyro.infer import TraceMeanField_ELBO
from torch.profiler import ProfilerActivity, profile, record_function

from dsvb_pyro.config import ModelConfig, TrainConfig
from dsvb_pyro.data.schema import DataError
from dsvb_pyro.models.dsvb import DSVB, reference_loss
from dsvb_pyro.training.device import device_arg, resolve_device
from dsvb_pyro.training.dsvb_plan import DSVBPlan


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--seq", type=int, default=100)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    p.add_argument("--rnn", default="gru")
    p.add_argument("--device", type=device_arg, default="cpu", help="cpu (default), cuda, cuda:N or auto")
    p.add_argument(
        "--profile",
        type=int,
        default=0,
        metavar="N",
        help="also profile N whole steps and print where their wall time went (default 0: no profile)",
    )
    a = p.parse_args()
    if a.profile < 0:
        p.error(f"--profile must be >= 0, got {a.profile}")
    if a.threads:
        torch.set_num_threads(a.threads)
    try:
        device = resolve_device(a.device)
    except DataError as e:  # e.g. --device cuda where torch sees no GPU: one line, not a traceback
        p.error(str(e))
    load_before = os.getloadavg()
    torch.manual_seed(0)
    cfg = ModelConfig(rnn=a.rnn)
    net = DSVB(2, 22, cfg, adv_weight=1.0).to(device)
    opt = torch.optim.Adam(net.vrnn.parameters(), lr=1e-3)
    elbo = TraceMeanField_ELBO()
    torch.manual_seed(0)
    method = DSVBPlan(2, 22, cfg, TrainConfig(), device=device)
    B, T = a.batch, a.seq
    y = torch.rand(B, T, 2, device=device)
    labels = torch.rand(B, T, 22, device=device)
    mask = torch.ones(B, T, 22, dtype=torch.bool, device=device)
    mask[B // 2 :] = False  # half the batch is target: unlabelled
    domain = (torch.arange(B, device=device) < B // 2).float()
    scale = 1.0 / (B * T)
    batch = {"y": y, "x": labels, "mask": mask, "domain": domain}

    def sync():  # CUDA runs asynchronously: a step is done when the device is
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    def step(loss_fn):
        t0 = time.perf_counter()
        loss = loss_fn()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.vrnn.parameters(), 5.0)
        opt.step()
        sync()
        return time.perf_counter() - t0

    def whole():
        t0 = time.perf_counter()
        method.train_step(batch)
        sync()
        return time.perf_counter() - t0

    steps = {
        "reference": lambda: step(lambda: reference_loss(net, y, labels, mask, domain, scale=scale)),
        "pyro": lambda: step(
            lambda: elbo.differentiable_loss(net.model, net.guide, y, labels, mask, domain, scale=scale)
        ),
        "whole": whole,
    }
    for _ in range(3):  # warm-up
        for f in steps.values():
            f()
    times = {k: [] for k in steps}
    for _ in range(a.repeats):
        for k, f in steps.items():
            times[k].append(f())
    med = {k: statistics.median(v) for k, v in times.items()}
    gpu = f", {torch.cuda.get_device_name(device)}" if device.type == "cuda" else ""
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores{gpu}, torch "
        f"{torch.__version__}, "
        f"device {device}, threads {torch.get_num_threads()}"
    )
    print(f"batch {B}, sequence {T}, rnn {a.rnn}, paper sizes; {a.repeats} alternating repeats")
    names = {
        "reference": "eager reference step (reference_loss)",
        "pyro": "SVI step (model, guide)",
        "whole": "whole DSVB step (SVI + discriminator)",
    }
    for k in steps:
        q = sorted(times[k])
        print(f"{names[k]:>38}: median {med[k]:.3f} s (min {q[0]:.3f}, max {q[-1]:.3f})")
    # Paper preset on the default data (2 source configurations x 15000 samples, windows of 100,
    # stride 1, half of each batch of 128 from the target): ceil(2 * 14901 / 64) steps per epoch.
    n_steps = -(-2 * (15000 - T + 1) // (B // 2))
    print(
        f"paper preset: {n_steps} steps per epoch -> about {n_steps * med['whole'] / 60:.1f} min per epoch, "
        f"{50 * n_steps * med['whole'] / 3600:.1f} h for 50 epochs"
    )
    print(f"ratio pyro/reference: {med['pyro'] / med['reference']:.2f}")
    if a.profile:
        print_profile(whole, a.profile)
    print(
        "load average (1, 5, 15 min): before {:.2f} {:.2f} {:.2f}, after {:.2f} {:.2f} {:.2f}".format(
            *load_before, *os.getloadavg()
        )
    )
    print(f"ratio whole-step/eager-reference: {med['whole'] / med['reference']:.2f}")


_MARK = "step_time: one step"
_PREFIX = "autograd::engine::evaluate_function: "


def print_profile(step, n: int, rows: int = 15) -> None:
    """Profile `n` calls of `step` and print the calling thread's outermost calls in ms per step, summed by name."""
    import tempfile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        t0 = time.perf_counter()
        for _ in range(n):
            with record_function(_MARK):
                step()
        wall = (time.perf_counter() - t0) / n * 1e3
    with tempfile.TemporaryDirectory() as tmp:  # the chrome trace keeps each call's thread and start time
        path = os.path.join(tmp, "trace.json")
        prof.export_chrome_trace(path)
        with open(path) as f:
            events = [e for e in json.load(f)["traceEvents"] if e.get("ph") == "X"]
    caller = next(e["tid"] for e in events if e["name"] == _MARK)  # the thread that ran the steps
    mine = sorted((e for e in events if e["tid"] == caller and e["name"] != _MARK), key=lambda e: (e["ts"], -e["dur"]))
    per_name, reach = collections.defaultdict(float), -1.0
    for e in mine:  # outermost: not inside the call before it
        if e["ts"] >= reach:
            name = e["name"].removeprefix(_PREFIX)
            per_name[name] += e["dur"] / n / 1e3
            reach = e["ts"] + e["dur"]
    print(
        f"profile of {n} whole steps: {wall:.1f} ms per step under the profiler; outermost calls of the calling thread:"
    )
    ranked = sorted(per_name.items(), key=lambda kv: -kv[1])
    for name, ms in ranked[:rows]:
        print(f"  {ms:7.1f} ms  {name}")
    if len(ranked) > rows:
        print(f"  {sum(ms for _, ms in ranked[rows:]):7.1f} ms  {len(ranked) - rows} other calls")
    print(f"  {wall - sum(per_name.values()):7.1f} ms  between calls (Python, Pyro)")


if __name__ == "__main__":
    main()
