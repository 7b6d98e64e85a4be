"""The fused twin of the two recurrences: the posterior filter (``VRNN.filter``) and
the discriminator's GRU (``Discriminator``).

They compute the function of the plain recursion of ``vrnn.py`` (and ``nn.GRU``),
faster: a training step spends most of its time in the per-step overhead of the
two recurrences, not in arithmetic (docs/benchmarks.md: the arm table trains in
0.64 of the plain recursion's time). The autograd Functions below run the same
equations with a hand-written backward: the forward records no autograd graph and
writes each step into preallocated time-major buffers (``_Scratch``); the backward
propagates only the sequential part step by step and computes every weight
gradient afterwards as one matrix multiply over all steps. The step loops run in
C++ where the memory is a GRU and a compiler is available (``native.py``), in
Python otherwise; both issue the same operations. tests/test_model.py checks the
values and the gradients of both against the plain recursion to float tolerance.
Which of them runs is the backend's (backend.py: ``DSVB_BACKEND=compiled|python|plain``).

This module is long because a forward and its hand-written
backward share the layout of every buffer (which step writes what where, which
buffer is given back when): each Function is kept whole, with the per-cell steps
(GRU, LSTM) it is built from, so that the forward and the backward can be read
side by side.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .backend import current_backend
from .native import native_loops

_aten = torch.ops.aten


def fused_enabled(device: torch.device | str | None = None) -> bool:
    """Whether the fused Functions run for tensors on `device`: the backend is not ``plain``, and the device
    is the CPU (the fused loops are CPU kernels); the plain autograd recursions run otherwise."""
    return current_backend(device).fused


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

#: The compiled loops run blocks of at least this many batch rows, one block per torch thread, and put
#: the blocks' edges on multiples of ROW_ALIGN rows: ATen's vectorised elementwise loops (up to 2 x 16
#: floats a pass) then split a block's elements where they split the whole batch's, so that the blocks
#: round as the whole batch does, whatever the number of threads.
ROWS_PER_THREAD = 32
ROW_ALIGN = 32


def row_blocks(batch: int) -> list[int]:
    """Edges [0, ..., batch] of the row blocks the compiled loops run in parallel: one per torch thread,
    of about equal size (at least ``ROWS_PER_THREAD`` rows each), inner edges on the nearest multiples of
    ``ROW_ALIGN``. [0, batch]: the loop runs whole, each of its calls free to use torch's own threads."""
    blocks = max(1, min(torch.get_num_threads(), batch // ROWS_PER_THREAD))
    inner = {(batch * c // blocks + ROW_ALIGN // 2) // ROW_ALIGN * ROW_ALIGN for c in range(1, blocks)}  # nearest
    return [0, *sorted(e for e in inner if 0 < e < batch), batch]


class _CellSteps:
    """A recurrent cell run one step at a time over [T, B, .] buffers: `buffers` names the scratch
    buffers (and their widths in units of H) the forward keeps for the backward; `h` is an output."""

    gates: int
    buffers: tuple[tuple[str, int], ...]

    def __init__(self, T: int, B: int, H: int, like: torch.Tensor):
        self.H = H
        for name, width in self.buffers:
            setattr(self, name, _SCRATCH.take(like, T, B, width * H))
        self.h = like.new_empty(T, B, H)

    def initial(self, B: int, like: torch.Tensor):
        return like.new_zeros(B, self.H)

    def hidden(self):
        return self.h

    def release(self):
        _SCRATCH.give(*(getattr(self, name) for name, _ in self.buffers))


class _GRUCellSteps(_CellSteps):
    """torch's GRU cell from pre-activations, forward and backward, one step at a time, over [T, B, .] buffers."""

    gates = 3
    buffers = (("rz", 2), ("n", 1), ("diff", 1))

    def __init__(self, T: int, B: int, H: int, like: torch.Tensor):
        super().__init__(T, B, H, like)
        self._drz = like.new_empty(B, 2 * H)

    def forward(self, t: int, gi: torch.Tensor, gh: torch.Tensor, h_prev: torch.Tensor) -> torch.Tensor:
        H = self.H
        rz = torch.sigmoid(gi[:, : 2 * H] + gh[:, : 2 * H], out=self.rz[t])
        n = torch.tanh(torch.addcmul(gi[:, 2 * H :], rz[:, :H], gh[:, 2 * H :]), out=self.n[t])
        diff = torch.sub(h_prev, n, out=self.diff[t])
        return torch.addcmul(n, rz[:, H:], diff, out=self.h[t])  # n + z (h_prev - n)

    def backward(self, t: int, dh: torch.Tensor, gh_n: torch.Tensor, d_gi: torch.Tensor, d_gh: torch.Tensor):
        """dh: total gradient into h_t; gh_n: W_hn h_{t-1} + b_hn. Writes d_gi, d_gh [B, 3H]; returns the direct
        dh_{t-1}."""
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


class _LSTMCellSteps(_CellSteps):
    """torch's LSTM cell from pre-activations (gates i, f, g, o), forward and backward, one step at a time."""

    gates = 4
    buffers = (("act", 4), ("c", 1), ("tc", 1))

    def __init__(self, T: int, B: int, H: int, like: torch.Tensor):
        super().__init__(T, B, H, like)
        self.c0 = like.new_zeros(B, H)
        self.dc = None
        self._dact = like.new_empty(B, 4 * H)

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


_CELLS = {"gru": _GRUCellSteps, "lstm": _LSTMCellSteps}


def _bulk_weight_grad(d_out: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
    """sum_t d_out_t^T inputs_t over [T, B, .] tensors: one matrix multiply (as (inputs^T d_out)^T, the faster
    order)."""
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
    def forward(
        ctx,
        kind,
        n_phi,
        n_enc,
        min_scale,
        py_prev,
        py,
        w_ih_y,
        b_ih,
        w_enc_y,
        b_enc,
        gh0,
        eps,
        w_ih_x,
        w_from_h,
        b_from_h,
        *layers,
    ):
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
                row_blocks(B),
                gi_y,
                enc_y,
                gh0,
                eps if eps is not None else like.new_empty(0),
                eps is not None,
                w_ih_x,
                w_from_h,
                b_from_h,
                [w for w, _ in phi],
                [b for _, b in phi],
                [w for w, _ in enc[:-1]],
                [b for _, b in enc[:-1]],
                *last[0],
                *last[1],
                min_scale,
                cell.rz,
                cell.n,
                cell.diff,
                cell.h,
                phi_act,
                enc_act,
                from_h,
                raw,
                loc,
                scale,
                path,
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
                row_blocks(B),
                g_loc,
                g_scale,
                g_path,
                g_h,
                eps if eps is not None else like.new_empty(0),
                eps is not None,
                raw,
                enc_act,
                [w for w, _ in enc],
                d_out,
                d_enc,
                d_from_h,
                w_from_h,
                from_h,
                gh0,
                cell.rz,
                cell.n,
                cell.diff,
                d_gi,
                d_gh0,
                w_ih_x,
                phi_act,
                [w for w, _ in phi],
                d_phi,
                W,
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
        return (
            None,
            None,
            None,
            None,
            d_py_prev,
            d_py,
            d_w_ih_y,
            d_b_ih,
            d_w_enc_y,
            d_b_enc,
            d_gh0,
            None,
            d_w_ih_x,
            d_w_from_h,
            d_b_from_h,
            *grads,
        )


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
            native.gru_forward(row_blocks(B), gi, w_hh, b_hh, gh_all, cell.rz, cell.n, cell.diff, cell.h)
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
            ctx.native.gru_backward(row_blocks(B), g_out, w_hh, gh_all, cell.rz, cell.n, cell.diff, d_gi, d_gh)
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
        ctx.cell, ctx.gh_all = (
            None,
            None,
        )  # the cell holds this Function's output: no cycle through ctx (see _FusedFilter._release)
        ctx.released = True
        return d_x, d_w_ih, d_w_hh, d_b_ih, d_b_hh


#: Without gradients, batches are run in chunks of this many rows: the Function keeps its backward's
#: buffers ([T, B, gates * H] each) whatever the grad mode, which for the tens of thousands of rows of
#: posterior sampling would take tens of GB. Training and test batches are smaller and run whole.
NO_GRAD_CHUNK = 1024


def fused_filter(vrnn, y: torch.Tensor, sample: bool, generator: torch.Generator | None):
    """``VRNN.filter(y, sample, generator)`` as one ``_FusedFilter`` call: (loc, scale, path, h), each [B, T, .]."""
    B, T, _ = y.shape
    eps = torch.randn(B, T, vrnn.n_x, dtype=y.dtype, device=y.device, generator=generator) if sample else None
    if torch.is_grad_enabled() or B <= NO_GRAD_CHUNK:
        return _fused_filter(vrnn, y, eps)
    parts = [
        _fused_filter(vrnn, y[a : a + NO_GRAD_CHUNK], None if eps is None else eps[a : a + NO_GRAD_CHUNK])
        for a in range(0, B, NO_GRAD_CHUNK)
    ]
    return tuple(torch.cat(p) for p in zip(*parts))


def _fused_filter(vrnn, y: torch.Tensor, eps: torch.Tensor | None):
    B, T, _ = y.shape
    dy = vrnn.cfg.y_encoding[-1]
    rnn = vrnn.memory.rnn
    w_ih, w_hh, b_ih, b_hh = rnn.weight_ih_l0, rnn.weight_hh_l0, rnn.bias_ih_l0, rnn.bias_hh_l0
    (w_enc, b_enc), *enc_rest = vrnn.encoder.affine_layers()
    yt = y.transpose(0, 1)  # time-major [T, B, n_y]
    y_prev = torch.cat([torch.zeros_like(yt[:1]), yt[:-1]])
    w_from_h = torch.cat([w_enc[:, dy:], w_hh])
    b_from_h = torch.cat([torch.zeros_like(b_enc), b_hh])
    eps = eps.transpose(0, 1) if eps is not None else None
    phi = [(m.weight, m.bias) for m in vrnn.phi_x if isinstance(m, nn.Linear)]
    flat = [t for layer in (*phi, *enc_rest) for t in layer]
    out = _FusedFilter.apply(
        vrnn.cfg.rnn,
        len(phi),
        len(enc_rest),
        vrnn.encoder.min_scale,
        vrnn.phi_y(y_prev),
        vrnn.phi_y(yt),
        w_ih[:, :dy],
        b_ih,
        w_enc[:, :dy],
        b_enc,
        b_hh.expand(B, -1),
        eps,
        w_ih[:, dy:].contiguous(),
        w_from_h,
        b_from_h,
        *flat,
    )
    return tuple(o.transpose(0, 1) for o in out)
