"""A plain torch GRU written without the package, as the reference a state estimator must match on a tidy table."""

from __future__ import annotations

import numpy as np
import pandas as pd
import torch
from torch import nn


def _windows(a: np.ndarray, length: int, stride: int) -> np.ndarray:
    starts = range(0, len(a) - length + 1, stride)
    return np.stack([a[s : s + length] for s in starts])


def plain_gru_rmse(
    frame: pd.DataFrame,
    config_col: str,
    ys,
    xs,
    source,
    target,
    *,
    epochs: int,
    window: int,
    stride: int,
    test_share: float = 0.2,
    hidden: int = 128,
    batch: int = 128,
    seed: int = 0,
) -> dict:
    """Train nn.GRU + FNN on the source trials (chronological Train split, standardised), MSE, Adam 1e-3, clip 5;
    return {"source": rmse, "target": rmse} in the states' own units on the Test split
    (windows of `window` at stride 1, stitched: the first window whole, then each window's last step)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)

    def split(cfg):
        rows = frame[frame[config_col] == cfg]
        n_test = int(round(test_share * len(rows)))
        return rows.iloc[: len(rows) - n_test], rows.iloc[len(rows) - n_test :]

    train = [split(c)[0] for c in source]
    y_all = np.concatenate([t[list(ys)].to_numpy() for t in train])
    x_all = np.concatenate([t[list(xs)].to_numpy() for t in train])
    y_mu, y_sd, x_mu, x_sd = y_all.mean(0), y_all.std(0), x_all.mean(0), x_all.std(0)
    yw = np.concatenate([_windows((t[list(ys)].to_numpy() - y_mu) / y_sd, window, stride) for t in train])
    xw = np.concatenate([_windows((t[list(xs)].to_numpy() - x_mu) / x_sd, window, stride) for t in train])
    yw, xw = torch.tensor(yw, dtype=torch.float32), torch.tensor(xw, dtype=torch.float32)

    rnn = nn.GRU(len(ys), hidden, batch_first=True)
    head = nn.Sequential(nn.Linear(hidden, 128), nn.ReLU(), nn.Linear(128, len(xs)))
    params = list(rnn.parameters()) + list(head.parameters())
    opt = torch.optim.Adam(params, lr=1e-3)
    for _ in range(epochs):
        order = rng.permutation(len(yw))
        for i in range(0, len(order), batch):
            idx = torch.as_tensor(order[i : i + batch])
            loss = ((head(rnn(yw[idx])[0]) - xw[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 5.0)
            opt.step()

    out = {}
    with torch.no_grad():
        for domain, cfgs in (("source", source), ("target", target)):
            err2 = []
            for c in cfgs:
                test = split(c)[1]
                w = torch.tensor(_windows((test[list(ys)].to_numpy() - y_mu) / y_sd, window, 1), dtype=torch.float32)
                p = head(rnn(w)[0]).numpy()
                series = np.concatenate([p[0], p[1:, -1]]) * x_sd + x_mu
                err2.append((series - test[list(xs)].to_numpy()[: len(series)]) ** 2)
            out[domain] = float(np.sqrt(np.concatenate(err2).mean()))
    return out
