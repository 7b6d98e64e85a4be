"""The neural networks of DSVB and of the baselines, named by their role in the paper.

Shapes: ``[batch, time, dim]`` for sequences, ``[batch, dim]`` for one step.
Nothing here reads files or knows about Pyro.
"""

from __future__ import annotations

import os
import time
import warnings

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


# ------------------------------------------------------------------ fused recurrences
# The training step spends most of its time in Python-level per-step overhead of the
# two recurrences (the posterior filter and the discriminator's GRU), not in arithmetic.
# The autograd Functions below run the same equations with a hand-written backward:
# the forward records no autograd graph and writes each step into preallocated
# time-major buffers; the backward propagates only the sequential part step by step
# and computes every weight gradient afterwards as one matrix multiply over all
# steps. tests/test_model.py checks values and gradients against the plain recursion
# in float64. ``DSVB_FUSED=0`` in the environment switches back to the plain code.

FUSED_ENV = "DSVB_FUSED"
_aten = torch.ops.aten


def fused_enabled(device: torch.device | str | None = None) -> bool:
    """False where ``DSVB_FUSED`` is 0/false/no/off, or for tensors on another device than the CPU
    (the fused loops are CPU kernels): the plain autograd recursions are used then."""
    if device is not None and torch.device(device).type != "cpu":
        return False
    return os.environ.get(FUSED_ENV, "1").strip().lower() not in ("0", "false", "no", "off")


NATIVE_ENV = "DSVB_NATIVE"
_NATIVE: dict = {"tried": False, "module": None, "seconds": None, "error": None}


def _env_off(name: str) -> bool:
    return os.environ.get(name, "1").strip().lower() in ("0", "false", "no", "off")


def native_loops():
    """The step loops of the fused Functions compiled from C++ (GRU memory), or None.

    Compiled once with ``torch.utils.cpp_extension.load_inline`` on first use (about
    half a minute; torch caches the build under ``TORCH_EXTENSIONS_DIR``, default
    ~/.cache/torch_extensions, so later processes only load it). None, and the same
    loops run in Python, where ``DSVB_NATIVE=0`` or where compiling fails (no
    compiler): a warning says why. ``native_status()`` reports the time it took.
    """
    if _env_off(NATIVE_ENV):
        return None
    if not _NATIVE["tried"]:
        _NATIVE["tried"] = True
        t0 = time.perf_counter()
        try:
            from torch.utils.cpp_extension import load_inline

            _NATIVE["module"] = load_inline(
                "dsvb_fused_loops", cpp_sources=[_NATIVE_SOURCE], extra_cflags=["-O2"],
                functions=["filter_forward", "filter_backward", "gru_forward", "gru_backward"],
            )
        except Exception as e:  # no compiler, no headers, a failed build: the Python loops run instead
            _NATIVE["error"] = f"{type(e).__name__}: {e}"
            warnings.warn(f"dsvb_pyro: the compiled step loops are unavailable, using the Python loops ({_NATIVE['error'][:300]})")
        _NATIVE["seconds"] = time.perf_counter() - t0
    return _NATIVE["module"]


def native_status() -> dict:
    """{'loaded': bool, 'seconds': time the first native_loops() call took (compile or load), 'error': str | None}."""
    return {"loaded": _NATIVE["module"] is not None, "seconds": _NATIVE["seconds"], "error": _NATIVE["error"]}


class _Scratch:
    """Internal [T, B, .] buffers of the fused Functions, kept for the next call.

    A fresh buffer of several MiB costs a page fault per 4 KiB page on its first write
    (glibc maps it anew each time), which made the per-step writes several times
    slower than the arithmetic. Only buffers that never leave a Function are kept:
    a backward gives back its forward's buffers when it is done with them. At most
    `per_shape` buffers of a shape and `max_bytes` in all are kept.
    """

    def __init__(self, per_shape: int = 4, max_bytes: int = 1 << 30):
        self.per_shape, self.max_bytes = per_shape, max_bytes
        self._free: dict[tuple, list[torch.Tensor]] = {}
        self.bytes = 0

    def take(self, like: torch.Tensor, *shape: int) -> torch.Tensor:
        free = self._free.get((shape, like.dtype, like.device))
        if not free:
            return like.new_empty(shape)
        t = free.pop()
        self.bytes -= t.nbytes
        return t

    def give(self, *tensors: torch.Tensor) -> None:
        for t in tensors:
            free = self._free.setdefault((tuple(t.shape), t.dtype, t.device), [])
            if len(free) < self.per_shape and self.bytes + t.nbytes <= self.max_bytes:
                free.append(t)
                self.bytes += t.nbytes

    def clear(self) -> None:
        self._free.clear()
        self.bytes = 0


_SCRATCH = _Scratch()


class _GRUCellSteps:
    """torch's GRU cell from pre-activations, forward and backward, one step at a time, over [T, B, .] buffers."""

    gates = 3

    def __init__(self, T: int, B: int, H: int, like: torch.Tensor):
        self.H = H
        take = lambda d: _SCRATCH.take(like, T, B, d)  # noqa: E731
        self.rz, self.n, self.diff = take(2 * H), take(H), take(H)
        self.h = like.new_empty(T, B, H)  # an output
        self._drz = like.new_empty(B, 2 * H)

    def initial(self, B: int, like: torch.Tensor):
        return like.new_zeros(B, self.H)

    def forward(self, t: int, gi: torch.Tensor, gh: torch.Tensor, h_prev: torch.Tensor) -> torch.Tensor:
        H = self.H
        rz = torch.sigmoid(gi[:, : 2 * H] + gh[:, : 2 * H], out=self.rz[t])
        n = torch.tanh(torch.addcmul(gi[:, 2 * H :], rz[:, :H], gh[:, 2 * H :]), out=self.n[t])
        diff = torch.sub(h_prev, n, out=self.diff[t])
        return torch.addcmul(n, rz[:, H:], diff, out=self.h[t])  # n + z (h_prev - n)

    def backward(self, t: int, dh: torch.Tensor, gh_n: torch.Tensor, d_gi: torch.Tensor, d_gh: torch.Tensor):
        """dh: total gradient into h_t; gh_n: W_hn h_{t-1} + b_hn. Writes d_gi, d_gh [B, 3H]; returns the direct dh_{t-1}."""
        H = self.H
        rz = self.rz[t]
        z = rz[:, H:]
        carry = dh * z
        dnpre = _aten.tanh_backward(dh - carry, self.n[t])
        drz = self._drz
        torch.mul(dnpre, gh_n, out=drz[:, :H])
        torch.mul(dh, self.diff[t], out=drz[:, H:])
        _aten.sigmoid_backward.grad_input(drz, rz, grad_input=d_gi[:, : 2 * H])
        d_gi[:, 2 * H :].copy_(dnpre)
        d_gh[:, : 2 * H].copy_(d_gi[:, : 2 * H])
        torch.mul(dnpre, rz[:, :H], out=d_gh[:, 2 * H :])
        return carry

    def hidden(self):
        return self.h

    def release(self):
        _SCRATCH.give(self.rz, self.n, self.diff)


class _LSTMCellSteps:
    """torch's LSTM cell from pre-activations (gates i, f, g, o), forward and backward, one step at a time."""

    gates = 4

    def __init__(self, T: int, B: int, H: int, like: torch.Tensor):
        self.H = H
        take = lambda d: _SCRATCH.take(like, T, B, d)  # noqa: E731
        self.act, self.c, self.tc = take(4 * H), take(H), take(H)
        self.h = like.new_empty(T, B, H)  # an output
        self.c0 = like.new_zeros(B, H)
        self.dc = None
        self._dact = like.new_empty(B, 4 * H)

    def initial(self, B: int, like: torch.Tensor):
        return like.new_zeros(B, self.H)

    def forward(self, t: int, gi: torch.Tensor, gh: torch.Tensor, h_prev: torch.Tensor) -> torch.Tensor:
        H = self.H
        pre = gi + gh
        act = torch.sigmoid(pre, out=self.act[t])
        torch.tanh(pre[:, 2 * H : 3 * H], out=act[:, 2 * H : 3 * H])
        c_prev = self.c[t - 1] if t else self.c0
        c = torch.addcmul(act[:, H : 2 * H] * c_prev, act[:, :H], act[:, 2 * H : 3 * H], out=self.c[t])
        return torch.mul(act[:, 3 * H :], torch.tanh(c, out=self.tc[t]), out=self.h[t])

    def backward(self, t: int, dh: torch.Tensor, gh_n, d_gi: torch.Tensor, d_gh: torch.Tensor):
        H = self.H
        act, tc = self.act[t], self.tc[t]
        i, f, g, o = act[:, :H], act[:, H : 2 * H], act[:, 2 * H : 3 * H], act[:, 3 * H :]
        dc = _aten.tanh_backward(dh * o, tc)
        if self.dc is not None:
            dc = dc + self.dc
        c_prev = self.c[t - 1] if t else self.c0
        da = self._dact
        torch.mul(dc, g, out=da[:, :H])
        torch.mul(dc, c_prev, out=da[:, H : 2 * H])
        torch.mul(dh, tc, out=da[:, 3 * H :])
        _aten.sigmoid_backward.grad_input(da, act, grad_input=d_gi)
        torch.mul(dc, i, out=da[:, 2 * H : 3 * H])
        _aten.tanh_backward.grad_input(da[:, 2 * H : 3 * H], g, grad_input=d_gi[:, 2 * H : 3 * H])
        d_gh.copy_(d_gi)
        self.dc = dc * f
        return None

    def hidden(self):
        return self.h

    def release(self):
        _SCRATCH.give(self.act, self.c, self.tc)


_CELLS = {"gru": _GRUCellSteps, "lstm": _LSTMCellSteps}


def _bulk_weight_grad(d_out: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
    """sum_t d_out_t^T inputs_t over [T, B, .] tensors: one matrix multiply (as (inputs^T d_out)^T, the faster order)."""
    return inputs.reshape(-1, inputs.shape[-1]).t().mm(d_out.reshape(-1, d_out.shape[-1])).t()


class _FusedFilter(torch.autograd.Function):
    """VRNN.filter's loop with a hand-written backward.

    Inputs, time-major: py_prev = phi_y(y_{t-1}) and py = phi_y(y_t) [T, B, dy]; the
    measurement columns of the memory's input layer (w_ih_y, b_ih) and of the encoder's
    first layer (w_enc_y, b_enc); gh0 [B, G*H] (b_hh); eps [T, B, n_x] or None; then
    w_ih_x, w_from_h (the encoder's h columns over w_hh), b_from_h, and the (weight, bias)
    pairs of phi_x's layers and of the encoder's layers after the first.
    Outputs loc, scale, path, h [T, B, .].
    """

    @staticmethod
    def forward(ctx, kind, n_phi, n_enc, min_scale, py_prev, py, w_ih_y, b_ih, w_enc_y, b_enc, gh0, eps,
                w_ih_x, w_from_h, b_from_h, *layers):
        T, B, dy = py.shape
        H = w_from_h.shape[1]
        W, G = w_enc_y.shape[0], w_ih_y.shape[0]
        phi = [(layers[2 * k], layers[2 * k + 1]) for k in range(n_phi)]
        enc = [(layers[2 * (n_phi + k)], layers[2 * (n_phi + k) + 1]) for k in range(n_enc)]
        like = py
        take = lambda d: _SCRATCH.take(like, T, B, d)  # noqa: E731
        n_x = (enc[-1][0].shape[0] if enc else W) // 2
        # The measurement parts, for all steps at once.
        gi_y = torch.addmm(b_ih, py_prev.reshape(T * B, dy), w_ih_y.t(), out=take(G).view(T * B, G)).view(T, B, G)
        enc_y = torch.addmm(b_enc, py.reshape(T * B, dy), w_enc_y.t(), out=take(W).view(T * B, W)).view(T, B, W)
        cell = _CELLS[kind](T, B, H, like)
        phi_act = [take(w.shape[0]) for w, _ in phi]  # outputs of phi_x's layers
        enc_act = [take(w.shape[1]) for w, _ in enc]  # inputs of the encoder's later layers
        from_h = take(W + G)  # [encoder part at t, memory part W_hh h_t + b_hh for t + 1]
        raw = take(n_x)  # pre-softplus scale
        loc = like.new_empty(T, B, n_x)
        scale = like.new_empty(T, B, n_x)
        path = like.new_empty(T, B, n_x)
        if enc:  # the last layer as two contiguous halves (loc, raw scale): softplus is slow on a strided half
            w_last, b_last = enc[-1]
            last = ((w_last[:n_x], b_last[:n_x]), (w_last[n_x:], b_last[n_x:]))
        native = native_loops() if kind == "gru" and enc and phi else None
        if native is not None:
            native.filter_forward(
                gi_y, enc_y, gh0, eps if eps is not None else like.new_empty(0), eps is not None, w_ih_x, w_from_h,
                b_from_h, [w for w, _ in phi], [b for _, b in phi], [w for w, _ in enc[:-1]], [b for _, b in enc[:-1]],
                *last[0], *last[1], min_scale, cell.rz, cell.n, cell.diff, cell.h, phi_act, enc_act, from_h, raw,
                loc, scale, path,
            )
        x_prev = like.new_zeros(B, n_x)
        h = cell.initial(B, like)
        gh = gh0
        w_ih_x_t, w_from_h_t = w_ih_x.t(), w_from_h.t()
        for t in range(T if native is None else 0):
            a = x_prev
            for k, (w, b) in enumerate(phi):
                a = torch.relu_(torch.addmm(b, a, w.t(), out=phi_act[k][t]))
            gi = gi_y[t].addmm_(a, w_ih_x_t)  # gi_y and enc_y are not needed after this step
            h = cell.forward(t, gi, gh, h)
            fh = torch.addmm(b_from_h, h, w_from_h_t, out=from_h[t])
            gh = fh[:, W:]
            z = enc_y[t].add_(fh[:, :W])
            if enc:
                for k, (w, b) in enumerate(enc[:-1]):
                    a = torch.clamp_min(z, 0, out=enc_act[k][t])  # relu
                    z = torch.addmm(b, a, w.t())
                a = torch.clamp_min(z, 0, out=enc_act[-1][t])
                lo = torch.addmm(last[0][1], a, last[0][0].t(), out=loc[t])
                ra = torch.addmm(last[1][1], a, last[1][0].t(), out=raw[t])
            else:
                lo, ra = loc[t].copy_(z[:, :n_x]), raw[t].copy_(z[:, n_x:])
            sc = torch.add(F.softplus(ra), min_scale, out=scale[t])
            x_prev = torch.addcmul(lo, sc, eps[t], out=path[t]) if eps is not None else path[t].copy_(lo)
        ctx.n_phi, ctx.n_enc, ctx.n_x, ctx.W = n_phi, n_enc, n_x, W
        ctx.cell, ctx.native = cell, native
        ctx.save_for_backward(py_prev, py, w_ih_y, w_enc_y, gh0, eps, w_ih_x, w_from_h, *layers)
        ctx.buffers = (gi_y, enc_y, phi_act, enc_act, from_h, raw, path)
        ctx.released = False
        if not any(ctx.needs_input_grad):  # no backward to come (inference): nothing is kept
            ctx.buffers, ctx.cell, ctx.released = None, None, True
        return loc, scale, path, cell.hidden()

    @staticmethod
    def _release(ctx):
        gi_y, enc_y, phi_act, enc_act, from_h, raw, _ = ctx.buffers
        ctx.cell.release()
        _SCRATCH.give(gi_y, enc_y, *phi_act, *enc_act, from_h, raw)
        # Drop what ctx holds beyond save_for_backward: `path` and the cell's hidden states are outputs of
        # this Function, and an output held by its own ctx is a reference cycle through autograd that
        # Python's collector cannot see (the memory of every step would stay allocated).
        ctx.buffers, ctx.cell = None, None
        ctx.released = True

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, g_loc, g_scale, g_path, g_h):
        if ctx.released:
            raise RuntimeError("the fused filter's backward runs once (its buffers are reused afterwards)")
        py_prev, py, w_ih_y, w_enc_y, gh0, eps, w_ih_x, w_from_h, *layers = ctx.saved_tensors
        n_phi, n_enc, n_x, W = ctx.n_phi, ctx.n_enc, ctx.n_x, ctx.W
        phi = [(layers[2 * k], layers[2 * k + 1]) for k in range(n_phi)]
        enc = [(layers[2 * (n_phi + k)], layers[2 * (n_phi + k) + 1]) for k in range(n_enc)]
        gi_y, enc_y, phi_act, enc_act, from_h, raw, path = ctx.buffers
        cell = ctx.cell
        T, B, dy = py.shape
        G = from_h.shape[-1] - W
        like = path
        take = lambda d: _SCRATCH.take(like, T, B, d)  # noqa: E731
        d_out = take(2 * n_x)  # [d loc, d raw]
        d_enc = [take(w.shape[0]) for w, _ in enc[:-1]]  # d of each later layer's output but the last
        d_from_h = take(W + G)  # [d z1_t, d gh_{t+1}]
        d_from_h[T - 1, :, W:].zero_()
        d_gi = take(G)
        d_gh0 = like.new_empty(B, G)
        d_phi = [take(w.shape[0]) for w, _ in phi]
        if ctx.native is not None:
            ctx.native.filter_backward(
                g_loc, g_scale, g_path, g_h, eps if eps is not None else like.new_empty(0), eps is not None, raw,
                enc_act, [w for w, _ in enc], d_out, d_enc, d_from_h, w_from_h, from_h, gh0, cell.rz, cell.n,
                cell.diff, d_gi, d_gh0, w_ih_x, phi_act, [w for w, _ in phi], d_phi, W,
            )
        dx = None
        carry = None
        for t in range(T - 1, -1, -1) if ctx.native is None else ():
            dxt = g_path[t] if dx is None else g_path[t] + dx
            torch.add(g_loc[t], dxt, out=d_out[t][:, :n_x])
            dscale = torch.addcmul(g_scale[t], dxt, eps[t]) if eps is not None else g_scale[t]
            _aten.softplus_backward.grad_input(dscale, raw[t], 1.0, 20.0, grad_input=d_out[t][:, n_x:])
            dz = d_out[t]
            for k in range(n_enc - 1, -1, -1):
                target = d_enc[k - 1][t] if k else d_from_h[t][:, :W]
                dz = _aten.threshold_backward.grad_input(dz.mm(enc[k][0]), enc_act[k][t], 0, grad_input=target)
            if not n_enc:
                d_from_h[t][:, :W].copy_(dz)
            base = g_h[t] if carry is None else g_h[t] + carry
            dh = torch.addmm(base, d_from_h[t], w_from_h)
            gh_n = (from_h[t - 1][:, W:] if t else gh0)[:, 2 * cell.H :]
            carry = cell.backward(t, dh, gh_n, d_gi[t], d_from_h[t - 1][:, W:] if t else d_gh0)
            da = d_gi[t].mm(w_ih_x)
            for k in range(n_phi - 1, -1, -1):
                da = _aten.threshold_backward.grad_input(da, phi_act[k][t], 0, grad_input=d_phi[k][t])
                da = da.mm(phi[k][0])
            dx = da
        # Weight gradients, all steps at once.
        grads = []
        x_in = torch.cat([torch.zeros_like(path[:1]), path[:-1]])
        for k in range(n_phi):
            inputs = x_in if k == 0 else phi_act[k - 1]
            grads += [_bulk_weight_grad(d_phi[k], inputs), d_phi[k].sum((0, 1))]
        for k in range(n_enc):
            d_o = d_out if k == n_enc - 1 else d_enc[k]
            grads += [_bulk_weight_grad(d_o, enc_act[k]), d_o.sum((0, 1))]
        d_w_ih_x = _bulk_weight_grad(d_gi, phi_act[-1] if n_phi else x_in)
        d_w_from_h = _bulk_weight_grad(d_from_h, cell.hidden())
        d_b_from_h = d_from_h.sum((0, 1))
        d_z1 = d_from_h[..., :W]
        d_w_ih_y, d_b_ih = _bulk_weight_grad(d_gi, py_prev), d_gi.sum((0, 1))
        d_w_enc_y, d_b_enc = _bulk_weight_grad(d_z1, py), d_z1.sum((0, 1))
        d_py_prev = d_gi.reshape(T * B, G).mm(w_ih_y).view(T, B, dy)
        d_py = d_z1.reshape(T * B, W).mm(w_enc_y).view(T, B, dy)
        _FusedFilter._release(ctx)
        _SCRATCH.give(d_out, *d_enc, d_from_h, d_gi, *d_phi)
        return (None, None, None, None, d_py_prev, d_py, d_w_ih_y, d_b_ih, d_w_enc_y, d_b_enc, d_gh0, None,
                d_w_ih_x, d_w_from_h, d_b_from_h, *grads)


class _FusedGRU(torch.autograd.Function):
    """Hidden states [T, B, H] of a single-layer GRU from zeros over x [T, B, d] (time-major);
    the same equations as ``nn.GRU``, with a hand-written backward."""

    @staticmethod
    def forward(ctx, x, w_ih, w_hh, b_ih, b_hh):
        T, B, d = x.shape
        G, H = w_hh.shape
        cell = _GRUCellSteps(T, B, H, x)
        gi = torch.addmm(b_ih, x.reshape(T * B, d), w_ih.t(), out=_SCRATCH.take(x, T * B, G)).view(T, B, G)
        gh_all = _SCRATCH.take(x, T, B, G)
        gh_all[0].copy_(b_hh.expand(B, -1))  # W_hh h_{-1} + b_hh with h_{-1} = 0
        h = cell.initial(B, x)
        w_t = w_hh.t()
        native = native_loops()
        if native is not None:
            native.gru_forward(gi, w_hh, b_hh, gh_all, cell.rz, cell.n, cell.diff, cell.h)
        for t in range(T) if native is None else ():
            gh = gh_all[t] if t == 0 else torch.addmm(b_hh, h, w_t, out=gh_all[t])
            h = cell.forward(t, gi[t], gh, h)
        ctx.released = not any(ctx.needs_input_grad)
        if ctx.released:  # no backward to come (inference): nothing is kept
            return cell.hidden()
        _SCRATCH.give(gi.view(T * B, G))
        ctx.cell, ctx.gh_all, ctx.native = cell, gh_all, native
        ctx.save_for_backward(x, w_ih, w_hh)
        return cell.hidden()

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, g_out):
        if ctx.released:
            raise RuntimeError("the fused GRU's backward runs once (its buffers are reused afterwards)")
        x, w_ih, w_hh = ctx.saved_tensors
        cell, gh_all = ctx.cell, ctx.gh_all
        T, B, G = gh_all.shape
        H = cell.H
        d_gi = _SCRATCH.take(gh_all, T, B, G)
        d_gh = _SCRATCH.take(gh_all, T, B, G)
        if ctx.native is not None:
            ctx.native.gru_backward(g_out, w_hh, gh_all, cell.rz, cell.n, cell.diff, d_gi, d_gh)
        carry = None
        for t in range(T - 1, -1, -1) if ctx.native is None else ():
            base = g_out[t] if carry is None else g_out[t] + carry
            dh = base if t == T - 1 else torch.addmm(base, d_gh[t + 1], w_hh)
            carry = cell.backward(t, dh, gh_all[t][:, 2 * H :], d_gi[t], d_gh[t])
        need = ctx.needs_input_grad
        d_x = d_gi.view(T * B, G).mm(w_ih).view(T, B, -1) if need[0] else None
        d_w_ih = _bulk_weight_grad(d_gi, x) if need[1] else None
        d_w_hh = _bulk_weight_grad(d_gh[1:], cell.hidden()[:-1]) if need[2] else None
        d_b_ih = d_gi.sum((0, 1)) if need[3] else None
        d_b_hh = d_gh.sum((0, 1)) if need[4] else None
        cell.release()
        _SCRATCH.give(gh_all, d_gi, d_gh)
        ctx.cell, ctx.gh_all = None, None  # the cell holds this Function's output: no cycle through ctx (see _FusedFilter._release)
        ctx.released = True
        return d_x, d_w_ih, d_w_hh, d_b_ih, d_b_hh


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

    def filter(self, y: torch.Tensor, sample: bool = True, generator: torch.Generator | None = None,
               fused: bool | None = None):
        """Run the posterior q(x_n | y_<=n, x_<n) (paper eq. 10c) step by step along y [B, T, n_y].

        Each x_n is drawn by reparameterisation (`sample=True`) or set to the encoder
        mean (`sample=False`: the paper's test-time rule) and fed back into the memory.
        Returns (loc, scale, path, h), each [B, T, .].

        Same function as stepping ``memory.step`` and ``encoder`` (tests/test_model.py),
        arranged for speed: the parts of the memory's and the encoder's first layers
        that read only measurements are computed for all steps at once, the two
        products with h_n share one matrix multiply, and sequences are unbound
        along time once (indexing [:, n] would cost a full-size gradient per step).

        `fused` (default: on unless ``DSVB_FUSED=0``) runs the loop as one autograd
        Function with a hand-written backward (``_FusedFilter``); ``fused=False`` is the
        plain autograd recursion below, which ``dsvb.reference_loss`` uses. Both draw
        the same noise, so they give the same path for the same generator state.
        """
        if fused is None:
            fused = fused_enabled(y.device)
        if fused:
            return self._filter_fused(y, sample, generator)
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

    def _filter_fused(self, y: torch.Tensor, sample: bool, generator: torch.Generator | None):
        B, T, _ = y.shape
        dy = self.cfg.y_encoding[-1]
        rnn = self.memory.rnn
        w_ih, w_hh, b_ih, b_hh = rnn.weight_ih_l0, rnn.weight_hh_l0, rnn.bias_ih_l0, rnn.bias_hh_l0
        (w_enc, b_enc), *enc_rest = self.encoder.affine_layers()
        yt = y.transpose(0, 1)  # time-major [T, B, n_y]
        y_prev = torch.cat([torch.zeros_like(yt[:1]), yt[:-1]])
        w_from_h = torch.cat([w_enc[:, dy:], w_hh])
        b_from_h = torch.cat([torch.zeros_like(b_enc), b_hh])
        eps = torch.randn(B, T, self.n_x, dtype=y.dtype, device=y.device, generator=generator).transpose(0, 1) if sample else None
        phi = [(m.weight, m.bias) for m in self.phi_x if isinstance(m, nn.Linear)]
        flat = [t for layer in (*phi, *enc_rest) for t in layer]
        out = _FusedFilter.apply(self.cfg.rnn, len(phi), len(enc_rest), self.encoder.min_scale,
                                 self.phi_y(y_prev), self.phi_y(yt), w_ih[:, :dy], b_ih, w_enc[:, :dy], b_enc,
                                 b_hh.expand(B, -1), eps, w_ih[:, dy:].contiguous(), w_from_h, b_from_h, *flat)
        return tuple(o.transpose(0, 1) for o in out)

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

    def forward(self, x: torch.Tensor, fused: bool | None = None) -> torch.Tensor:
        """`fused` (default: on unless ``DSVB_FUSED=0``): the GRU as ``_FusedGRU``, else ``nn.GRU``."""
        if fused is None:
            fused = fused_enabled(x.device)
        if fused:
            r = self.rnn
            xt = x.transpose(0, 1).contiguous()
            out = _FusedGRU.apply(xt, r.weight_ih_l0, r.weight_hh_l0, r.bias_ih_l0, r.bias_hh_l0).transpose(0, 1)
        else:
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


_NATIVE_SOURCE = r"""
// The step loops of _FusedFilter and _FusedGRU (GRU memory), the same ATen calls as their Python loops.
#include <torch/extension.h>
#include <vector>

using at::Tensor;

namespace {

void gru_cell_forward(int64_t t, const Tensor& gi, const Tensor& gh, const Tensor& h_prev, const Tensor& rz_all,
                      const Tensor& n_all, const Tensor& diff_all, const Tensor& h_all, int64_t H) {
  Tensor rz = rz_all.select(0, t), n = n_all.select(0, t), diff = diff_all.select(0, t), h = h_all.select(0, t);
  at::sigmoid_out(rz, gi.narrow(1, 0, 2 * H) + gh.narrow(1, 0, 2 * H));
  at::tanh_out(n, at::addcmul(gi.narrow(1, 2 * H, H), rz.narrow(1, 0, H), gh.narrow(1, 2 * H, H)));
  at::sub_out(diff, h_prev, n);
  at::addcmul_out(h, n, rz.narrow(1, H, H), diff);
}

Tensor gru_cell_backward(int64_t t, const Tensor& dh, const Tensor& gh_n, const Tensor& d_gi, const Tensor& d_gh,
                         const Tensor& rz_all, const Tensor& n_all, const Tensor& diff_all, Tensor& drz, int64_t H) {
  Tensor rz = rz_all.select(0, t);
  Tensor carry = dh * rz.narrow(1, H, H);
  Tensor dnpre = at::tanh_backward(dh - carry, n_all.select(0, t));
  Tensor dr = drz.narrow(1, 0, H), dzg = drz.narrow(1, H, H);
  at::mul_out(dr, dnpre, gh_n);
  at::mul_out(dzg, dh, diff_all.select(0, t));
  Tensor gi_rz = d_gi.narrow(1, 0, 2 * H);
  at::sigmoid_backward_out(gi_rz, drz, rz);
  d_gi.narrow(1, 2 * H, H).copy_(dnpre);
  d_gh.narrow(1, 0, 2 * H).copy_(gi_rz);
  Tensor gh_nn = d_gh.narrow(1, 2 * H, H);
  at::mul_out(gh_nn, dnpre, rz.narrow(1, 0, H));
  return carry;
}

}  // namespace

void filter_forward(const Tensor& gi_y, const Tensor& enc_y, const Tensor& gh0, const Tensor& eps, bool sample,
                    const Tensor& w_ih_x, const Tensor& w_from_h, const Tensor& b_from_h,
                    const std::vector<Tensor>& phi_w, const std::vector<Tensor>& phi_b,
                    const std::vector<Tensor>& enc_w, const std::vector<Tensor>& enc_b,
                    const Tensor& w_loc, const Tensor& b_loc, const Tensor& w_raw, const Tensor& b_raw, double min_scale,
                    const Tensor& rz, const Tensor& nb, const Tensor& diff, const Tensor& hb,
                    const std::vector<Tensor>& phi_act, const std::vector<Tensor>& enc_act, const Tensor& from_h,
                    const Tensor& raw, const Tensor& loc, const Tensor& scale, const Tensor& path) {
  const int64_t T = gi_y.size(0), B = gi_y.size(1), G = gi_y.size(2), W = enc_y.size(2);
  const int64_t H = w_from_h.size(1), n_x = loc.size(2);
  Tensor x_prev = at::zeros({B, n_x}, loc.options());
  Tensor h = at::zeros({B, H}, loc.options());
  Tensor gh = gh0;
  Tensor w_ih_x_t = w_ih_x.t(), w_from_h_t = w_from_h.t(), w_loc_t = w_loc.t(), w_raw_t = w_raw.t();
  for (int64_t t = 0; t < T; ++t) {
    Tensor a = x_prev;
    for (size_t k = 0; k < phi_w.size(); ++k) {
      Tensor o = phi_act[k].select(0, t);
      at::addmm_out(o, phi_b[k], a, phi_w[k].t());
      o.relu_();
      a = o;
    }
    Tensor gi = gi_y.select(0, t);
    gi.addmm_(a, w_ih_x_t);
    gru_cell_forward(t, gi, gh, h, rz, nb, diff, hb, H);
    h = hb.select(0, t);
    Tensor fh = from_h.select(0, t);
    at::addmm_out(fh, b_from_h, h, w_from_h_t);
    gh = fh.narrow(1, W, G);
    Tensor z = enc_y.select(0, t);
    z.add_(fh.narrow(1, 0, W));
    for (size_t k = 0; k < enc_w.size(); ++k) {
      Tensor o = enc_act[k].select(0, t);
      at::clamp_min_out(o, z, 0);
      z = at::addmm(enc_b[k], o, enc_w[k].t());
    }
    Tensor al = enc_act.back().select(0, t);
    at::clamp_min_out(al, z, 0);
    Tensor lo = loc.select(0, t), ra = raw.select(0, t), sc = scale.select(0, t), p = path.select(0, t);
    at::addmm_out(lo, b_loc, al, w_loc_t);
    at::addmm_out(ra, b_raw, al, w_raw_t);
    at::add_out(sc, at::softplus(ra, 1, 20), at::scalar_tensor(min_scale, sc.options()));
    if (sample) at::addcmul_out(p, lo, sc, eps.select(0, t));
    else p.copy_(lo);
    x_prev = p;
  }
}

void filter_backward(const Tensor& g_loc, const Tensor& g_scale, const Tensor& g_path, const Tensor& g_h,
                     const Tensor& eps, bool sample, const Tensor& raw, const std::vector<Tensor>& enc_act,
                     const std::vector<Tensor>& enc_w_all, const Tensor& d_out, const std::vector<Tensor>& d_enc,
                     const Tensor& d_from_h, const Tensor& w_from_h, const Tensor& from_h, const Tensor& gh0,
                     const Tensor& rz, const Tensor& nb, const Tensor& diff, const Tensor& d_gi, const Tensor& d_gh0,
                     const Tensor& w_ih_x, const std::vector<Tensor>& phi_act, const std::vector<Tensor>& phi_w,
                     const std::vector<Tensor>& d_phi, int64_t W) {
  const int64_t T = d_out.size(0), B = d_out.size(1), n_x = d_out.size(2) / 2;
  const int64_t H = w_from_h.size(1), G = d_gi.size(2);
  const int64_t n_enc = enc_w_all.size(), n_phi = phi_w.size();
  Tensor drz = at::empty({B, 2 * H}, d_out.options());
  Tensor dx, carry;
  for (int64_t t = T - 1; t >= 0; --t) {
    Tensor dxt = dx.defined() ? g_path.select(0, t) + dx : g_path.select(0, t);
    Tensor d_out_t = d_out.select(0, t);
    Tensor dl = d_out_t.narrow(1, 0, n_x), dr = d_out_t.narrow(1, n_x, n_x);
    at::add_out(dl, g_loc.select(0, t), dxt);
    Tensor dscale = sample ? at::addcmul(g_scale.select(0, t), dxt, eps.select(0, t)) : g_scale.select(0, t);
    at::softplus_backward_out(dr, dscale, raw.select(0, t), 1, 20);
    Tensor dz = d_out_t;
    Tensor d_from_h_t = d_from_h.select(0, t);
    for (int64_t k = n_enc - 1; k >= 0; --k) {
      Tensor target = k ? d_enc[k - 1].select(0, t) : d_from_h_t.narrow(1, 0, W);
      at::threshold_backward_out(target, at::mm(dz, enc_w_all[k]), enc_act[k].select(0, t), 0);
      dz = target;
    }
    Tensor base = carry.defined() ? g_h.select(0, t) + carry : g_h.select(0, t);
    Tensor dh = at::addmm(base, d_from_h_t, w_from_h);
    Tensor gh_n = (t ? from_h.select(0, t - 1).narrow(1, W, G) : gh0).narrow(1, 2 * H, H);
    Tensor d_gh_t = t ? d_from_h.select(0, t - 1).narrow(1, W, G) : d_gh0;
    carry = gru_cell_backward(t, dh, gh_n, d_gi.select(0, t), d_gh_t, rz, nb, diff, drz, H);
    Tensor da = at::mm(d_gi.select(0, t), w_ih_x);
    for (int64_t k = n_phi - 1; k >= 0; --k) {
      Tensor tg = d_phi[k].select(0, t);
      at::threshold_backward_out(tg, da, phi_act[k].select(0, t), 0);
      da = at::mm(tg, phi_w[k]);
    }
    dx = da;
  }
}

void gru_forward(const Tensor& gi, const Tensor& w_hh, const Tensor& b_hh, const Tensor& gh_all,
                 const Tensor& rz, const Tensor& nb, const Tensor& diff, const Tensor& hb) {
  const int64_t T = gi.size(0), B = gi.size(1), H = w_hh.size(1);
  Tensor h = at::zeros({B, H}, gi.options());
  Tensor w_t = w_hh.t();
  for (int64_t t = 0; t < T; ++t) {
    Tensor gh = gh_all.select(0, t);
    if (t) at::addmm_out(gh, b_hh, h, w_t);
    gru_cell_forward(t, gi.select(0, t), gh, h, rz, nb, diff, hb, H);
    h = hb.select(0, t);
  }
}

void gru_backward(const Tensor& g_out, const Tensor& w_hh, const Tensor& gh_all, const Tensor& rz, const Tensor& nb,
                  const Tensor& diff, const Tensor& d_gi, const Tensor& d_gh) {
  const int64_t T = gh_all.size(0), B = gh_all.size(1), H = w_hh.size(1);
  Tensor drz = at::empty({B, 2 * H}, gh_all.options());
  Tensor carry;
  for (int64_t t = T - 1; t >= 0; --t) {
    Tensor base = carry.defined() ? g_out.select(0, t) + carry : g_out.select(0, t);
    Tensor dh = t == T - 1 ? base : at::addmm(base, d_gh.select(0, t + 1), w_hh);
    carry = gru_cell_backward(t, dh, gh_all.select(0, t).narrow(1, 2 * H, H), d_gi.select(0, t), d_gh.select(0, t),
                              rz, nb, diff, drz, H);
  }
}
"""
