"""What the fused loops' per-call cost is: the discriminator's GRU loops written on raw pointers.

    python benchmarks/raw_loop_probe.py [--threads 2] [--repeats 20] [--batch 128] [--seq 100]

The fused Functions (models/fused.py, models/native.py) issue per step and row block the same
small ATen calls as the plain recursion: views of the step's rows, an `addmm` that first copies
its bias into its output, and several elementwise calls, which is why they reproduce the
documented training runs digit for digit. This probe writes the loops of one of them, the
discriminator's GRU (`_FusedGRU`, paper sizes: 22 inputs, 128 hidden), without those calls: one
BLAS `sgemm` per step product on raw pointers, and the bias, the gates and the activations (or
their derivatives) in one vectorised pass per step (ATen's `Vectorized`, the same SLEEF
functions as ATen's kernels, in another order). It times the forward and backward of both, in
one process, alternating, medians, and says how close each is to `nn.GRU` in float64. The probe
is float32 on x86-64 with MKL's `sgemm_` only; training does not use it.

The last line is `ratio raw/fused GRU forward+backward: X.XX`.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

_SOURCE = r"""
#include <torch/extension.h>
#include <ATen/Parallel.h>
#include <ATen/cpu/vec/vec.h>
#include <algorithm>
#include <vector>

using at::Tensor;
using Vec = at::vec::Vectorized<float>;

extern "C" void sgemm_(const char*, const char*, const int*, const int*, const int*, const float*, const float*,
                       const int*, const float*, const int*, const float*, float*, const int*);

// Column-major BLAS on row-major buffers: C^T = op(A)^T-style calls, see the two uses below.
static void gemm(char ta, char tb, int m, int n, int k, float alpha, const float* a, int lda, const float* b, int ldb,
                 float beta, float* c, int ldc) {
  sgemm_(&ta, &tb, &m, &n, &k, &alpha, a, &lda, b, &ldb, &beta, c, &ldc);
}

static inline Vec sigmoid(Vec x) { return (Vec(1.f) + (Vec(0.f) - x).exp()).reciprocal(); }

template <class F>
static void over_rows(const std::vector<int64_t>& edges, const F& body) {
  at::parallel_for(0, static_cast<int64_t>(edges.size()) - 1, 1, [&](int64_t c0, int64_t c1) {
    for (int64_t c = c0; c < c1; ++c) body(edges[c], edges[c + 1] - edges[c]);
  });
}

// gi [T, B, 3H] = x W_ih^T + b_ih; writes gh [T, B, 3H] = W_hh h_{t-1} + b_hh, rz [T, B, 2H], n, diff, h [T, B, H].
void forward(const std::vector<int64_t>& edges, Tensor gi, Tensor w_hh, Tensor b_hh, Tensor gh, Tensor rz, Tensor n,
             Tensor diff, Tensor h) {
  const int64_t T = gi.size(0), B = gi.size(1), G = gi.size(2), H = G / 3;
  const float *GI = gi.data_ptr<float>(), *W = w_hh.data_ptr<float>(), *BH = b_hh.data_ptr<float>();
  float *GH = gh.data_ptr<float>(), *RZ = rz.data_ptr<float>(), *N = n.data_ptr<float>(), *D = diff.data_ptr<float>();
  float* HS = h.data_ptr<float>();
  over_rows(edges, [&](int64_t b0, int64_t nb) {
    std::vector<float> zeros(nb * H, 0.f);
    for (int64_t t = 0; t < T; ++t) {
      float* gh_t = GH + (t * B + b0) * G;
      const float* h_prev = t ? HS + ((t - 1) * B + b0) * H : zeros.data();
      if (t) gemm('T', 'N', G, nb, H, 1.f, W, H, h_prev, H, 0.f, gh_t, G);  // rows of h_{t-1} W_hh^T
      else std::fill(gh_t, gh_t + nb * G, 0.f);
      for (int64_t i = 0; i < nb; ++i) {
        const int64_t row = t * B + b0 + i;
        float *g = gh_t + i * G, *r = RZ + row * 2 * H, *nn = N + row * H, *d = D + row * H, *hh = HS + row * H;
        const float *x = GI + row * G, *hp = h_prev + i * H;
        for (int64_t j = 0; j < 2 * H; j += Vec::size()) {
          Vec gj = Vec::loadu(g + j) + Vec::loadu(BH + j);
          gj.store(g + j);
          sigmoid(Vec::loadu(x + j) + gj).store(r + j);
        }
        for (int64_t j = 0; j < H; j += Vec::size()) {
          Vec gn = Vec::loadu(g + 2 * H + j) + Vec::loadu(BH + 2 * H + j);
          gn.store(g + 2 * H + j);
          Vec nv = (Vec::loadu(x + 2 * H + j) + Vec::loadu(r + j) * gn).tanh();
          nv.store(nn + j);
          Vec dv = Vec::loadu(hp + j) - nv;
          dv.store(d + j);
          (nv + Vec::loadu(r + H + j) * dv).store(hh + j);
        }
      }
    }
  });
}

// g_out [T, B, H]: the gradient into every h_t; writes d_gi, d_gh [T, B, 3H].
void backward(const std::vector<int64_t>& edges, Tensor g_out, Tensor w_hh, Tensor gh, Tensor rz, Tensor n, Tensor diff,
              Tensor d_gi, Tensor d_gh) {
  const int64_t T = g_out.size(0), B = g_out.size(1), H = g_out.size(2), G = 3 * H;
  const float *GO = g_out.data_ptr<float>(), *W = w_hh.data_ptr<float>(), *GH = gh.data_ptr<float>();
  const float *RZ = rz.data_ptr<float>(), *N = n.data_ptr<float>(), *D = diff.data_ptr<float>();
  float *DGI = d_gi.data_ptr<float>(), *DGH = d_gh.data_ptr<float>();
  over_rows(edges, [&](int64_t b0, int64_t nb) {
    std::vector<float> dh(nb * H), carry(nb * H, 0.f);
    for (int64_t t = T - 1; t >= 0; --t) {
      const float* go = GO + (t * B + b0) * H;
      for (int64_t k = 0; k < nb * H; ++k) dh[k] = go[k] + carry[k];
      if (t < T - 1) gemm('N', 'N', H, nb, G, 1.f, W, H, DGH + ((t + 1) * B + b0) * G, G, 1.f, dh.data(), H);  // += d_gh_{t+1} W_hh
      for (int64_t i = 0; i < nb; ++i) {
        const int64_t row = t * B + b0 + i;
        const float *r = RZ + row * 2 * H, *nn = N + row * H, *d = D + row * H, *g = GH + row * G;
        float *dgi = DGI + row * G, *dgh = DGH + row * G, *dhi = dh.data() + i * H, *ca = carry.data() + i * H;
        for (int64_t j = 0; j < H; j += Vec::size()) {
          Vec dv = Vec::loadu(dhi + j), z = Vec::loadu(r + H + j), rv = Vec::loadu(r + j), nv = Vec::loadu(nn + j);
          Vec cr = dv * z;
          cr.store(ca + j);
          Vec dn = (dv - cr) * (Vec(1.f) - nv * nv);
          Vec dr = dn * Vec::loadu(g + 2 * H + j) * rv * (Vec(1.f) - rv);
          Vec dz = dv * Vec::loadu(d + j) * z * (Vec(1.f) - z);
          dr.store(dgi + j), dz.store(dgi + H + j), dn.store(dgi + 2 * H + j);
          dr.store(dgh + j), dz.store(dgh + H + j), (dn * rv).store(dgh + 2 * H + j);
        }
      }
    }
  });
}
"""


def _build():
    """The probe's loops, compiled for this CPU's vector width (ATen's AVX-512 or AVX2 `Vectorized`)."""
    from torch.utils.cpp_extension import load_inline

    with open("/proc/cpuinfo") as f:
        avx512 = " avx512f " in f.read()
    flags = (["-DCPU_CAPABILITY_AVX512", "-DCPU_CAPABILITY=AVX512", "-mavx512f", "-mavx512bw", "-mavx512vl", "-mavx512dq"]
             if avx512 else ["-DCPU_CAPABILITY_AVX2", "-DCPU_CAPABILITY=AVX2", "-mavx2"])
    return load_inline("dsvb_raw_loop_probe", cpp_sources=[_SOURCE], functions=["forward", "backward"],
                       extra_cflags=["-O3", "-fopenmp", "-mfma", *flags], extra_ldflags=["-fopenmp"])


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--seq", type=int, default=100)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    from dsvb_pyro.models.fused import _FusedGRU, row_blocks
    from dsvb_pyro.models.native import native_loops

    if native_loops() is None:
        p.error("the compiled step loops of the fused path are unavailable (DSVB_NATIVE=0 or no compiler)")
    t0 = time.perf_counter()
    raw = _build()
    build_s = time.perf_counter() - t0
    torch.manual_seed(0)
    T, B, d, H = a.seq, a.batch, 22, 128
    G = 3 * H
    rnn = torch.nn.GRU(d, H)
    w_ih, w_hh, b_ih, b_hh = (w.detach() for w in rnn.parameters())
    x = torch.randn(T, B, d)
    g_out = torch.randn(T, B, H) * 1e-3
    buf = {k: torch.empty(T, B, w) for k, w in (("gh", G), ("rz", 2 * H), ("n", H), ("diff", H), ("h", H), ("d_gi", G), ("d_gh", G))}

    def fused():  # _FusedGRU forward and backward, its weight gradients included
        xs = x.clone().requires_grad_()
        ws = [w.clone().requires_grad_() for w in (w_ih, w_hh, b_ih, b_hh)]
        h = _FusedGRU.apply(xs, *ws)
        h.backward(g_out)
        return h.detach(), xs.grad, ws[1].grad

    def raw_loops():  # the same products around the loops, the loops on raw pointers
        gi = torch.addmm(b_ih, x.reshape(T * B, d), w_ih.t()).view(T, B, G)
        edges = row_blocks(B)
        raw.forward(edges, gi, w_hh, b_hh, buf["gh"], buf["rz"], buf["n"], buf["diff"], buf["h"])
        raw.backward(edges, g_out, w_hh, buf["gh"], buf["rz"], buf["n"], buf["diff"], buf["d_gi"], buf["d_gh"])
        d_gi, d_gh, h = buf["d_gi"], buf["d_gh"], buf["h"]
        d_x = d_gi.view(T * B, G).mm(w_ih).view(T, B, d)
        d_w_hh = h[:-1].reshape(-1, H).t().mm(d_gh[1:].reshape(-1, G)).t()
        d_w_ih = x.reshape(-1, d).t().mm(d_gi.reshape(-1, G)).t()
        d_b_ih, d_b_hh = d_gi.sum((0, 1)), d_gh.sum((0, 1))  # noqa: F841 (computed as the fused backward does)
        return h.clone(), d_x, d_w_hh

    with torch.no_grad():  # the float64 reference: nn.GRU
        r64 = torch.nn.GRU(d, H).double()
        for q, w in zip(r64.parameters(), rnn.parameters()):
            q.copy_(w.double())
        h64, _ = r64(x.double())
    runs = {"fused": fused, "raw": raw_loops}
    out = {k: f() for k, f in runs.items()}
    err = {k: (o[0].double() - h64).abs().max().item() for k, o in out.items()}
    grad_gap = max(((u - v).abs().max() / u.abs().max()).item() for u, v in zip(out["fused"][1:], out["raw"][1:]))
    for f in runs.values():
        f()
    times = {k: [] for k in runs}
    for _ in range(a.repeats):
        for k, f in runs.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"discriminator GRU, sequence {T}, batch {B}, {d} inputs, {H} hidden, {torch.get_num_threads()} threads, "
          f"{len(row_blocks(B)) - 1} row blocks; {a.repeats} alternating repeats; probe built in {build_s:.1f} s")
    names = {"fused": "fused Function (_FusedGRU)", "raw": "raw-pointer loops"}
    for k in runs:
        print(f"{names[k]:>27}: forward+backward median {med[k] * 1e3:.1f} ms; "
              f"hidden states vs float64 nn.GRU: max |error| {err[k]:.1e}")
    print(f"gradients (inputs, W_hh), raw against fused: max |difference| / max |gradient| {grad_gap:.1e}")
    print(f"ratio raw/fused GRU forward+backward: {med['raw'] / med['fused']:.2f}")


if __name__ == "__main__":
    main()
