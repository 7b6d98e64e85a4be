"""The neural networks of DSVB and of the baselines, named by their role in the paper.

Shapes: ``[batch, time, dim]`` for sequences, ``[batch, dim]`` for one step.
Nothing here reads files or knows about Pyro.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..config import ModelConfig


def mlp(sizes: list[int], final_activation: bool = True) -> nn.Sequential:
    """Linear layers with ReLU between them (and after the last one if `final_activation`)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if final_activation or i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class GaussianHead(nn.Module):
    """FNN -> (mean, standard deviation) of a diagonal Gaussian; the std is softplus + floor."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...], out_dim: int, min_scale: float):
        super().__init__()
        self.body = mlp([in_dim, *hidden])
        width = hidden[-1] if hidden else in_dim
        self.loc = nn.Linear(width, out_dim)
        self.raw_scale = nn.Linear(width, out_dim)
        self.min_scale = min_scale

    def forward(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.body(inputs)
        return self.loc(z), F.softplus(self.raw_scale(z)) + self.min_scale

    def affine_layers(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(weight, bias) of every layer, ReLU between them; the loc and scale outputs merged into the last."""
        hidden = [(m.weight, m.bias) for m in self.body if isinstance(m, nn.Linear)]
        out = (torch.cat([self.loc.weight, self.raw_scale.weight]), torch.cat([self.loc.bias, self.raw_scale.bias]))
        return [*hidden, out]

    def split_output(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, std) from the merged last layer of `affine_layers`."""
        loc, raw = out.chunk(2, dim=-1)
        return loc, F.softplus(raw) + self.min_scale


class Memory(nn.Module):
    """phi_rnn (paper eq. 11): h_n = RNN([phi_y(y_{n-1}), phi_x(x_{n-1})], h_{n-1}), GRU or LSTM.

    Holds one single-layer ``nn.GRU``/``nn.LSTM``: ``sequence`` runs it fused over a
    known input sequence; ``step`` applies the same weights to one step (the
    guide's loop, where x_{n-1} is only known once it has been sampled).
    The state is a tensor for GRU and a pair (h, c) for LSTM; ``hidden`` returns h.
    """

    def __init__(self, kind: str, in_dim: int, hidden: int):
        super().__init__()
        self.kind = kind
        self.hidden_size = hidden
        cls = nn.GRU if kind == "gru" else nn.LSTM
        self.rnn = cls(in_dim, hidden, batch_first=True)

    def initial_state(self, batch: int, like: torch.Tensor):
        h = like.new_zeros(batch, self.hidden_size)
        return h if self.kind == "gru" else (h, h.clone())

    @staticmethod
    def hidden(state) -> torch.Tensor:
        return state if isinstance(state, torch.Tensor) else state[0]

    def step(self, inputs: torch.Tensor, state):
        r = self.rnn
        if self.kind == "gru":
            return torch.gru_cell(inputs, state, r.weight_ih_l0, r.weight_hh_l0, r.bias_ih_l0, r.bias_hh_l0)
        return torch.lstm_cell(inputs, state, r.weight_ih_l0, r.weight_hh_l0, r.bias_ih_l0, r.bias_hh_l0)

    def cell(self, gi: torch.Tensor, gh: torch.Tensor, state):
        """One step from pre-activations: gi = W_ih u + b_ih and gh = W_hh h + b_hh, [B, gates * hidden].

        The same gate equations as ``step`` (torch's GRU/LSTM cells), for callers that
        compute the two products themselves (``VRNN.filter``).
        """
        if self.kind == "gru":
            ir, iz, i_n = gi.chunk(3, dim=1)
            hr, hz, h_n = gh.chunk(3, dim=1)
            r, z = torch.sigmoid(ir + hr), torch.sigmoid(iz + hz)
            n = torch.tanh(i_n + r * h_n)
            return n + z * (state - n)  # (1 - z) n + z h
        i, f, g, o = (gi + gh).chunk(4, dim=1)
        c = torch.sigmoid(f) * state[1] + torch.sigmoid(i) * torch.tanh(g)
        return torch.sigmoid(o) * torch.tanh(c), c

    def sequence(self, inputs: torch.Tensor) -> torch.Tensor:
        """Hidden states h_0..h_{T-1} for inputs [B, T, in_dim], starting from zeros."""
        out, _ = self.rnn(inputs)
        return out


class VRNN(nn.Module):
    """The VRNN of DSVB (paper eqs. 10-11): encodings, memory, prior, encoder, decoder.

    Every distribution is over *scaled* quantities: states x in R^{n_x}, measurements y in R^{n_y}.
    """

    def __init__(self, n_y: int, n_x: int, cfg: ModelConfig):
        super().__init__()
        self.n_y, self.n_x, self.cfg = n_y, n_x, cfg
        self.phi_y = mlp([n_y, *cfg.y_encoding])  # measurement encoding
        self.phi_x = mlp([n_x, *cfg.x_encoding])  # state encoding
        dy, dx = cfg.y_encoding[-1], cfg.x_encoding[-1]
        self.memory = Memory(cfg.rnn, dy + dx, cfg.hidden)
        self.prior = GaussianHead(cfg.hidden, cfg.prior, n_x, cfg.min_scale)  # eq. 10b
        self.encoder = GaussianHead(dy + cfg.hidden, cfg.encoder, n_x, cfg.min_scale)  # eq. 10c
        self.decoder = GaussianHead(dx + (cfg.hidden if cfg.decoder_memory else 0), cfg.decoder, n_y, cfg.min_scale)  # eq. 10a

    @staticmethod
    def shift(seq: torch.Tensor) -> torch.Tensor:
        """[z_{-1}=0, z_0, ..., z_{T-2}]: the previous step's value at each step."""
        return torch.cat([torch.zeros_like(seq[:, :1]), seq[:, :-1]], dim=1)

    def hidden_along(self, y: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """h_n for n = 0..T-1 along a known state path x [B, T, n_x] (one fused RNN call)."""
        inputs = torch.cat([self.phi_y(self.shift(y)), self.phi_x(self.shift(x))], dim=-1)
        return self.memory.sequence(inputs)

    def prior_along(self, h: torch.Tensor):
        return self.prior(h)

    def likelihood_along(self, x: torch.Tensor, h: torch.Tensor):
        """p(y_n | x_n, h_n) (eq. 10a); with ``decoder_memory=False``, p(y_n | x_n): h is not used."""
        enc = self.phi_x(x)
        return self.decoder(torch.cat([enc, h], dim=-1) if self.cfg.decoder_memory else enc)

    def filter(self, y: torch.Tensor, sample: bool = True, generator: torch.Generator | None = None):
        """Run the posterior q(x_n | y_<=n, x_<n) (paper eq. 10c) step by step along y [B, T, n_y].

        Each x_n is drawn by reparameterisation (`sample=True`) or set to the encoder
        mean (`sample=False`: the paper's test-time rule) and fed back into the memory.
        Returns (loc, scale, path, h), each [B, T, .].

        Same function as stepping ``memory.step`` and ``encoder`` (tests/test_model.py),
        arranged for speed: the parts of the memory's and the encoder's first layers
        that read only measurements are computed for all steps at once, the two
        products with h_n share one matrix multiply, and sequences are unbound
        along time once (indexing [:, n] would cost a full-size gradient per step).
        """
        B, T, _ = y.shape
        dy = self.cfg.y_encoding[-1]
        rnn = self.memory.rnn
        w_ih, w_hh, b_ih, b_hh = rnn.weight_ih_l0, rnn.weight_hh_l0, rnn.bias_ih_l0, rnn.bias_hh_l0
        (w_enc, b_enc), *enc_rest = self.encoder.affine_layers()
        width = w_enc.shape[0]
        # Memory input is [phi_y(y_{n-1}), phi_x(x_{n-1})]; encoder input is [phi_y(y_n), h_n].
        gi_y = F.linear(self.phi_y(self.shift(y)), w_ih[:, :dy], b_ih).unbind(1)  # y_{-1} = 0, as in hidden_along
        enc_y = F.linear(self.phi_y(y), w_enc[:, :dy], b_enc).unbind(1)
        w_ih_x = w_ih[:, dy:]
        w_from_h = torch.cat([w_enc[:, dy:], w_hh])  # h_n feeds the encoder at n and the memory at n+1
        b_from_h = torch.cat([torch.zeros_like(b_enc), b_hh])
        eps = torch.randn(B, T, self.n_x, dtype=y.dtype, device=y.device, generator=generator).unbind(1) if sample else None
        state = self.memory.initial_state(B, y)
        gh = b_hh.expand(B, -1)  # W_hh h_{-1} + b_hh with h_{-1} = 0
        x_prev = y.new_zeros(B, self.n_x)
        locs, scales, path, hs = [], [], [], []
        for n in range(T):
            state = self.memory.cell(gi_y[n] + F.linear(self.phi_x(x_prev), w_ih_x), gh, state)
            h = self.memory.hidden(state)
            from_h = torch.addmm(b_from_h, h, w_from_h.t())
            gh = from_h[:, width:]
            z = enc_y[n] + from_h[:, :width]
            for w, b in enc_rest:
                z = F.linear(torch.relu(z), w, b)
            loc, scale = self.encoder.split_output(z)
            x_prev = loc + scale * eps[n] if sample else loc
            locs.append(loc)
            scales.append(scale)
            path.append(x_prev)
            hs.append(h)
        stack = lambda seq: torch.stack(seq, dim=1)  # noqa: E731
        return stack(locs), stack(scales), stack(path), stack(hs)

    def generate(self, y: torch.Tensor | None, batch: int, steps: int, generator: torch.Generator | None = None):
        """Ancestral sampling from the generative model, step by step.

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
            state = self.memory.step(torch.cat([self.phi_y(y_prev), self.phi_x(x_prev)], dim=-1), state)
            h = self.memory.hidden(state)
            x_loc, x_scale = self.prior(h)
            x_n = x_loc + x_scale * torch.randn(x_loc.shape, generator=generator, dtype=like.dtype)
            y_loc, y_scale = self.likelihood_along(x_n, h)
            if y is None:
                y_n = y_loc + y_scale * torch.randn(y_loc.shape, generator=generator, dtype=like.dtype)
            else:
                y_n = y[:, n]
            for k, v in zip(out, (x_n, y_n, x_loc, x_scale, y_loc, y_scale)):
                out[k].append(v)
            x_prev, y_prev = x_n, y_n
        return {k: torch.stack(v, dim=1) for k, v in out.items()}


class Discriminator(nn.Module):
    """Domain classifier phi_disc (paper eq. 12): GRU over the latent sequence, then FNN {128, 1}.

    Returns per-step logits [B, T] of P(source | x_<=n).
    """

    def __init__(self, n_x: int, cfg: ModelConfig):
        super().__init__()
        self.rnn = nn.GRU(n_x, cfg.disc_hidden, batch_first=True)
        self.head = mlp([cfg.disc_hidden, *cfg.disc_fnn, 1], final_activation=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out, _ = self.rnn(x)
        return self.head(out).squeeze(-1)


def domain_bce(logits: torch.Tensor, domain: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy per window, summed over time: logits [B, T], domain [B] (1 source, 0 target)."""
    target = domain[:, None].expand_as(logits)
    return F.binary_cross_entropy_with_logits(logits, target, reduction="none").sum(-1)


class RecurrentRegressor(nn.Module):
    """The baselines (paper III-B): GRU or LSTM with 128 hidden, then FNN {128} to the states."""

    def __init__(self, n_y: int, n_x: int, cfg: ModelConfig, kind: str = "gru"):
        super().__init__()
        cls = nn.GRU if kind == "gru" else nn.LSTM
        self.kind = kind
        self.rnn = cls(n_y, cfg.hidden, batch_first=True)
        self.head = mlp([cfg.hidden, *cfg.baseline_fnn, n_x], final_activation=False)

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        out, _ = self.rnn(y)
        return self.head(out)
