"""Labels supervising the posterior too (`posterior_label_weight`, alpha): the term its equation says, and nothing
where masked."""

import pytest
import torch
from pyro.infer import TraceMeanField_ELBO

from dsvb_pyro.config import ModelConfig, TrainConfig
from dsvb_pyro.models.dsvb import DSVB, reference_loss

SMALL = ModelConfig(
    hidden=8, y_encoding=(4,), x_encoding=(4,), prior=(8,), encoder=(8,), decoder=(8,), disc_hidden=8, disc_fnn=(8,)
)
B, T, N_Y, N_X = 6, 7, 2, 3


def batch(mask_share=0.5):
    g = torch.Generator().manual_seed(1)
    y = torch.rand(B, T, N_Y, generator=g, dtype=torch.float64)
    labels = torch.rand(B, T, N_X, generator=g, dtype=torch.float64)
    mask = torch.rand(B, T, N_X, generator=g) < mask_share
    domain = (torch.arange(B) < B // 2).double()
    return y, labels, mask, domain


def loss_of(net, y, labels, mask, domain, seed=11):
    torch.manual_seed(seed)
    return TraceMeanField_ELBO().differentiable_loss(net.model, net.guide, y, labels, mask, domain)


@pytest.fixture
def float64():
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(torch.float32)


def test_the_term_is_alpha_times_the_masked_squared_error_of_the_encoder_mean(float64):
    y, labels, mask, domain = batch()
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL, adv_weight=0.5, posterior_label_weight=3.0)
    with_term = loss_of(net, y, labels, mask, domain)
    net.posterior_label_weight = 0.0
    without = loss_of(net, y, labels, mask, domain)
    torch.manual_seed(11)  # the same posterior path
    q_loc, _, _, _ = net.vrnn.filter(y)
    expected = 3.0 * torch.where(mask, (q_loc - labels) ** 2, 0.0).sum()
    assert torch.allclose(with_term - without, expected, rtol=1e-8)
    net.posterior_label_weight = 3.0
    torch.manual_seed(11)
    assert torch.allclose(reference_loss(net, y, labels, mask, domain), with_term, rtol=1e-8)


def test_a_masked_label_adds_nothing_and_the_gradient_reaches_the_encoder(float64):
    y, labels, _, domain = batch()
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL, posterior_label_weight=5.0)
    none = torch.zeros(B, T, N_X, dtype=torch.bool)
    a = loss_of(net, y, labels, none, domain)
    b = loss_of(net, y, labels + 100.0, none, domain)  # label values where masked do not matter
    net.posterior_label_weight = 0.0
    assert torch.allclose(a, b) and torch.allclose(a, loss_of(net, y, labels, none, domain))
    # with labels, the term pulls the encoder mean towards them
    net.posterior_label_weight = 5.0
    all_ = torch.ones(B, T, N_X, dtype=torch.bool)
    loss_of(net, y, labels, all_, domain).backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in net.vrnn.encoder.parameters())


def test_the_setting_is_validated_and_reaches_the_model():
    from dsvb_pyro.config import ConfigError
    from dsvb_pyro.training.dsvb_plan import DSVBPlan

    with pytest.raises(ConfigError, match="posterior_label_weight"):
        TrainConfig(posterior_label_weight=-1.0)
    m = DSVBPlan(N_Y, N_X, SMALL, TrainConfig(posterior_label_weight=2.5))
    assert m.net.posterior_label_weight == 2.5


def test_a_fixed_label_scale_makes_the_label_term_a_squared_error_on_the_prior_mean(float64):
    """label_scale s: the label term is sum over labelled elements of log N(x*; mu^x_n, s), in place of the
    prior's learned sigma^x_n (eq. (11)); the rest of the objective is unchanged, masked labels add nothing,
    and the plain-torch reference agrees."""
    from torch.distributions import Normal

    y, labels, mask, domain = batch()
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL, adv_weight=0.5)
    learned = loss_of(net, y, labels, mask, domain)
    net.label_scale = 0.2
    fixed = loss_of(net, y, labels, mask, domain)
    torch.manual_seed(11)  # the same posterior path, so the same prior along it
    _, _, _, h = net.vrnn.filter(y)
    x_loc, x_scale = net.vrnn.prior_along(h)
    lp = lambda sd: torch.where(mask, Normal(x_loc, sd).log_prob(labels), 0.0).sum()  # noqa: E731
    assert torch.allclose(learned - fixed, lp(torch.full_like(x_scale, 0.2)) - lp(x_scale), rtol=1e-8)
    torch.manual_seed(11)
    assert torch.allclose(reference_loss(net, y, labels, mask, domain), fixed, rtol=1e-8)
    none = torch.zeros(B, T, N_X, dtype=torch.bool)
    a, b = loss_of(net, y, labels, none, domain), loss_of(net, y, labels + 100.0, none, domain)
    net.label_scale = 0.0
    assert torch.allclose(a, b) and torch.allclose(a, loss_of(net, y, labels, none, domain))


def test_the_label_scale_is_validated_and_reaches_the_model():
    from dsvb_pyro.config import ConfigError
    from dsvb_pyro.training.dsvb_plan import DSVBPlan

    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="label_scale"):
            TrainConfig(label_scale=bad)
    m = DSVBPlan(N_Y, N_X, SMALL, TrainConfig(label_scale=0.1))
    assert m.net.label_scale == 0.1


def test_the_labelled_kl_weight_scales_the_kl_where_labelled_alone(float64):
    """label_kl_weight beta: the loss changes by (beta - 1) times the analytic KL of the labelled elements, by
    nothing where no label exists; the plain-torch reference agrees, and the setting is validated."""
    from torch.distributions import Normal
    from torch.distributions.kl import kl_divergence

    from dsvb_pyro.config import ConfigError
    from dsvb_pyro.training.dsvb_plan import DSVBPlan

    y, labels, mask, domain = batch()
    torch.manual_seed(0)
    net = DSVB(N_Y, N_X, SMALL, adv_weight=0.5, posterior_label_weight=3.0)
    full = loss_of(net, y, labels, mask, domain)
    net.label_kl_weight = 0.25
    weighted = loss_of(net, y, labels, mask, domain)
    torch.manual_seed(11)  # the same posterior path
    q_loc, q_scale, _, h = net.vrnn.filter(y)
    kl = kl_divergence(Normal(q_loc, q_scale), Normal(*net.vrnn.prior_along(h)))
    assert torch.allclose(weighted - full, -0.75 * torch.where(mask, kl, 0.0).sum(), rtol=1e-8)
    torch.manual_seed(11)
    assert torch.allclose(reference_loss(net, y, labels, mask, domain), weighted, rtol=1e-8)
    none = torch.zeros(B, T, N_X, dtype=torch.bool)
    at_quarter = loss_of(net, y, labels, none, domain)
    net.label_kl_weight = 1.0
    assert torch.allclose(at_quarter, loss_of(net, y, labels, none, domain))
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ConfigError, match="label_kl_weight"):
            TrainConfig(label_kl_weight=bad)
    assert DSVBPlan(N_Y, N_X, SMALL, TrainConfig(label_kl_weight=0.1)).net.label_kl_weight == 0.1
