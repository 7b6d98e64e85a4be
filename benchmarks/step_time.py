"""Time one DSVB training step at the paper's sizes: the training path vs the same math in plain torch.

    python benchmarks/step_time.py [--batch 128] [--seq 100] [--repeats 20] [--threads N] [--rnn gru] [--device cpu]

Every step does: loss (one particle), backward, global-norm clipping at 5, Adam.

* reference: `models.dsvb.reference_loss`, the plain eager recursion (Python loop over
  time in `VRNN.filter(fused=False)`, `nn.GRU` in the discriminator);
* pyro: the SVI step, `TraceMeanField_ELBO.differentiable_loss(model, guide)`, on the
  training path (the fused recurrences unless `DSVB_FUSED=0`), with Pyro's stock ELBO and
  its per-site validation on (training runs `models.elbo.MeanFieldELBO` without it);
* whole: `train.DSVBMethod.train_step`, the SVI step plus the discriminator step as
  training runs them;
* whole, one row block (only where the compiled loops run row blocks in parallel): the
  same step with the loops run whole, each call of theirs split by torch's threads.

The steps alternate in one process so that machine noise hits them alike; medians are
printed. Before the last line: the compile time of the fused path's C++ step loops
(`models.native.native_loops`: a build on the first use on a machine, then a load
from torch's extension cache), the first whole step's extra time over the median,
and the load average. The last line is `ratio whole-step/eager-reference: X.XX`.

With `--profile N`, N more whole steps run under torch's profiler after the timed ones, and a table says
where their wall time went: the calling thread's outermost calls (the fused loops, each
autograd node's backward, the optimiser, ...) in ms per step, summed by name, and the
time between them (Python, Pyro); then where the calling thread's time went inside the fused
loops: its ATen calls' self time by kind (matrix products, copies, elementwise calls, tensor
views) and the time in no ATen call. The profiler slows every call: its per-step total is above the
median printed before it.
"""

from __future__ import annotations

import argparse
import bisect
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
from dsvb_pyro.device import device_arg, resolve_device
from dsvb_pyro.models.dsvb import DSVB, reference_loss
from dsvb_pyro.models import fused
from dsvb_pyro.models.fused import fused_enabled
from dsvb_pyro.models.native import native_loops, native_status
from dsvb_pyro.train import DSVBMethod


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--seq", type=int, default=100)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    p.add_argument("--rnn", default="gru")
    p.add_argument("--device", type=device_arg, default="cpu",
                   help="cpu (default), cuda, cuda:N or auto; on CUDA the plain recursions run (the fused loops are CPU code)")
    p.add_argument("--profile", type=int, default=0, metavar="N",
                   help="also profile N whole steps and print where their wall time went (default 0: no profile)")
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
    t0 = time.perf_counter()
    native = native_loops() if fused_enabled(device) else None  # compiles (or loads) the C++ step loops
    compile_s = time.perf_counter() - t0
    torch.manual_seed(0)
    cfg = ModelConfig(rnn=a.rnn)
    net = DSVB(2, 22, cfg, adv_weight=1.0).to(device)
    opt = torch.optim.Adam(net.vrnn.parameters(), lr=1e-3)
    elbo = TraceMeanField_ELBO()
    torch.manual_seed(0)
    method = DSVBMethod(2, 22, cfg, TrainConfig(), device=device)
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

    blocks = len(fused.row_blocks(B)) - 1 if native is not None and native_status()["parallel"] else 1

    def whole_one_block():  # the same step with the compiled loops run whole, each call split by torch
        edges, fused.row_blocks = fused.row_blocks, lambda batch: [0, batch]
        try:
            return whole()
        finally:
            fused.row_blocks = edges

    steps = {
        "reference": lambda: step(lambda: reference_loss(net, y, labels, mask, domain, scale=scale)),
        "pyro": lambda: step(lambda: elbo.differentiable_loss(net.model, net.guide, y, labels, mask, domain, scale=scale)),
        "whole": whole,
    }
    if blocks > 1:
        steps["whole_one_block"] = whole_one_block
    first = {k: f() for k, f in steps.items()}  # includes any compilation
    for _ in range(2):  # warm-up
        for f in steps.values():
            f()
    times = {k: [] for k in steps}
    for _ in range(a.repeats):
        for k, f in steps.items():
            times[k].append(f())
    med = {k: statistics.median(v) for k, v in times.items()}
    gpu = f", {torch.cuda.get_device_name(device)}" if device.type == "cuda" else ""
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores{gpu}, torch {torch.__version__}, "
          f"device {device}, threads {torch.get_num_threads()}, "
          f"fused path {'on' if fused_enabled(device) else 'off (DSVB_FUSED=0 or not the CPU)'}, "
          f"C++ step loops {'on' if native is not None else 'off: Python loops'}, "
          f"{blocks} row block{'s' if blocks > 1 else ''} of the batch in parallel")
    print(f"batch {B}, sequence {T}, rnn {a.rnn}, paper sizes; {a.repeats} alternating repeats")
    names = {"reference": "eager reference step (reference_loss)", "pyro": "SVI step (model, guide)",
             "whole": "whole DSVB step (SVI + discriminator)", "whole_one_block": "whole step, loops in one row block"}
    for k in steps:
        q = sorted(times[k])
        print(f"{names[k]:>38}: median {med[k]:.3f} s (min {q[0]:.3f}, max {q[-1]:.3f})")
    # Paper preset on the default data (2 source configurations x 15000 samples, windows of 100,
    # stride 1, half of each batch of 128 from the target): ceil(2 * 14901 / 64) steps per epoch.
    n_steps = -(-2 * (15000 - T + 1) // (B // 2))
    print(f"paper preset: {n_steps} steps per epoch -> about {n_steps * med['whole'] / 60:.1f} min per epoch, "
          f"{50 * n_steps * med['whole'] / 3600:.1f} h for 50 epochs")
    print(f"ratio pyro/reference: {med['pyro'] / med['reference']:.2f}")
    if blocks > 1:
        print(f"ratio whole-step/one-row-block whole step: {med['whole'] / med['whole_one_block']:.2f}")
    status = native_status()
    how = ("not compiled (DSVB_FUSED=0 or DSVB_NATIVE=0)" if status["seconds"] is None
           else "failed: " + status["error"][:120] if not status["loaded"]
           else "built now" if compile_s > 5 else "loaded from torch's extension cache")
    if a.profile:
        print_profile(whole, a.profile)
    print(f"compile time: {compile_s:.1f} s ({how}); first whole step {first['whole']:.3f} s "
          f"({max(0.0, first['whole'] - med['whole']):.3f} s over the median)")
    print("load average (1, 5, 15 min): before {:.2f} {:.2f} {:.2f}, after {:.2f} {:.2f} {:.2f}".format(*load_before, *os.getloadavg()))
    print(f"ratio whole-step/eager-reference: {med['whole'] / med['reference']:.2f}")


_MARK = "step_time: one step"
_PREFIX = "autograd::engine::evaluate_function: "
#: The fused Functions (models/fused.py): the profile's second table looks inside these calls.
_LOOPS = ("_FusedFilter", "_FusedFilterBackward", "_FusedGRU", "_FusedGRUBackward")
_PRODUCTS = {"aten::addmm", "aten::addmm_", "aten::mm", "aten::bmm"}
_VIEWS = {"aten::select", "aten::narrow", "aten::slice", "aten::as_strided", "aten::t", "aten::transpose",
          "aten::expand", "aten::view", "aten::reshape", "aten::_reshape_alias", "aten::resolve_conj",
          "aten::resolve_neg", "aten::alias", "aten::unsqueeze", "aten::squeeze", "aten::permute", "aten::unbind",
          "aten::detach", "aten::numpy_T"}


def print_profile(step, n: int, rows: int = 15) -> None:
    """Profile `n` calls of `step` and print the calling thread's outermost calls in ms per step, summed by
    name; then, where the step ran the fused loops, what the threads did inside them (``loop_breakdown``)."""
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
    per_name, reach, windows = collections.defaultdict(float), -1.0, []
    for e in mine:  # outermost: not inside the call before it
        if e["ts"] >= reach:
            name = e["name"].removeprefix(_PREFIX)
            per_name[name] += e["dur"] / n / 1e3
            reach = e["ts"] + e["dur"]
            if name in _LOOPS:
                windows.append((e["ts"], reach))
    print(f"profile of {n} whole steps: {wall:.1f} ms per step under the profiler; outermost calls of the calling thread:")
    ranked = sorted(per_name.items(), key=lambda kv: -kv[1])
    for name, ms in ranked[:rows]:
        print(f"  {ms:7.1f} ms  {name}")
    if len(ranked) > rows:
        print(f"  {sum(ms for _, ms in ranked[rows:]):7.1f} ms  {len(ranked) - rows} other calls")
    print(f"  {wall - sum(per_name.values()):7.1f} ms  between calls (Python, Pyro)")
    if windows:
        print_loop_breakdown(loop_breakdown(events, caller, windows, n))


def loop_breakdown(events: list[dict], caller, windows: list[tuple[float, float]], n: int) -> dict:
    """Where the calling thread's time went inside the fused Functions' calls (`windows`, (start, end) in us):
    each ATen call's self time (its time less the calls inside it) in ms per step, by kind, and the time in
    no ATen call. The calling thread runs one row block of each compiled loop itself (the other threads the
    others, alike) and the calls before and after the loops, torch's other threads joining those: so the
    kinds add up to the Functions' wall time."""
    windows = sorted(windows)
    starts = [a for a, _ in windows]

    def inside(e) -> bool:
        i = bisect.bisect_right(starts, e["ts"]) - 1
        return i >= 0 and e["ts"] + e["dur"] <= windows[i][1] + 1e-3

    calls = sorted((e for e in events if e["tid"] == caller and e["name"].startswith("aten::") and inside(e)),
                   key=lambda e: (e["ts"], -e["dur"]))
    self_us, stack = {}, []
    for e in calls:  # self time: a call's duration less its children's
        while stack and stack[-1]["ts"] + stack[-1]["dur"] <= e["ts"]:
            stack.pop()
        if stack:
            self_us[id(stack[-1])] -= e["dur"]
        self_us[id(e)] = e["dur"]
        stack.append(e)
    kinds = {"products": 0.0, "copies": 0.0, "elementwise": 0.0, "views": 0.0}
    by_name = collections.defaultdict(float)
    for e in calls:
        ms = self_us[id(e)] / n / 1e3
        name = e["name"]
        kind = ("products" if name in _PRODUCTS else "copies" if name == "aten::copy_"
                else "views" if name in _VIEWS else "elementwise")
        kinds[kind] += ms
        by_name[name] += ms
    wall = sum(b - a for a, b in windows) / n / 1e3
    return {"wall": wall, "kinds": kinds, "by_name": dict(by_name), "outside": wall - sum(kinds.values())}


def print_loop_breakdown(b: dict, rows: int = 8) -> None:
    k = b["kinds"]
    print(f"inside the fused Functions ({b['wall']:.1f} ms per step): the calling thread's time, by the self time "
          "of its ATen calls (its own row block of each loop, and the calls before and after the loops):")
    print(f"  {k['products']:7.1f} ms  matrix products (aten::addmm, aten::addmm_, aten::mm)")
    print(f"  {k['copies']:7.1f} ms  copies (aten::copy_: each addmm's bias into its output, gradients into buffers)")
    print(f"  {k['elementwise']:7.1f} ms  elementwise calls (the gates, activations and their backward)")
    print(f"  {k['views']:7.1f} ms  tensor views (select, narrow, slice, as_strided, ...: a step's rows of each buffer)")
    print(f"  {b['outside']:7.1f} ms  in no ATen call (the loops' own code between calls, waiting for the other threads)")
    ranked = sorted(b["by_name"].items(), key=lambda kv: -kv[1])[:rows]
    print("  the largest calls: " + ", ".join(f"{name} {ms:.1f}" for name, ms in ranked))


if __name__ == "__main__":
    main()
