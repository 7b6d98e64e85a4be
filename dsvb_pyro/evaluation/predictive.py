"""Draws from DSVB's predictive distributions and state posterior, through Pyro.

* :func:`posterior_predictive`: ``pyro.infer.Predictive`` with the guide and
  ``observe_y=False``: latent states x from the guide, replicated measurements y
  from the likelihood along each sampled path, and the pointwise log likelihood
  of the observed y along the same paths (for PSIS-LOO).
* :func:`prior_predictive`: the model alone with ``y=None``.
* :func:`series_posterior`: posterior samples along a whole recording, windowed
  and stitched (the paper's convention) or in one pass.
* :func:`ppc_windows`: the test windows these checks are run on.

Windows are repeated ``S`` times along the batch and sampled in one call per
chunk: the sequence sites hold one path each, so draws are batched as windows.
Everything here is in the model's scaled units unless said otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyro
import torch
from pyro import poutine
from pyro.infer import Predictive

from ..data.schema import DataError, RobotDataset
from ..data.windows import make_windows
from .scores import central_interval


def net_device(net) -> torch.device:
    """Where a network's weights are: the draws are made there and moved to the CPU for numpy."""
    return next(net.parameters()).device


def _chunks(total: int, size: int):
    for i in range(0, total, size):
        yield i, min(total, i + size)


@torch.no_grad()
def posterior_predictive(
    net, y_scaled: np.ndarray, num_samples: int, seed: int = 0, max_batch: int = 4096
) -> dict[str, np.ndarray]:
    """Posterior predictive draws for scaled windows y [W, T, n_y], through ``pyro.infer.Predictive`` with the guide.

    Returns scaled ``x`` [S, W, T, n_x] (the guide's paths) and ``y`` [S, W, T, n_y]
    (measurements replicated from the likelihood along each path, ``observe_y=False``),
    and ``log_likelihood`` [S, W, T, n_y]: log p(y | x) of the observed y along the same
    paths (:func:`pointwise_log_likelihood`, computed after the draws, so they do not move).
    """
    y = torch.as_tensor(np.asarray(y_scaled), dtype=torch.float32, device=net_device(net))
    W = y.shape[0]
    pyro.set_rng_seed(seed)
    predictive = Predictive(net.model, guide=net.guide, num_samples=1, return_sites=("x", "y"))
    per = max(1, max_batch // max(W, 1))  # draws per Predictive call
    xs, ys = [], []
    for a, b in _chunks(num_samples, per):
        rep = y.repeat(b - a, 1, 1)  # row s * W + w is draw s of window w
        out = predictive(rep, observe_y=False)
        xs.append(out["x"][0].reshape(b - a, W, *out["x"].shape[2:]))
        ys.append(out["y"][0].reshape(b - a, W, *out["y"].shape[2:]))
    x = torch.cat(xs).cpu().numpy()
    return {
        "x": x,
        "y": torch.cat(ys).cpu().numpy(),
        "log_likelihood": pointwise_log_likelihood(net, y.cpu(), x, max_batch),
    }


def _pointwise_log_prob(fn, value: torch.Tensor) -> torch.Tensor:
    # the likelihood site is Normal(...).to_event(2); its base distribution gives one density per element
    while isinstance(fn, torch.distributions.Independent):
        fn = fn.base_dist
    return fn.log_prob(value)


@torch.no_grad()
def pointwise_log_likelihood(net, y_scaled: np.ndarray, x_scaled: np.ndarray, max_batch: int = 4096) -> np.ndarray:
    """log p(y | x) per element for scaled windows y [W, T, n_y] along state paths x [S, W, T, n_x]: [S, W, T, n_y].

    The model's likelihood site, traced with ``x`` conditioned on each path (no randomness is drawn).
    """
    dev = net_device(net)
    y = torch.as_tensor(np.asarray(y_scaled), dtype=torch.float32, device=dev)
    x = torch.as_tensor(np.asarray(x_scaled), dtype=torch.float32, device=dev)
    S, W = x.shape[:2]
    per = max(1, max_batch // max(W, 1))
    out = []
    for a, b in _chunks(S, per):
        rep = y.repeat(b - a, 1, 1)
        paths = x[a:b].reshape((b - a) * W, *x.shape[2:])
        tr = poutine.trace(poutine.condition(net.model, data={"x": paths})).get_trace(rep)
        node = tr.nodes["y"]
        out.append(_pointwise_log_prob(node["fn"], node["value"]).reshape(b - a, W, *y.shape[1:]))
    return torch.cat(out).double().cpu().numpy()


@torch.no_grad()
def prior_predictive(
    net, num_samples: int, windows: int, steps: int, seed: int = 0, max_batch: int = 4096
) -> dict[str, np.ndarray]:
    """Prior predictive draws of the model alone (``y=None``): scaled ``x`` [S, W, T, n_x] and ``y`` [S, W, T, n_y]."""
    pyro.set_rng_seed(seed)
    predictive = Predictive(net.model, num_samples=1, return_sites=("x", "y"))
    n = num_samples * windows
    xs, ys = [], []
    for a, b in _chunks(n, max_batch):
        out = predictive(None, batch=b - a, steps=steps)
        xs.append(out["x"][0])
        ys.append(out["y"][0])
    x, y = torch.cat(xs), torch.cat(ys)
    return {
        "x": x.reshape(num_samples, windows, *x.shape[1:]).cpu().numpy(),
        "y": y.reshape(num_samples, windows, *y.shape[1:]).cpu().numpy(),
    }


@torch.no_grad()
def series_posterior(
    net,
    y_scaled: np.ndarray,
    num_samples: int,
    seq_len: int,
    stride: int = 1,
    whole: bool = False,
    seed: int = 0,
    max_batch: int = 8192,
) -> dict[str, np.ndarray]:
    """State posterior along a scaled measurement series [T, n_y], scaled units.

    `whole=False` (the paper's convention): windows of `seq_len` at `stride`, each
    filtered from a fresh memory, stitched like :func:`stitch_windows` (the whole
    first window, then the last `stride` steps of each later window), keeping
    only the stitched steps so that memory stays [S, T', n_x]. `whole=True`:
    one pass over the whole sequence. Returns ``samples`` [S, T', n_x]
    (``DSVB.posterior_samples``) and the mean path's ``loc``, ``scale`` [T', n_x]
    (``DSVB.posterior_mean``: the encoder mean fed back, and the encoder std).
    """
    dev = net_device(net)
    g = torch.Generator(device=dev).manual_seed(int(seed))
    y_scaled = np.asarray(y_scaled, dtype=np.float32)
    if whole:
        y = torch.as_tensor(y_scaled[None], device=dev)
        s = net.posterior_samples(y, num_samples, generator=g)[:, 0]
        pm = net.posterior_mean(y)
        return {"samples": s.cpu().numpy(), "loc": pm["loc"][0].cpu().numpy(), "scale": pm["scale"][0].cpu().numpy()}
    windows = make_windows(y_scaled, seq_len, stride)
    W, L = windows.shape[:2]
    per = max(1, max_batch // num_samples)
    samples, locs, scales = [], [], []
    for a, b in _chunks(W, per):
        yw = torch.as_tensor(windows[a:b], device=dev)
        s = net.posterior_samples(yw, num_samples, generator=g)  # [S, b, L, n_x]
        pm = net.posterior_mean(yw)
        for w in range(b - a):
            keep = slice(0, L) if a + w == 0 else slice(L - stride, L)
            samples.append(s[:, w, keep])
            locs.append(pm["loc"][w, keep])
            scales.append(pm["scale"][w, keep])
    return {
        "samples": torch.cat(samples, 1).cpu().numpy(),
        "loc": torch.cat(locs).cpu().numpy(),
        "scale": torch.cat(scales).cpu().numpy(),
    }


def summarize_samples(samples: np.ndarray, interval: float = 0.9) -> dict[str, np.ndarray]:
    """Mean, std and the central `interval` bounds (`lo`, `hi`) over the sample axis 0."""
    lo, hi = central_interval(samples, interval)
    return {"mean": samples.mean(0), "std": samples.std(0), "lo": lo, "hi": hi}


# ============================================================================ windows for the PPC
@dataclass
class PPCWindows:
    """Test windows for the predictive checks: scaled and physical y, true states, where they come from."""

    y_scaled: np.ndarray  # [W, T, n_y] as the model sees them (scaled; clipped where the scaler clips)
    y: np.ndarray  # [W, T, n_y] the same in physical units
    x_true: np.ndarray  # [W, T, n_x] physical, NaN where unknown
    configuration: np.ndarray  # [W] str
    domain: np.ndarray  # [W] "source" / "target"
    start: np.ndarray  # [W] first sample in the recording
    time_s: np.ndarray  # [W, T] recording time in seconds


def ppc_windows(
    dataset: RobotDataset, loaded, split: str = "Test", per_configuration: int = 8, length: int | None = None
) -> PPCWindows:
    """Up to `per_configuration` evenly spaced non-overlapping windows of each source and target configuration."""
    y_scaler, _ = loaded.scalers
    L = int(length or loaded.preset.train.seq_len)
    parts = {k: [] for k in ("y_scaled", "y", "x_true", "configuration", "domain", "start", "time_s")}
    for domain, cfgs in (("source", loaded.scenario.source), ("target", loaded.scenario.target)):
        for cfg in cfgs:
            rec = dataset.get(cfg, split)
            n_avail = rec.length // L
            if n_avail < 1:
                raise DataError(
                    f"configuration {cfg!r} ({split}): {rec.length} samples, shorter than the window length {L}"
                )
            k = min(per_configuration, n_avail)
            starts = np.unique(np.linspace(0, n_avail - 1, k).round().astype(int)) * L
            ys = y_scaler.transform(rec.y).astype(np.float32)
            for s in starts:
                sl = slice(s, s + L)
                parts["y_scaled"].append(ys[sl])
                parts["y"].append(y_scaler.inverse_transform(ys[sl]))
                parts["x_true"].append(np.where(rec.mask[sl], rec.x[sl], np.nan))
                parts["configuration"].append(cfg)
                parts["domain"].append(domain)
                parts["start"].append(int(s))
                parts["time_s"].append(rec.time[sl])
    return PPCWindows(**{k: np.asarray(v) for k, v in parts.items()})
