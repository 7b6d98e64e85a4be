"""How far apart the source and the target look to a trained model: a probe on its hidden states.

A small classifier (one hidden layer) learns, on the Train split's windows, to tell the target windows
from the source ones by the model's recurrent states (their mean and std over each window); its balanced
accuracy on the Test split's windows is the measure. 0.5: the target's measurements look to the model
like the source's, and zero-shot alignment has nothing to align (an error that remains on the target is
a different mapping from same-looking measurements, which only target labels show); near 1: the model
tells every target window from the source ones, and its estimates there are extrapolation. It does not
say how large the target error is (docs/model.md). The probe is trained on windows the model may have
seen (the target's unlabelled Train windows are in every DSVB batch) and scored on windows of the Test
split that neither saw.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from ..data.windows import SOURCE, build_windows

#: At most this many windows per domain and split (evenly spaced): a few forward passes, not an epoch.
MAX_PROBE_WINDOWS = 1000


def window_features(hidden: Callable[[torch.Tensor], torch.Tensor], y: np.ndarray, batch: int = 256) -> np.ndarray:
    """Mean and std over time of the states ``hidden(y)`` [N, T, H] of windows y [N, T, n_y]: [N, 2H]."""
    parts = []
    for i in range(0, len(y), batch):
        h = hidden(torch.as_tensor(y[i : i + batch], dtype=torch.float32)).detach().to("cpu", torch.float64)
        parts.append(torch.cat([h.mean(1), h.std(1, unbiased=False)], dim=-1).numpy())
    return np.concatenate(parts) if parts else np.zeros((0, 0))


def fit_probe(features: np.ndarray, is_source: np.ndarray, hidden: int = 32, l2: float = 1e-3, seed: int = 0):
    """A small classifier (one tanh layer of `hidden` units) from standardised `features` to the domain, each
    domain weighted equally, fitted by L-BFGS. Returns a function features -> P(source)."""
    mu, sd = features.mean(0), features.std(0) + 1e-8
    f = torch.as_tensor((features - mu) / sd, dtype=torch.float64)
    d = torch.as_tensor(is_source, dtype=torch.float64)
    weight = torch.where(d > 0.5, 0.5 / d.sum().clamp_min(1), 0.5 / (1 - d).sum().clamp_min(1))
    with torch.random.fork_rng():  # the probe's own start, the same on every call; the caller's stream untouched
        torch.manual_seed(seed)
        net = torch.nn.Sequential(torch.nn.Linear(f.shape[1], hidden), torch.nn.Tanh(), torch.nn.Linear(hidden, 1))
    net = net.double()
    opt = torch.optim.LBFGS(net.parameters(), max_iter=300, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        logits = net(f).squeeze(-1)
        loss = (weight * torch.nn.functional.binary_cross_entropy_with_logits(logits, d, reduction="none")).sum()
        loss = loss + l2 * sum((p**2).sum() for p in net.parameters()) / 2
        loss.backward()
        return loss

    opt.step(closure)

    def p_source(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return torch.sigmoid(net(torch.as_tensor((x - mu) / sd, dtype=torch.float64)).squeeze(-1)).numpy()

    return p_source


def balanced_accuracy(p_source: np.ndarray, is_source: np.ndarray) -> float:
    """The mean of the accuracy on the source windows and on the target windows."""
    hit = (p_source > 0.5) == is_source
    return float(0.5 * (hit[is_source].mean() + hit[~is_source].mean()))


def _evenly(n: int, at_most: int) -> np.ndarray:
    return np.arange(n) if n <= at_most else np.linspace(0, n - 1, at_most).round().astype(int)


def domain_gap(hidden, dataset, scenario, scalers, length: int, stride: int, seed: int = 0) -> dict:
    """The probe's balanced accuracy on the Test split (see the module), with the windows it used.

    `hidden` maps scaled measurement windows [B, T, n_y] to the model's recurrent states [B, T, H]
    (a training plan's ``hidden``). Returns ``{"accuracy", "train_windows", "test_windows"}``.
    """
    chosen = []
    for split in ("Train", "Test"):
        w = build_windows(dataset, scenario, scalers, split=split, length=length, stride=stride)
        is_source = w.domain == SOURCE
        idx = np.concatenate(
            [np.flatnonzero(m)[_evenly(int(m.sum()), MAX_PROBE_WINDOWS)] for m in (is_source, ~is_source)]
        )
        chosen.append((window_features(hidden, w.y[idx]), is_source[idx]))
    (train_f, train_d), (test_f, test_d) = chosen
    probe = fit_probe(train_f, train_d, seed=seed)
    return {
        "accuracy": balanced_accuracy(probe(test_f), test_d),
        "train_windows": int(len(train_d)),
        "test_windows": int(len(test_d)),
    }
