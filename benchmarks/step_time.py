"""Time one DSVB training step at the paper's sizes: Pyro SVI vs the same math in plain torch.

    python benchmarks/step_time.py [--batch 128] [--seq 100] [--repeats 20] [--threads N]

Both steps do: loss (one particle), backward, global-norm clipping at 5, Adam.
The Pyro step is `TraceMeanField_ELBO.differentiable_loss(model, guide)`, the torch
step `models.dsvb.reference_loss` (tests/test_model.py checks they are equal).
They alternate in one process so that machine noise hits both alike; medians are
printed, and the last line is `ratio pyro/torch: X.XX`.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import torch
from pyro.infer import TraceMeanField_ELBO

from dsvb_pyro.config import ModelConfig
from dsvb_pyro.models.dsvb import DSVB, reference_loss


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--seq", type=int, default=100)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    p.add_argument("--rnn", default="gru")
    a = p.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    net = DSVB(2, 22, ModelConfig(rnn=a.rnn), adv_weight=1.0)
    opt = torch.optim.Adam(net.vrnn.parameters(), lr=1e-3)
    elbo = TraceMeanField_ELBO()
    B, T = a.batch, a.seq
    y = torch.rand(B, T, 2)
    labels = torch.rand(B, T, 22)
    mask = torch.ones(B, T, 22, dtype=torch.bool)
    mask[B // 2 :] = False  # half the batch is target: unlabelled
    domain = (torch.arange(B) < B // 2).float()
    scale = 1.0 / (B * T)

    def step(loss_fn):
        t0 = time.perf_counter()
        loss = loss_fn()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.vrnn.parameters(), 5.0)
        opt.step()
        return time.perf_counter() - t0

    pyro_step = lambda: elbo.differentiable_loss(net.model, net.guide, y, labels, mask, domain, scale=scale)  # noqa: E731
    torch_step = lambda: reference_loss(net, y, labels, mask, domain, scale=scale)  # noqa: E731
    for _ in range(3):  # warm-up
        step(pyro_step), step(torch_step)
    times = {"pyro": [], "torch": []}
    for _ in range(a.repeats):
        times["pyro"].append(step(pyro_step))
        times["torch"].append(step(torch_step))
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"machine: {platform.processor() or platform.machine()}, torch {torch.__version__}, threads {torch.get_num_threads()}")
    print(f"batch {B}, sequence {T}, rnn {a.rnn}, paper sizes; {a.repeats} alternating repeats")
    for k in ("pyro", "torch"):
        q = sorted(times[k])
        print(f"{k:>5} step: median {med[k]:.3f} s (min {q[0]:.3f}, max {q[-1]:.3f})")
    # A whole DSVB training step as train.py runs it: the SVI step above plus the discriminator step.
    from dsvb_pyro.config import TrainConfig
    from dsvb_pyro.train import DSVBMethod

    method = DSVBMethod(2, 22, ModelConfig(rnn=a.rnn), TrainConfig())
    batch = {"y": y, "x": labels, "mask": mask, "domain": domain}
    full = []
    for i in range(a.repeats // 2 + 2):
        t0 = time.perf_counter()
        method.train_step(batch)
        if i >= 2:
            full.append(time.perf_counter() - t0)
    full_med = statistics.median(full)
    # Paper preset on the default data (2 source configurations x 15000 samples, windows of 100,
    # stride 1, half of each batch of 128 from the target): ceil(2 * 14901 / 64) steps per epoch.
    steps = -(-2 * (15000 - T + 1) // (B // 2))
    print(f"full DSVB training step (SVI + discriminator): median {full_med:.3f} s")
    print(f"paper preset: {steps} steps per epoch -> about {steps * full_med / 60:.1f} min per epoch, "
          f"{50 * steps * full_med / 3600:.1f} h for 50 epochs")
    print(f"ratio pyro/torch: {med['pyro'] / med['torch']:.2f}")


if __name__ == "__main__":
    main()
