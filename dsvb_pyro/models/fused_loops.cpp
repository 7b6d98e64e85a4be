// The step loops of _FusedFilter and _FusedGRU (GRU memory), the same ATen calls as their Python loops.
//
// Each loop runs over blocks of batch rows, one block per thread (`blocks`: their edges, chosen in
// fused.py; each block runs through the same function as one block): the rows of a recurrence never
// meet, and a block of rows of a [T, B, .] buffer at step t is contiguous, so every call of the loop
// body is the same ATen call on fewer rows. Small per-step products and elementwise calls scale far
// better this way than split inside each call (an elementwise call on a [128, 128] step is below
// ATen's grain and runs on one thread anyway).
#include <torch/extension.h>
#include <ATen/Parallel.h>
#include <ATen/ThreadLocalState.h>
#include <vector>

using at::Tensor;

namespace {

// body(b0, nb) for each row block [edges[c], edges[c + 1]) of the batch, the blocks in parallel.
template <class F>
void over_rows(const std::vector<int64_t>& edges, const F& body) {
  const int64_t blocks = static_cast<int64_t>(edges.size()) - 1;
  const at::ThreadLocalState caller;  // grad mode and the like are per thread: the workers take the caller's
  at::parallel_for(0, blocks, 1, [&](int64_t c0, int64_t c1) {
    at::ThreadLocalStateGuard guard(caller);
    for (int64_t c = c0; c < c1; ++c) body(edges[c], edges[c + 1] - edges[c]);
  });
}

// Rows [b0, b0 + nb) of time-major [T, B, .] buffers (dim 1) or of [B, .] tensors (dim 0).
Tensor rows(const Tensor& x, int64_t dim, int64_t b0, int64_t nb) { return x.numel() ? x.narrow(dim, b0, nb) : x; }
std::vector<Tensor> rows(const std::vector<Tensor>& xs, int64_t dim, int64_t b0, int64_t nb) {
  std::vector<Tensor> out;
  out.reserve(xs.size());
  for (const auto& x : xs) out.push_back(rows(x, dim, b0, nb));
  return out;
}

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

void filter_forward(const std::vector<int64_t>& blocks, const Tensor& gi_y, const Tensor& enc_y, const Tensor& gh0,
                    const Tensor& eps,
                    bool sample, const Tensor& w_ih_x, const Tensor& w_from_h, const Tensor& b_from_h,
                    const std::vector<Tensor>& phi_w, const std::vector<Tensor>& phi_b,
                    const std::vector<Tensor>& enc_w, const std::vector<Tensor>& enc_b,
                    const Tensor& w_loc, const Tensor& b_loc, const Tensor& w_raw, const Tensor& b_raw,
                    double min_scale,
                    const Tensor& rz, const Tensor& nb, const Tensor& diff, const Tensor& hb,
                    const std::vector<Tensor>& phi_act, const std::vector<Tensor>& enc_act, const Tensor& from_h,
                    const Tensor& raw, const Tensor& loc, const Tensor& scale, const Tensor& path) {
  if (blocks.size() > 2) {  // each block through this same function, on its rows alone
    over_rows(blocks, [&](int64_t b0, int64_t n) {
      auto r = [&](const Tensor& x) { return rows(x, 1, b0, n); };
      filter_forward({0, n}, r(gi_y), r(enc_y), rows(gh0, 0, b0, n), r(eps), sample, w_ih_x, w_from_h, b_from_h, phi_w,
                     phi_b, enc_w, enc_b, w_loc, b_loc, w_raw, b_raw, min_scale, r(rz), r(nb), r(diff), r(hb),
                     rows(phi_act, 1, b0, n), rows(enc_act, 1, b0, n), r(from_h), r(raw), r(loc), r(scale), r(path));
    });
    return;
  }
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

void filter_backward(const std::vector<int64_t>& blocks, const Tensor& g_loc, const Tensor& g_scale,
                     const Tensor& g_path, const Tensor& g_h,
                     const Tensor& eps, bool sample, const Tensor& raw, const std::vector<Tensor>& enc_act,
                     const std::vector<Tensor>& enc_w_all, const Tensor& d_out, const std::vector<Tensor>& d_enc,
                     const Tensor& d_from_h, const Tensor& w_from_h, const Tensor& from_h, const Tensor& gh0,
                     const Tensor& rz, const Tensor& nb, const Tensor& diff, const Tensor& d_gi, const Tensor& d_gh0,
                     const Tensor& w_ih_x, const std::vector<Tensor>& phi_act, const std::vector<Tensor>& phi_w,
                     const std::vector<Tensor>& d_phi, int64_t W) {
  if (blocks.size() > 2) {  // each block through this same function, on its rows alone
    over_rows(blocks, [&](int64_t b0, int64_t n) {
      auto r = [&](const Tensor& x) { return rows(x, 1, b0, n); };
      filter_backward({0, n}, r(g_loc), r(g_scale), r(g_path), r(g_h), r(eps), sample, r(raw), rows(enc_act, 1, b0, n),
                      enc_w_all, r(d_out), rows(d_enc, 1, b0, n), r(d_from_h), w_from_h, r(from_h),
                      rows(gh0, 0, b0, n), r(rz), r(nb), r(diff), r(d_gi), rows(d_gh0, 0, b0, n), w_ih_x,
                      rows(phi_act, 1, b0, n), phi_w, rows(d_phi, 1, b0, n), W);
    });
    return;
  }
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

void gru_forward(const std::vector<int64_t>& blocks, const Tensor& gi, const Tensor& w_hh, const Tensor& b_hh,
                 const Tensor& gh_all,
                 const Tensor& rz, const Tensor& nb, const Tensor& diff, const Tensor& hb) {
  if (blocks.size() > 2) {  // each block through this same function, on its rows alone
    over_rows(blocks, [&](int64_t b0, int64_t n) {
      auto r = [&](const Tensor& x) { return rows(x, 1, b0, n); };
      gru_forward({0, n}, r(gi), w_hh, b_hh, r(gh_all), r(rz), r(nb), r(diff), r(hb));
    });
    return;
  }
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

void gru_backward(const std::vector<int64_t>& blocks, const Tensor& g_out, const Tensor& w_hh, const Tensor& gh_all,
                  const Tensor& rz,
                  const Tensor& nb, const Tensor& diff, const Tensor& d_gi, const Tensor& d_gh) {
  if (blocks.size() > 2) {  // each block through this same function, on its rows alone
    over_rows(blocks, [&](int64_t b0, int64_t n) {
      auto r = [&](const Tensor& x) { return rows(x, 1, b0, n); };
      gru_backward({0, n}, r(g_out), w_hh, r(gh_all), r(rz), r(nb), r(diff), r(d_gi), r(d_gh));
    });
    return;
  }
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
