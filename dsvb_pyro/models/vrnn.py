"""The VRNN of DSVB (paper Section II-B): encodings, memory, prior, encoder and decoder, and its recursion."""

from __future__ import annotations

import torch
import torch.nn as nn

from ..config import ModelConfig
from .fused import fused_enabled, fused_filter
from .layers import GaussianHead, Memory, mlp


def reparameterise(loc: torch.Tensor, scale: torch.Tensor, eps: torch.Tensor | None) -> torch.Tensor:
    """x = mu + sigma * eps (the reparameterisation trick below eq. (10)); the mean mu where `eps` is None."""
    return loc if eps is None else loc + scale * eps


class VRNN(nn.Module):
    """The VRNN of DSVB (paper eqs. (7a)-(7c) and (8)): encodings, memory, prior, encoder, decoder.

    Every distribution is over *scaled* quantities: states x in R^{n_x}, measurements y in R^{n_y}.
    """

    def __init__(self, n_y: int, n_x: int, cfg: ModelConfig):
        super().__init__()
        self.n_y, self.n_x, self.cfg = n_y, n_x, cfg
        self.phi_y = mlp([n_y, *cfg.y_encoding], relu=not cfg.linear_y_encoding)  # measurement encoding phi_y
        self.phi_x = mlp([n_x, *cfg.x_encoding])  # state encoding phi_x
        dy, dx = cfg.y_encoding[-1], cfg.x_encoding[-1]
        self.memory = Memory(cfg.rnn, dy + dx, cfg.hidden)  # eq. (8)
        self.prior = GaussianHead(cfg.hidden, cfg.prior, n_x, cfg.min_scale)  # eq. (7b)
        self.encoder = GaussianHead(dy + cfg.hidden, cfg.encoder, n_x, cfg.min_scale)  # eq. (7c)
        self.decoder = GaussianHead(
            dx + (cfg.hidden if cfg.decoder_memory else 0), cfg.decoder, n_y, cfg.min_scale
        )  # eq. (7a)

    def filter_parameters(self) -> list[nn.Parameter]:
        """The parameters of the posterior filter (:meth:`filter`): phi_y, phi_x, the memory and the encoder;
        the prior and the decoder are the model's alone."""
        return [p for part in (self.phi_y, self.phi_x, self.memory, self.encoder) for p in part.parameters()]

    @staticmethod
    def shift(seq: torch.Tensor) -> torch.Tensor:
        """[z_{-1}=0, z_0, ..., z_{T-2}]: the previous step's value at each step."""
        return torch.cat([torch.zeros_like(seq[:, :1]), seq[:, :-1]], dim=1)

    def hidden_along(self, y: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """h_n (eq. (8)) for n = 0..T-1 along a known state path x [B, T, n_x] (one call of the RNN over the
        sequence)."""
        inputs = torch.cat([self.phi_y(self.shift(y)), self.phi_x(self.shift(x))], dim=-1)
        return self.memory.sequence(inputs)

    def prior_along(self, h: torch.Tensor):
        """[mu^x_n, sigma^x_n] = phi_prior(h_n) (eq. (7b)) of p(x_n | x_<n, y_<n) (eq. (5b))."""
        return self.prior(h)

    def likelihood_along(self, x: torch.Tensor, h: torch.Tensor):
        """[mu^y_n, sigma^y_n] = phi_dec(phi_x(x_n), h_n) (eq. (7a)) of p(y_n | x_<=n, y_<n) (eq. (5a));
        with ``decoder_memory=False``, p(y_n | x_n): h is not used."""
        enc = self.phi_x(x)
        return self.decoder(torch.cat([enc, h], dim=-1) if self.cfg.decoder_memory else enc)

    def posterior_along(self, y: torch.Tensor, h: torch.Tensor):
        """[mu^xy_n, sigma^xy_n] = phi_enc(phi_y(y_n), h_n) (eq. (7c)) for every step at once, given the memory h."""
        return self.encoder(torch.cat([self.phi_y(y), h], dim=-1))

    def step(
        self, state, ey_prev: torch.Tensor, ex_prev: torch.Tensor, ey: torch.Tensor | None, eps: torch.Tensor | None
    ):
        """One step of the recursion, from the encodings phi_y(y_{n-1}), phi_x(x_{n-1}) and, for the posterior,
        phi_y(y_n).

        The memory update h_n, then the posterior q(x_n | y_<=n, x_<n) where `ey` is given
        (the filter) or the prior p(x_n | x_<n, y_<n) where it is None (ancestral
        sampling), then x_n drawn with the noise `eps` or, where `eps` is None, the mean.
        Returns (state, h_n, loc, scale, x_n), [B, .] each. This is the model's one recursion:
        ``filter``, ``generate`` and ``streaming.StateEstimator`` (and the exported estimator) repeat it.
        """
        state = self.memory.step(
            torch.cat([ey_prev, ex_prev], dim=-1), state
        )  # eq. (8): h_n = phi_rnn(phi_y(y_{n-1}), phi_x(x_{n-1}), h_{n-1})
        h = self.memory.hidden(state)
        if ey is None:
            loc, scale = self.prior(h)  # eq. (7b): [mu^x_n, sigma^x_n] = phi_prior(h_n)
        else:
            loc, scale = self.encoder(
                torch.cat([ey, h], dim=-1)
            )  # eq. (7c): [mu^xy_n, sigma^xy_n] = phi_enc(phi_y(y_n), h_n)
        return state, h, loc, scale, reparameterise(loc, scale, eps)  # x_n = mu_n + sigma_n * eps_n, or mu_n

    def filter(
        self, y: torch.Tensor, sample: bool = True, generator: torch.Generator | None = None, fused: bool | None = None
    ):
        """Run the posterior q(x_n | y_<=n, x_<n) (paper eqs. (6), (7c)) step by step along y [B, T, n_y].

        Each x_n is drawn by reparameterisation (`sample=True`) or set to the encoder
        mean (`sample=False`: the paper's test-time rule) and fed back into the memory (with
        ``ModelConfig.feed_mean`` the memory reads the mean either way).
        Returns (loc, scale, path, h), each [B, T, .]. The measurement encodings phi_y(y_n)
        do not depend on the path and are computed for all steps at once; the loop is :meth:`step`.

        `fused` (default: the backend's, models/backend.py) runs the same function as one autograd
        Function with a hand-written backward (models/fused.py), tested against this loop to float
        tolerance; both draw the same noise.
        """
        if sample and self.cfg.feed_mean:
            # the memory along the mean path: that path is deterministic given y, and x_n = loc_n + sd_n eps_n is
            # drawn around it (reparameterised), fed to no later step
            loc, scale, _, h = self.filter(y, sample=False, fused=fused)
            eps = torch.randn(loc.shape, dtype=loc.dtype, device=loc.device, generator=generator)
            return loc, scale, loc + scale * eps, h
        if fused is None:
            fused = fused_enabled(y.device)
        if fused:
            return fused_filter(self, y, sample, generator)
        B, T, _ = y.shape
        ey = self.phi_y(y).unbind(1)
        ey_prev = self.phi_y(self.shift(y)).unbind(1)  # y_{-1} = 0, as in hidden_along
        eps = (
            torch.randn(B, T, self.n_x, dtype=y.dtype, device=y.device, generator=generator).unbind(1)
            if sample
            else None
        )
        state = self.memory.initial_state(B, y)
        ex_prev = self.phi_x(y.new_zeros(B, self.n_x))
        locs, scales, path, hs = [], [], [], []
        for n in range(T):
            state, h, loc, scale, x = self.step(state, ey_prev[n], ex_prev, ey[n], eps[n] if sample else None)
            ex_prev = self.phi_x(x)
            locs.append(loc)
            scales.append(scale)
            path.append(x)
            hs.append(h)
        stack = lambda seq: torch.stack(seq, dim=1)  # noqa: E731
        return stack(locs), stack(scales), stack(path), stack(hs)

    def generate(self, y: torch.Tensor | None, batch: int, steps: int, generator: torch.Generator | None = None):
        """Ancestral sampling from the generative model (eqs. (2), (5a), (5b)), step by step.

        With `y` given [B, T, n_y], x_n ~ p(x_n | x_<n, y_<n) is sampled with the
        observed past measurements fed to the memory (the prior's one-step-ahead
        predictive). With `y=None`, y_n ~ p(y_n | x_<=n, y_<n) is sampled too.
        Returns dict of [B, T, .] tensors: x, y, prior loc/scale, likelihood loc/scale.
        """
        like = next(self.parameters())
        B, T = (y.shape[0], y.shape[1]) if y is not None else (batch, steps)
        state = self.memory.initial_state(B, like)
        x_prev = like.new_zeros(B, self.n_x)
        y_prev = like.new_zeros(B, self.n_y)
        out = {k: [] for k in ("x", "y", "x_loc", "x_scale", "y_loc", "y_scale")}
        for n in range(T):
            eps = torch.randn((B, self.n_x), generator=generator, dtype=like.dtype, device=like.device)
            state, h, x_loc, x_scale, x_n = self.step(
                state, self.phi_y(y_prev), self.phi_x(x_prev), None, eps
            )  # h_n (8), x_n ~ (5b)
            y_loc, y_scale = self.likelihood_along(x_n, h)  # eq. (7a)
            if y is None:
                y_n = reparameterise(
                    y_loc, y_scale, torch.randn(y_loc.shape, generator=generator, dtype=like.dtype, device=like.device)
                )  # y_n ~ (5a)
            else:
                y_n = y[:, n]
            for k, v in zip(out, (x_n, y_n, x_loc, x_scale, y_loc, y_scale)):
                out[k].append(v)
            x_prev, y_prev = x_n, y_n
        return {k: torch.stack(v, dim=1) for k, v in out.items()}
