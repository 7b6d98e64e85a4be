"""The equations of the paper, checked on the Pyro model and guide."""

import contextlib
import copy
import dataclasses
from pathlib import Path

import numpy as np
import pyro
import pytest
import torch
from pyro import poutine
from pyro.infer import Predictive, TraceMeanField_ELBO
from torch.distributions import kl_divergence

from dsvb_pyro.config import ConfigError, ModelConfig, TrainConfig
from dsvb_pyro.models import native as native_loops_module
from dsvb_pyro.models.discriminator import domain_bce
from dsvb_pyro.models.distributions import PathNormal, SequentialPrior
from dsvb_pyro.models.dsvb import DSVB, reference_loss
from dsvb_pyro.training.dsvb_plan import DSVBPlan

SMALL = ModelConfig(
    hidden=16,
    y_encoding=(8,),
    x_encoding=(8,),
    prior=(16,),
    encoder=(16, 16),
    decoder=(16, 8),
    disc_hidden=16,
    disc_fnn=(16,),
)
N_Y, N_X, B, T = 2, 5, 6, 12


@pytest.fixture
def batch():
    g = torch.Generator().manual_seed(3)
    y = torch.rand(B, T, N_Y, generator=g)
    labels = torch.rand(B, T, N_X, generator=g)
    mask = torch.rand(B, T, N_X, generator=g) > 0.4
    domain = (torch.arange(B) % 2).float()
    return y, labels, mask, domain


def paper_eq9_neg_kl(mu_q, sd_q, mu_p, sd_p):
    """Paper eq. (9): -KL = 1/2 sum_j [log(sq^2/sp^2) - sq^2/sp^2 - (mq-mp)^2/sp^2 + 1]."""
    r = sd_q**2 / sd_p**2
    return 0.5 * (torch.log(r) - r - (mu_q - mu_p) ** 2 / sd_p**2 + 1)


def test_kl_is_paper_eq8_on_random_tensors():
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL)
    y = torch.rand(B, T, N_Y)
    mu_q, sd_q = torch.randn(B, T, N_X), torch.rand(B, T, N_X) + 0.1
    path = mu_q + sd_q * torch.randn(B, T, N_X)
    q = PathNormal(mu_q, sd_q, path)
    p = SequentialPrior(net.vrnn, y)
    mu_p, sd_p, _ = p.along(path)
    expected = -paper_eq9_neg_kl(mu_q, sd_q, mu_p, sd_p).sum((-2, -1))
    assert torch.allclose(kl_divergence(q, p), expected, rtol=1e-5, atol=1e-5)
    assert (kl_divergence(q, p) >= 0).all()


def test_memory_shared_by_guide_equals_a_fresh_pass(batch):
    """The model reuses the guide's h_n and encoder means along the sampled path (PathMemo): they equal
    running the RNN again, and the memo gives them for the guide's very value only, once."""
    y = batch[0]
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL)
    tr = poutine.trace(net.guide).get_trace(y)
    path = tr.nodes["x"]["value"]
    assert net.memo.pop("x", path.detach().clone()) is None  # another tensor, equal values: not the guide's draw
    memo = net.memo.pop("x", path)
    assert memo is not None and net.memo.pop("x", path) is None  # taken once
    h = net.vrnn.hidden_along(y, path)
    torch.testing.assert_close(memo["memory"], h, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(memo["posterior_loc"], net.vrnn.posterior_along(y, h)[0], rtol=1e-5, atol=1e-6)
    shared = SequentialPrior(net.vrnn, y).along(path, memory=memo["memory"])
    fresh = SequentialPrior(net.vrnn, y).along(path.detach().clone())
    for a, b in zip(shared, fresh):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("alpha", [0.0, 2.0])
def test_the_elbo_is_the_same_with_and_without_the_guide_memo(batch, alpha, monkeypatch):
    """The memo saves a second pass of the memory; the loss is the same function without it (float64)."""
    y, labels, mask, domain = (t.double() if t.is_floating_point() else t for t in batch)
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL, posterior_label_weight=alpha).double()
    losses = []
    for use_memo in (True, False):
        if not use_memo:
            monkeypatch.setattr(net.memo, "pop", lambda site, value: None)
        torch.manual_seed(5)
        losses.append(TraceMeanField_ELBO().differentiable_loss(net.model, net.guide, y, labels, mask, domain))
    torch.testing.assert_close(losses[0], losses[1], rtol=1e-10, atol=0)


def naive_filter(vrnn, y, eps):
    """The posterior recursion written plainly: VRNN.step (torch's cells, then the encoder), per step."""
    state = vrnn.memory.initial_state(y.shape[0], y)
    x_prev, y_prev = torch.zeros(y.shape[0], vrnn.n_x, dtype=y.dtype), torch.zeros_like(y[:, 0])
    out = []
    for n in range(y.shape[1]):
        state, h, loc, scale, x_prev = vrnn.step(
            state, vrnn.phi_y(y_prev), vrnn.phi_x(x_prev), vrnn.phi_y(y[:, n]), None if eps is None else eps[:, n]
        )
        y_prev = y[:, n]
        out.append((loc, scale, x_prev, h))
    return [torch.stack(v, 1) for v in zip(*out)]


@pytest.mark.parametrize("rnn", ["gru", "lstm"])
@pytest.mark.parametrize("encoder", [(16, 16), ()])
@pytest.mark.parametrize("sample", [True, False])
def test_fast_filter_equals_the_plain_recursion(batch, rnn, encoder, sample):
    """VRNN.filter's rearranged loop (precomputed y-parts, merged products) is the same function, to float64
    rounding."""
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, ModelConfig(**{**SMALL.__dict__, "rnn": rnn, "encoder": encoder})).double()
    y = batch[0].double()
    fast = net.vrnn.filter(y, sample=sample, generator=torch.Generator().manual_seed(5))
    eps = torch.randn(B, T, N_X, dtype=torch.float64, generator=torch.Generator().manual_seed(5)) if sample else None
    for a, b in zip(fast, naive_filter(net.vrnn, y, eps)):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)


def test_vrnn_step_leaves_discriminator_gradients_untouched(batch):
    """The adversarial factor reaches the VRNN through x only; the discriminator learns in its own step."""
    y, labels, mask, domain = batch
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL, adv_weight=1.0)
    TraceMeanField_ELBO().differentiable_loss(net.model, net.guide, y, labels, mask, domain).backward()
    assert all(p.grad is None for p in net.discriminator.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in net.vrnn.phi_x.parameters())


@pytest.mark.parametrize("decoder_memory, feed_mean", [(True, False), (False, False), (True, True)])
def test_trace_mean_field_elbo_is_the_paper_objective(batch, decoder_memory, feed_mean):
    """TraceMeanField_ELBO on (model, guide) equals eq. (4) written out by hand with eq. (9)."""
    torch.set_default_dtype(torch.float64)
    try:
        torch.manual_seed(0)
        cfg = dataclasses.replace(SMALL, decoder_memory=decoder_memory, feed_mean=feed_mean)
        net = DSVB(N_Y, N_X, cfg, adv_weight=0.7)
        y, labels, mask, domain = (t.double() if t.is_floating_point() else t for t in batch)
        torch.manual_seed(11)
        loss = TraceMeanField_ELBO().differentiable_loss(net.model, net.guide, y, labels, mask, domain)
        torch.manual_seed(11)  # the same posterior path
        mu_q, sd_q, path, h = net.vrnn.filter(y)
        mu_p, sd_p = net.vrnn.prior(h)
        mu_y, sd_y = net.vrnn.likelihood_along(path, h)
        loglik = (-0.5 * (torch.log(2 * np.pi * sd_y**2) + (y - mu_y) ** 2 / sd_y**2)).sum()
        neg_kl = paper_eq9_neg_kl(mu_q, sd_q, mu_p, sd_p).sum()
        label_ll = torch.where(
            mask, -0.5 * (torch.log(2 * np.pi * sd_p**2) + (labels - mu_p) ** 2 / sd_p**2), 0.0
        ).sum()
        bce = domain_bce(net.discriminator(path), domain).sum()
        expected = -(loglik + neg_kl + label_ll + 0.7 * bce)
        assert torch.allclose(loss, expected, rtol=1e-9)
        torch.manual_seed(11)
        assert torch.allclose(reference_loss(net, y, labels, mask, domain), expected, rtol=1e-9)
    finally:
        torch.set_default_dtype(torch.float32)


def test_with_feed_mean_the_posterior_memory_runs_along_the_mean_path(batch):
    y = batch[0]
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, dataclasses.replace(SMALL, feed_mean=True))
    loc, sd, path, h = net.vrnn.filter(y, sample=True)
    loc0, sd0, path0, h0 = net.vrnn.filter(y, sample=False)
    assert torch.allclose(h, h0) and torch.allclose(loc, loc0) and torch.allclose(sd, sd0) and torch.equal(path0, loc0)
    assert not torch.allclose(path, loc)  # x is still drawn, around the mean path
    # without it, the drawn path feeds the memory and moves it
    plain = DSVB(N_Y, N_X, SMALL)
    plain.load_state_dict(net.state_dict())
    assert not torch.allclose(plain.vrnn.filter(y, sample=True)[3], h0)


@pytest.mark.parametrize("validate", [False, True])
def test_training_elbo_is_trace_mean_field_without_the_unused_densities(batch, validate, monkeypatch):
    """MeanFieldELBO (training's) gives TraceMeanField_ELBO's loss and gradients bit for bit; with Pyro's
    validation off it never evaluates the latent path's densities, which the analytic KL makes unused."""
    from dsvb_pyro.models.elbo import MeanFieldELBO

    y, labels, mask, domain = batch
    calls = []
    for cls in (PathNormal, SequentialPrior):
        monkeypatch.setattr(cls, "log_prob", lambda self, v, f=cls.log_prob: calls.append(1) or f(self, v))
    results = []
    for elbo in (TraceMeanField_ELBO(), MeanFieldELBO()):
        torch.manual_seed(0)
        net = DSVB(N_Y, N_X, SMALL, adv_weight=0.7, posterior_label_weight=2.0)
        calls.clear()
        with pyro.validation_enabled(validate):
            torch.manual_seed(11)
            loss = elbo.differentiable_loss(net.model, net.guide, y, labels, mask, domain, scale=0.1)
        loss.backward()
        results.append((loss.detach(), [p.grad.clone() for p in net.vrnn.parameters()], len(calls)))
    (pyro_loss, pyro_grads, pyro_calls), (loss, grads, n_calls) = results
    assert torch.equal(loss, pyro_loss)
    assert all(torch.equal(a, b) for a, b in zip(grads, pyro_grads))
    assert pyro_calls == 2  # the path under the prior (model trace) and under the posterior (guide trace)
    assert n_calls == (2 if validate else 0)
    assert set(elbo.last_model_trace.nodes) >= {"x", "y", "labels", "posterior_labels", "adversarial"}


def test_training_elbo_scores_a_latent_without_analytic_kl_by_sampling():
    """Where a latent site has no registered KL (here a Student-t guide against a Normal prior), MeanFieldELBO
    falls back to Pyro's densities and gives TraceMeanField_ELBO's sampled estimate."""
    import pyro.distributions as dist

    from dsvb_pyro.models.elbo import MeanFieldELBO

    def model():
        z = pyro.sample("z", dist.Normal(0.0, 1.0))
        pyro.sample("obs", dist.Normal(z, 0.5), obs=torch.tensor(0.3))

    loc = torch.tensor(0.1, requires_grad=True)

    def guide():
        pyro.sample("z", dist.StudentT(4.0, loc, 0.4))

    losses = []
    for elbo in (TraceMeanField_ELBO(), MeanFieldELBO()):
        with pyro.validation_enabled(False):
            torch.manual_seed(5)
            losses.append(elbo.differentiable_loss(model, guide))
    assert torch.equal(losses[0], losses[1])
    assert "log_prob_sum" in elbo.last_model_trace.nodes["z"]  # scored by its density, not by a KL


def test_training_step_reports_the_terms_of_its_loss(batch):
    """The step's metrics, read from the training ELBO's trace, are its loss's terms written out by hand
    along the same posterior path: the label NLL (eq. (11)) and the KL (eq. (9)), per window-step."""
    y, labels, mask, domain = batch
    torch.manual_seed(0)
    m = DSVBPlan(N_Y, N_X, SMALL, TrainConfig(adv_weight=0.7, posterior_label_weight=2.0))
    before = copy.deepcopy(m.net)
    torch.manual_seed(11)
    metrics = m.train_step({"y": y, "x": labels, "mask": mask, "domain": domain})
    torch.manual_seed(11)  # the same posterior path, with the weights before the step
    with torch.no_grad():
        mu_q, sd_q, path, h = before.vrnn.filter(y)
        mu_p, sd_p = before.vrnn.prior(h)
    lp = -0.5 * (torch.log(2 * np.pi * sd_p**2) + (labels - mu_p) ** 2 / sd_p**2)
    nll = -torch.where(mask, lp, 0.0).sum() / (B * T)
    kl = -paper_eq9_neg_kl(mu_q, sd_q, mu_p, sd_p).sum() / (B * T)
    assert metrics["nll_label"] == pytest.approx(float(nll), rel=1e-5)
    assert metrics["kl"] == pytest.approx(float(kl), rel=1e-4)
    sq = torch.where(mask, (mu_q - labels) ** 2, 0.0).sum() / (B * T)
    assert metrics["posterior_label"] == pytest.approx(2.0 * float(sq), rel=1e-5)


def test_decoder_without_memory_depends_on_the_state_only(batch):
    """decoder_memory=False: p(y_n | x_n), the same for any memory h_n; the paper's decoder sees h_n."""
    y, *_ = batch
    x = torch.rand(B, T, N_X, generator=torch.Generator().manual_seed(5))
    h1, h2 = torch.zeros(B, T, SMALL.hidden), torch.randn(B, T, SMALL.hidden)
    torch.manual_seed(0)
    sensor = DSVB(N_Y, N_X, dataclasses.replace(SMALL, decoder_memory=False)).vrnn
    assert all(torch.equal(a, b) for a, b in zip(sensor.likelihood_along(x, h1), sensor.likelihood_along(x, h2)))
    torch.manual_seed(0)
    paper = DSVB(N_Y, N_X, SMALL).vrnn
    assert not torch.allclose(paper.likelihood_along(x, h1)[0], paper.likelihood_along(x, h2)[0])
    gen = sensor.generate(
        y, B, T, generator=torch.Generator().manual_seed(1)
    )  # ancestral sampling uses the same decoder
    assert torch.allclose(gen["y_loc"], sensor.likelihood_along(gen["x"], h2)[0])


def _loss_and_grads(net, *args):
    net.zero_grad()
    torch.manual_seed(5)
    loss = TraceMeanField_ELBO().differentiable_loss(net.model, net.guide, *args)
    loss.backward()
    return loss.detach(), [p.grad.clone() for p in net.vrnn.parameters()]


def test_masked_label_adds_zero_loss_and_zero_gradient(batch):
    y, labels, mask, _ = batch
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL, adv_weight=0.0)
    # All masked: the same as no labels at all.
    l_none, g_none = _loss_and_grads(net, y)
    l_masked, g_masked = _loss_and_grads(net, y, labels, torch.zeros_like(mask))
    assert torch.equal(l_none, l_masked)
    assert all(torch.equal(a, b) for a, b in zip(g_none, g_masked))
    # Changing only masked-out label values (even to absurd ones or NaN) changes nothing.
    l1, g1 = _loss_and_grads(net, y, labels, mask)
    wild = torch.where(mask, labels, torch.full_like(labels, float("nan")))
    l2, g2 = _loss_and_grads(net, y, wild, mask)
    assert torch.equal(l1, l2)
    assert all(torch.equal(a, b) for a, b in zip(g1, g2))
    # And an unmasked label does contribute.
    assert not torch.equal(l1, l_none)


def _method(adv_weight, seed=0, lr=1e-3):
    torch.manual_seed(seed)
    return DSVBPlan(N_Y, N_X, SMALL, TrainConfig(adv_weight=adv_weight, lr=lr, disc_lr=1e-2))


def _disc_bce(m, y, domain, seed=21):
    """The discriminator's BCE on posterior samples drawn with a fixed seed (the same noise each time)."""
    torch.manual_seed(seed)
    with torch.no_grad():
        _, _, path, _ = m.net.vrnn.filter(y)
        return float(domain_bce(m.net.discriminator(path), domain).mean())


def test_discriminator_step_lowers_and_vrnn_step_raises_bce(batch):
    y, labels, mask, domain = batch
    y = y + 0.5 * (1 - domain)[:, None, None]  # target measurements differ: something to discriminate
    m = _method(adv_weight=1000.0, lr=1e-2)
    for _ in range(2):  # each round: one discriminator step, then one VRNN step
        before = _disc_bce(m, y, domain)
        torch.manual_seed(21)  # the posterior samples _disc_bce scores, detached
        with torch.no_grad():
            path = m.net.vrnn.filter(y)[2]
        d_loss = domain_bce(m.net.discriminator(path), domain).mean()
        m.disc_opt.zero_grad()
        d_loss.backward()
        m.disc_opt.step()
        after_disc = _disc_bce(m, y, domain)
        assert after_disc < before
        disc_state = copy.deepcopy(m.net.discriminator.state_dict())
        torch.manual_seed(21)
        loss = m.elbo.differentiable_loss(m.net.model, m.net.guide, y, labels, mask, domain, scale=1.0 / (B * T))
        m.opt.zero_grad()
        loss.backward()
        m.opt.step()
        assert all(torch.equal(v, m.net.discriminator.state_dict()[k]) for k, v in disc_state.items())
        assert _disc_bce(m, y, domain) > after_disc


def test_adversarial_weight_zero_leaves_vrnn_independent_of_discriminator(batch):
    y, labels, mask, domain = batch
    b = {"y": y, "x": labels, "mask": mask, "domain": domain}
    a, c = _method(0.0), _method(0.0)
    torch.manual_seed(99)
    for p in c.net.discriminator.parameters():  # a very different discriminator
        p.data.normal_(0, 3.0)
    for m in (a, c):
        torch.manual_seed(1)
        for _ in range(3):
            m.train_step(b)
    for pa, pc in zip(a.net.vrnn.parameters(), c.net.vrnn.parameters()):
        assert torch.equal(pa, pc)
    # With a positive weight the discriminator does reach the VRNN.
    a, c = _method(5.0), _method(5.0)
    for p in c.net.discriminator.parameters():
        p.data.normal_(0, 3.0)
    for m in (a, c):
        torch.manual_seed(1)
        m.train_step(b)
    assert any(not torch.equal(pa, pc) for pa, pc in zip(a.net.vrnn.parameters(), c.net.vrnn.parameters()))


def test_model_runs_without_guide_as_prior_predictive():
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL)
    tr = poutine.trace(net.model).get_trace(None, batch=3, steps=7)
    assert tr.nodes["x"]["value"].shape == (3, 7, N_X)
    assert tr.nodes["y"]["value"].shape == (3, 7, N_Y)
    assert not tr.nodes["y"]["is_observed"]
    samples = Predictive(net.model, num_samples=4)(None, batch=2, steps=5)
    assert samples["x"].shape == (4, 2, 5, N_X) and samples["y"].shape == (4, 2, 5, N_Y)
    # Conditioned on measurements, the prior samples x step by step with the observed past fed in.
    y = torch.rand(2, 5, N_Y)
    tr = poutine.trace(net.model).get_trace(y)
    assert tr.nodes["x"]["value"].shape == (2, 5, N_X)
    assert torch.isfinite(tr.log_prob_sum())


def test_posterior_predictive_replicates_measurements(batch):
    y = batch[0]
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL)
    pp = Predictive(net.model, guide=net.guide, num_samples=3, return_sites=("x", "y"))(y, observe_y=False)
    assert pp["y"].shape == (3, B, T, N_Y) and pp["x"].shape == (3, B, T, N_X)
    assert not torch.equal(pp["y"][0], pp["y"][1])


def test_posterior_mean_is_deterministic_and_samples_spread(batch):
    y = batch[0]
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL)
    a, b_ = net.posterior_mean(y)["loc"], net.posterior_mean(y)["loc"]
    assert torch.equal(a, b_)
    s = net.posterior_samples(y, 50, generator=torch.Generator().manual_seed(0))
    assert s.shape == (50, B, T, N_X)
    assert (s.std(0) > 0).all()


def _linear_gaussian(n_seq, T, a=0.9, c=1.5, q=0.3, r=0.3, seed=0):
    rng = np.random.default_rng(seed)
    x = np.zeros((n_seq, T))
    x[:, 0] = rng.normal(0, q / np.sqrt(1 - a * a), n_seq)
    for t in range(1, T):
        x[:, t] = a * x[:, t - 1] + rng.normal(0, q, n_seq)
    y = c * x + rng.normal(0, r, (n_seq, T))
    return x, y


def _kalman_rmse(x, y, a=0.9, c=1.5, q=0.3, r=0.3):
    """RMSE of the Kalman filter (E[x_n | y_<=n]) and of its one-step predictor (E[x_n | y_<n])."""
    m = np.zeros(x.shape[0])
    P = np.full(x.shape[0], q * q / (1 - a * a))
    filt, pred = np.zeros_like(x), np.zeros_like(x)
    for t in range(x.shape[1]):
        if t:
            m, P = a * m, a * a * P + q * q
        pred[:, t] = m
        K = P * c / (c * c * P + r * r)
        m, P = m + K * (y[:, t] - c * m), (1 - K * c) * P
        filt[:, t] = m
    rmse = lambda e: float(np.sqrt(((e - x) ** 2).mean()))  # noqa: E731
    return rmse(filt), rmse(pred)


def test_recovers_state_of_linear_gaussian_system():
    """Fully labelled 1-D linear-Gaussian system x_n = 0.9 x_{n-1} + w, y_n = 1.5 x_n + v.

    Bound: the trained posterior mean is within 1.25x of the RMSE of the Kalman
    one-step predictor E[x_n | y_<n], and well below the state's own spread.
    Why the predictor and not the filter: the paper's decoder sees h_n, which
    already summarises y_<n, and labels supervise the *prior*; the objective then
    has no reason to route y_n through x_n (see docs/model.md, "What the
    posterior mean estimates"), and in practice it does not.
    """
    pyro.set_rng_seed(0)
    T = 25
    x_tr, y_tr = _linear_gaussian(512, T, seed=1)
    x_te, y_te = _linear_gaussian(256, T, seed=2)
    cfg = ModelConfig(
        hidden=16,
        y_encoding=(8,),
        x_encoding=(8,),
        prior=(16,),
        encoder=(16,),
        decoder=(16,),
        disc_hidden=8,
        disc_fnn=(8,),
    )
    m = DSVBPlan(1, 1, cfg, TrainConfig(adv_weight=0.0, lr=1e-2))
    tensors = lambda a: torch.as_tensor(a[..., None], dtype=torch.float32)  # noqa: E731
    Y, X = tensors(y_tr), tensors(x_tr)
    for _ in range(250):
        idx = torch.randint(0, 512, (64,))
        m.train_step(
            {"y": Y[idx], "x": X[idx], "mask": torch.ones_like(X[idx], dtype=torch.bool), "domain": torch.ones(64)}
        )
    est = m.predict(tensors(y_te))[..., 0].numpy()
    rmse = float(np.sqrt(((est - x_te) ** 2).mean()))
    _, kf_pred = _kalman_rmse(x_te, y_te)
    spread = float(x_te.std())
    assert rmse < 1.25 * kf_pred, (rmse, kf_pred)
    assert rmse < 0.6 * spread, (rmse, spread)


def test_particle_posterior_on_windows_and_whole_sequences():
    from dsvb_pyro.evaluation.predictive import series_posterior, summarize_samples

    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL)
    y = np.random.default_rng(0).random((40, N_Y)).astype(np.float32)
    stitched = series_posterior(net, y, num_samples=30, seq_len=10, stride=1)
    whole = series_posterior(net, y, num_samples=30, seq_len=10, whole=True)
    assert stitched["samples"].shape == whole["samples"].shape == (30, 40, N_X)
    # the first window is whole sequence's start: same posterior-mean path there
    assert np.allclose(stitched["loc"][:10], whole["loc"][:10], atol=1e-6)
    s = summarize_samples(whole["samples"], interval=0.9)
    assert (s["lo"] <= s["mean"]).all() and (s["mean"] <= s["hi"]).all() and (s["std"] > 0).all()
    inside = ((whole["samples"] >= s["lo"]) & (whole["samples"] <= s["hi"])).mean()
    assert 0.85 <= inside <= 0.95


# ------------------------------------------------------------------ the training step


def test_discriminator_step_reusing_the_adversarial_gradient_equals_a_separate_step(batch):
    """The discriminator's gradient taken from the VRNN step's adversarial factor (rescaled) is the one
    a separate discriminator pass gives: same parameters and metrics after a few steps, float64."""
    y, labels, mask, domain = batch
    b = {"y": y.double(), "x": labels.double(), "mask": mask, "domain": domain.double()}
    runs = []
    for reuse in (True, False):
        torch.manual_seed(0)
        m = DSVBPlan(N_Y, N_X, SMALL, TrainConfig(adv_weight=0.7, lr=1e-2, disc_lr=1e-2))
        m.net.double()
        m.reuse_adversarial_gradients = reuse
        calls = []
        m.net.discriminator.register_forward_hook(lambda *_, calls=calls: calls.append(1))
        logs = []
        for i in range(3):
            torch.manual_seed(10 + i)
            logs.append(m.train_step(b))
        assert len(calls) == (3 if reuse else 6)  # reused: the discriminator runs once per step
        runs.append((logs, [p.detach().clone() for p in m.net.parameters()]))
    (logs_a, params_a), (logs_b, params_b) = runs
    for la, lb in zip(logs_a, logs_b):
        assert la.keys() == lb.keys()
        assert all(abs(la[k] - lb[k]) <= 1e-10 * (1 + abs(lb[k])) for k in la), (la, lb)
    for a, c in zip(params_a, params_b):
        torch.testing.assert_close(a, c, rtol=1e-10, atol=1e-12)


def test_adv_every_k_runs_the_discriminator_and_its_factor_on_every_kth_step_only(batch):
    """adv_every=3: steps 0 and 3 carry the adversarial factor and move the discriminator; steps 1, 2 and 4
    are the ELBO and label terms alone (no discriminator pass, its weights untouched, no bce reported)."""
    y, labels, mask, domain = batch
    b = {"y": y, "x": labels, "mask": mask, "domain": domain}
    torch.manual_seed(0)
    m = DSVBPlan(N_Y, N_X, SMALL, TrainConfig(adv_weight=0.7, lr=1e-2, disc_lr=1e-2, adv_every=3))
    calls = []
    m.net.discriminator.register_forward_hook(lambda *_: calls.append(1))
    moved = []
    for step in range(5):
        m.step = step
        before = [p.detach().clone() for p in m.net.discriminator.parameters()]
        n = len(calls)
        metrics = m.train_step(b)
        moved.append(not all(torch.equal(a, p) for a, p in zip(before, m.net.discriminator.parameters())))
        assert (len(calls) > n) == moved[-1] == ("bce" in metrics), (step, metrics)
        assert ("adversarial" in m.elbo.last_model_trace.nodes) == moved[-1]
    assert moved == [True, False, False, True, False]
    with pytest.raises(ConfigError, match="adv_every"):
        TrainConfig(adv_every=0)


# ------------------------------------------------------------------ fused training path


def _values_and_grads(net, params, fn, *grad_weights):
    """fn() -> tuple of tensors; returns their values and the gradients of sum(out * weight) w.r.t. params."""
    for p in params:
        p.grad = None
    out = fn()
    sum((o * w).sum() for o, w in zip(out, grad_weights)).backward()
    return [o.detach() for o in out], [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in params]


def _use_native(native, monkeypatch):
    """ "1": the compiled step loops (DSVB_BACKEND=compiled; skip where they cannot be built); "0": their Python
    twins (DSVB_BACKEND=python)."""
    monkeypatch.setenv("DSVB_BACKEND", "compiled" if native == "1" else "python")
    if native == "1" and native_loops_module.native_loops() is None:
        pytest.skip(f"compiled loops unavailable: {native_loops_module.native_status()['error']}")


@pytest.mark.parametrize("native", ["1", "0"])
@pytest.mark.parametrize("rnn", ["gru", "lstm"])
@pytest.mark.parametrize("encoder,x_encoding", [((16, 16), (8,)), ((), (8, 6)), ((16,), (8,))])
@pytest.mark.parametrize("sample", [True, False])
def test_fused_filter_equals_the_plain_filter_values_and_gradients(
    batch, rnn, encoder, x_encoding, sample, native, monkeypatch
):
    """_FusedFilter (hand-written backward) against the plain autograd loop, float64: outputs and every gradient."""
    _use_native(native, monkeypatch)
    torch.manual_seed(0)
    cfg = dataclasses.replace(SMALL, rnn=rnn, encoder=encoder, x_encoding=x_encoding)
    net = DSVB(N_Y, N_X, cfg).double()
    y = batch[0].double().requires_grad_()
    g = torch.Generator().manual_seed(7)
    weights = [torch.randn(B, T, d, dtype=torch.float64, generator=g) for d in (N_X, N_X, N_X, SMALL.hidden)]
    params = [*net.vrnn.parameters(), y]
    results = [
        _values_and_grads(
            net, params, lambda f=f: net.vrnn.filter(y, sample, torch.Generator().manual_seed(5), fused=f), *weights
        )
        for f in (True, False)
    ]
    (v_fused, g_fused), (v_plain, g_plain) = results
    for a, b in zip(v_fused + g_fused, v_plain + g_plain):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
    assert any(p.abs().sum() > 0 for p in g_fused)


def test_linear_y_encoding_is_affine_in_the_measurements_and_keeps_the_layout(batch, monkeypatch):
    """`linear_y_encoding`: phi_y without its ReLU, an affine map of y (negative values pass, which the ReLU
    cuts), under the same parameter names, so that the fused path and saved models see the same layout; the
    fused filter equals the plain one with it."""
    _use_native("1", monkeypatch)
    torch.manual_seed(0)
    relu = DSVB(N_Y, N_X, SMALL).double()
    linear = DSVB(N_Y, N_X, dataclasses.replace(SMALL, linear_y_encoding=True)).double()
    linear.load_state_dict(relu.state_dict())  # the same names and shapes
    y1, y2 = torch.randn(2, 7, N_Y, dtype=torch.float64).unbind(0)
    phi, zero = linear.vrnn.phi_y, torch.zeros(N_Y, dtype=torch.float64)
    with torch.no_grad():
        torch.testing.assert_close(phi(y1 + y2) - phi(zero), phi(y1) + phi(y2) - 2 * phi(zero))
        assert (phi(y1) < 0).any() and not (relu.vrnn.phi_y(y1) < 0).any()
        y = batch[0].double()
        for sample in (True, False):
            fused, plain = (
                linear.vrnn.filter(y, sample, torch.Generator().manual_seed(5), fused=f)[0] for f in (True, False)
            )
            torch.testing.assert_close(fused, plain, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("native", ["1", "0"])
def test_fused_discriminator_equals_nn_gru_values_and_gradients(native, monkeypatch):
    _use_native(native, monkeypatch)
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL).double()
    x = torch.rand(B, T, N_X, dtype=torch.float64, requires_grad=True)
    w = torch.randn(B, T, dtype=torch.float64)
    params = [*net.discriminator.parameters(), x]
    (v1, g1), (v2, g2) = (
        _values_and_grads(net, params, lambda f=f: (net.discriminator(x, fused=f),), w) for f in (True, False)
    )
    for a, b in zip(v1 + g1, v2 + g2):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_fused_path_is_used_by_default_and_dsvb_fused_0_falls_back(batch, monkeypatch):
    """DSVB_BACKEND=plain forces the plain autograd recursions; both give the same SVI loss and gradients."""
    y, labels, mask, domain = batch
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL).double()
    args = [t.double() if t.is_floating_point() else t for t in (y, labels, mask, domain)]
    runs = {}
    for env in ("1", "0"):
        monkeypatch.setenv("DSVB_BACKEND", "python" if env == "1" else "plain")
        out = net.vrnn.filter(args[0])
        names = {type(o.grad_fn).__name__ for o in out} | {type(o.grad_fn.next_functions[0][0]).__name__ for o in out}
        assert ("_FusedFilterBackward" in names) == (env == "1"), names
        runs[env] = _loss_and_grads(net, *args)
    torch.testing.assert_close(runs["1"][0], runs["0"][0], rtol=1e-10, atol=0)
    for a, b in zip(runs["1"][1], runs["0"][1]):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_compiled_loops_fall_back_to_python_loops_when_compiling_fails(batch, monkeypatch, tmp_path):
    """No compiler (load_inline raises): a warning, then the Python loops, same values; DSVB_BACKEND=python
    skips compiling."""
    import torch.utils.cpp_extension as cpp

    def no_compiler(*args, **kwargs):
        raise RuntimeError("no C++ compiler")

    monkeypatch.setenv("DSVB_BACKEND", "compiled")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # an empty cache: the loops must be built
    monkeypatch.setattr(cpp, "load_inline", no_compiler)
    for key, value in {"tried": False, "module": None, "seconds": None, "error": None}.items():
        monkeypatch.setitem(native_loops_module._NATIVE, key, value)
    with pytest.warns(UserWarning, match="compiled step loops are unavailable"):
        assert native_loops_module.native_loops() is None
    assert (
        not native_loops_module.native_status()["loaded"]
        and "no C++ compiler" in native_loops_module.native_status()["error"]
    )
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL).double()
    y = batch[0].double()
    out = net.vrnn.filter(y, generator=torch.Generator().manual_seed(5))
    assert out[0].grad_fn.next_functions[0][0].native is None  # the Python loops ran
    plain = net.vrnn.filter(y, generator=torch.Generator().manual_seed(5), fused=False)
    for a, b in zip(out, plain):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
    monkeypatch.setenv("DSVB_BACKEND", "python")
    monkeypatch.setitem(native_loops_module._NATIVE, "tried", False)
    assert (
        native_loops_module.native_loops() is None and native_loops_module._NATIVE["tried"] is False
    )  # not even tried


def test_two_processes_on_an_empty_cache_build_the_loops_once(monkeypatch, tmp_path):
    """Two workers of a grid start on an empty cache: the second waits on the build lock, then loads the
    library the first built (here two threads, each with its own hold of the OS file lock)."""
    import threading
    import time

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    built, loaded = [], []

    def slow_build(name, flags, target):
        built.append(name)
        time.sleep(0.5)
        target.write_bytes(b"library")
        return "built"

    monkeypatch.setattr(native_loops_module, "_build", slow_build)
    monkeypatch.setattr(
        native_loops_module, "_load", lambda name, target: loaded.append(target.read_bytes()) or "loaded"
    )
    results = []
    workers = [
        threading.Thread(target=lambda: results.append(native_loops_module._load_or_build("loops", ())))
        for _ in range(2)
    ]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert built == ["loops"] and loaded == [b"library"] and sorted(results) == ["built", "loaded"]


def test_compiled_loops_are_used_for_the_gru_memory_where_available(batch, monkeypatch):
    _use_native("1", monkeypatch)
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL)
    out = net.vrnn.filter(batch[0])
    assert out[0].grad_fn.next_functions[0][0].native is not None
    assert net.discriminator.rnn is not None and native_loops_module.native_status()["loaded"]


@contextlib.contextmanager
def _torch_threads(n):
    """torch's intra-op thread count set to `n` inside the block, restored after it."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def test_row_blocks_one_per_thread_aligned_and_never_empty(monkeypatch):
    from dsvb_pyro.models import fused

    with _torch_threads(2):
        assert (
            fused.row_blocks(128) == [0, 64, 128]
            and fused.row_blocks(70) == [0, 32, 70]
            and fused.row_blocks(100) == [0, 64, 100]
        )
        assert fused.row_blocks(63) == [0, 63]  # too few rows for two blocks of 32: whole
    with _torch_threads(3):
        assert fused.row_blocks(100) == [0, 32, 64, 100] and fused.row_blocks(1024) == [0, 352, 672, 1024]
    with _torch_threads(1):
        assert fused.row_blocks(1024) == [0, 1024]
    monkeypatch.setattr(fused, "ROWS_PER_THREAD", 2)
    monkeypatch.setattr(fused, "ROW_ALIGN", 1)
    with _torch_threads(3):
        assert (
            fused.row_blocks(7) == [0, 2, 4, 7] and fused.row_blocks(5) == [0, 2, 5] and fused.row_blocks(3) == [0, 3]
        )


def _filter_and_discriminator(net, y, x, g, fused_path=True):
    """Values and gradients (every parameter, y and x) of the filter and the discriminator on (y, x)."""
    B = y.shape[0]
    weights = [torch.randn(B, T, d, dtype=y.dtype, generator=g) for d in (N_X, N_X, N_X, SMALL.hidden)]
    params = [*net.vrnn.parameters(), y]
    v1, g1 = _values_and_grads(
        net, params, lambda: net.vrnn.filter(y, True, torch.Generator().manual_seed(5), fused=fused_path), *weights
    )
    w = torch.randn(B, T, dtype=y.dtype, generator=g)
    v2, g2 = _values_and_grads(
        net, [*net.discriminator.parameters(), x], lambda: (net.discriminator(x, fused=fused_path),), w
    )
    return v1 + g1 + v2 + g2


def _parallel_loops_or_skip(monkeypatch):
    _use_native("1", monkeypatch)
    if not native_loops_module.native_status()["parallel"]:
        pytest.skip("the compiled loops were built without OpenMP: row blocks run in turn")


@pytest.mark.parametrize("rows", [7, 9])
def test_compiled_loops_over_parallel_row_blocks_equal_the_plain_recursion(rows, monkeypatch):
    """Several threads, each running its block of batch rows through the whole loop (uneven blocks too):
    the filter and the discriminator's GRU equal the plain recursion, values and every gradient, float64."""
    from dsvb_pyro.models import fused

    _parallel_loops_or_skip(monkeypatch)
    monkeypatch.setattr(fused, "ROWS_PER_THREAD", 2)
    monkeypatch.setattr(fused, "ROW_ALIGN", 1)
    with _torch_threads(3):
        assert len(fused.row_blocks(rows)) == 4
        torch.manual_seed(0)
        net = DSVB(N_Y, N_X, SMALL).double()
        g = torch.Generator().manual_seed(11)
        y = torch.rand(rows, T, N_Y, dtype=torch.float64, generator=g).requires_grad_()
        x = torch.rand(rows, T, N_X, dtype=torch.float64, generator=g, requires_grad=True)
        blocks = _filter_and_discriminator(net, y, x, torch.Generator().manual_seed(2))
        plain = _filter_and_discriminator(net, y, x, torch.Generator().manual_seed(2), fused_path=False)
    for a, b in zip(blocks, plain):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_compiled_loops_without_openmp_build_the_serial_loops(monkeypatch):
    """A compiler without OpenMP: the same loops are built without it (row blocks in turn), no warning."""
    built = []

    def build(name, flags):
        built.append(name)
        if "-fopenmp" in flags:
            raise RuntimeError("unsupported option '-fopenmp'")
        return "serial module"

    monkeypatch.setenv("DSVB_BACKEND", "compiled")
    monkeypatch.setattr(native_loops_module, "_load_or_build", build)
    for key, value in {"tried": False, "module": None, "seconds": None, "error": None, "parallel": False}.items():
        monkeypatch.setitem(native_loops_module._NATIVE, key, value)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert native_loops_module.native_loops() == "serial module"
    status = native_loops_module.native_status()
    assert status["loaded"] and not status["parallel"] and status["error"] is None
    assert built == ["dsvb_fused_loops", "dsvb_fused_loops_serial"]


def test_compiled_loops_are_built_once_and_every_later_process_loads_them(monkeypatch, tmp_path):
    """The build is cached by torch and source: a new process (as in a new virtual environment with the same
    torch) loads the module from the cache, and says nothing about building."""
    import subprocess
    import sys

    _use_native("1", monkeypatch)
    cached = sorted(native_loops_module.cache_dir().glob("dsvb_fused_loops*.so"))
    assert cached, native_loops_module.cache_dir()
    code = (
        "import time; t = time.time(); from dsvb_pyro.models.native import native_loops, native_status; "
        "m = native_loops(); print(native_status()['loaded'], round(time.time() - t, 1))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        env={**__import__("os").environ, "DSVB_BACKEND": "compiled"},
    )
    assert r.stdout.split()[0] == "True", r.stderr
    assert "building" not in r.stderr and float(r.stdout.split()[1]) < 30, (r.stdout, r.stderr)


def test_the_first_build_is_announced_with_its_time(monkeypatch, tmp_path, capsys):
    """A build (here a stand-in compiler) says so on stderr, before and after, and lands in the cache."""
    import torch.utils.cpp_extension as cpp

    def compiler(name, *args, build_directory=None, **kwargs):
        (Path(build_directory) / f"{name}.so").write_bytes(b"\x7fELF")
        return "built module"

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(cpp, "load_inline", compiler)
    assert native_loops_module._load_or_build("dsvb_test_loops", ("-fopenmp",)) == "built module"
    err = capsys.readouterr().err
    assert "building the compiled step loops once" in err and "built the compiled step loops in" in err
    assert list(native_loops_module.cache_dir().glob("dsvb_test_loops-*.so"))


def test_fused_path_with_two_particles_equals_the_plain_path(batch, monkeypatch):
    """Two guide runs alive before one backward (num_particles=2): the reused buffers do not mix them up."""
    y, labels, mask, domain = (t.double() if t.is_floating_point() else t for t in batch)
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL).double()
    runs = {}
    for env in ("1", "0"):
        monkeypatch.setenv("DSVB_BACKEND", "python" if env == "1" else "plain")
        net.zero_grad()
        torch.manual_seed(5)
        loss = TraceMeanField_ELBO(num_particles=2).differentiable_loss(net.model, net.guide, y, labels, mask, domain)
        loss.backward()
        runs[env] = (loss.detach(), [p.grad.clone() for p in net.vrnn.parameters()])
    torch.testing.assert_close(runs["1"][0], runs["0"][0], rtol=1e-10, atol=0)
    for a, b in zip(runs["1"][1], runs["0"][1]):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("native", ["1", "0"])
def test_fused_filter_and_discriminator_equal_the_plain_ones_in_float32(batch, native, monkeypatch):
    """In training's own precision the fast path is the plain recursion to float32 tolerance (rtol 1e-5)."""
    _use_native(native, monkeypatch)
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL)
    y = batch[0]
    fast = net.vrnn.filter(y, generator=torch.Generator().manual_seed(5), fused=True)
    plain = net.vrnn.filter(y, generator=torch.Generator().manual_seed(5), fused=False)
    for a, b in zip(fast, plain):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(
        net.discriminator(fast[2], fused=True), net.discriminator(fast[2], fused=False), rtol=1e-5, atol=1e-6
    )


def test_one_environment_variable_chooses_the_backend(monkeypatch):
    """DSVB_BACKEND: compiled (unset), python or plain; anything else is refused by name; a device other than
    the CPU runs the plain recursion."""
    from dsvb_pyro.config import ConfigError
    from dsvb_pyro.models.backend import current_backend

    monkeypatch.delenv("DSVB_BACKEND", raising=False)
    assert current_backend().compiled and current_backend().fused
    monkeypatch.setenv("DSVB_BACKEND", "python")
    assert current_backend().fused and not current_backend().compiled
    assert native_loops_module.native_loops() is None  # the Python loops: nothing is built
    monkeypatch.setenv("DSVB_BACKEND", "plain")
    assert not current_backend().fused
    monkeypatch.setenv("DSVB_BACKEND", "python")
    assert not current_backend("meta").fused
    monkeypatch.setenv("DSVB_BACKEND", "fast")
    with pytest.raises(ConfigError, match="DSVB_BACKEND='fast': choose one of compiled, python, plain"):
        current_backend()


def test_a_build_in_the_background_is_waited_for_by_the_first_caller_not_run_twice(monkeypatch):
    """fit starts the compiled loops' build on a thread while it reads the data: a call in the main thread
    during that build waits for the same module (it does not fall back to the Python loops, nor build again)."""
    import threading
    import time

    monkeypatch.setenv("DSVB_BACKEND", "compiled")
    monkeypatch.setattr(
        native_loops_module,
        "_NATIVE",
        {"tried": False, "module": None, "seconds": None, "error": None, "parallel": False},
    )
    builds, started = [], threading.Event()

    def slow_build(name, flags):
        builds.append(name)
        started.set()
        time.sleep(0.3)
        return f"module {name}"

    monkeypatch.setattr(native_loops_module, "_load_or_build", slow_build)
    thread = native_loops_module.build_in_background()
    assert thread is not None and started.wait(5)
    assert native_loops_module.native_loops() == "module dsvb_fused_loops"  # waited for, not None
    thread.join(5)
    assert builds == ["dsvb_fused_loops"] and native_loops_module.build_in_background() is None
