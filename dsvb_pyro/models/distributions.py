"""Distributions over whole latent sequences, so that one Pyro site covers a window.

The VRNN's posterior and prior are sequential: q(x_n | y_<=n, x_<n) and
p(x_n | x_<n, y_<n) depend on the sampled past. One sample site per time step
(the DMM idiom) is exact but pays Pyro's per-site cost 100 times a window. Instead:

* :class:`PathNormal` is the guide's site: the guide runs the recurrence once,
  drawing x_n = mu_n + sigma_n * eps_n step by step; the site's value *is* that
  path, and its density is prod_n N(x_n; mu_n, sigma_n) along it.
* :class:`SequentialPrior` is the model's site: p(x_1:T | y) = prod_n
  N(x_n; mu^x_n, sigma^x_n) with (mu^x_n, sigma^x_n) = f_prior(h_n) and h_n
  computed along the path being scored (one RNN call over the sequence). Sampling from it
  is ancestral, step by step (the model runs without a guide).
* The KL between them, registered below, is the sum over steps of the paper's
  analytic per-step KL (eq. (9)) evaluated along the guide's path, which is what
  `TraceMeanField_ELBO` subtracts. Its expectation over the path is the sELBO's
  KL term (eq. (3)), and it is exact for the sampled path.
"""

from __future__ import annotations

import torch
from pyro.distributions import Normal, TorchDistribution, constraints
from torch.distributions import register_kl
from torch.distributions.kl import _kl_normal_normal


class _SequenceDistribution(TorchDistribution):
    """Shared shape plumbing: batch_shape [B], event_shape [T, n_x]."""

    arg_constraints: dict = {}
    support = constraints.independent(constraints.real, 2)

    def expand(self, batch_shape, _instance=None):
        # Pyro's plate asks for the batch shape the distribution already has.
        if torch.Size(batch_shape) == self.batch_shape:
            return self
        raise NotImplementedError(
            f"{type(self).__name__} cannot be expanded from {tuple(self.batch_shape)} to {tuple(batch_shape)}"
        )


class PathNormal(_SequenceDistribution):
    """Independent Normal(loc_n, scale_n) per step whose sample is a path drawn beforehand.

    loc, scale, path: [B, T, D]; `path` must have been drawn as loc + scale * eps
    (reparameterised), each loc_n, scale_n computed from the path before step n.
    """

    has_rsample = True

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor, path: torch.Tensor, validate_args=None):
        if not (loc.shape == scale.shape == path.shape) or loc.dim() < 2:
            raise ValueError(
                f"loc, scale, path must share a [B, T, D] shape; got {loc.shape}, {scale.shape}, {path.shape}"
            )
        self.loc, self.scale, self.path = loc, scale, path
        super().__init__(loc.shape[:-2], loc.shape[-2:], validate_args=validate_args)

    @property
    def mean(self):
        return self.loc

    @property
    def variance(self):
        return self.scale**2

    def rsample(self, sample_shape=torch.Size()):
        if torch.Size(sample_shape):
            raise NotImplementedError("PathNormal holds one path; draw several by batching windows")
        return self.path

    def log_prob(self, value):
        return Normal(self.loc, self.scale).log_prob(value).sum((-2, -1))


class SequentialPrior(_SequenceDistribution):
    """The VRNN's sequential prior p(x_1:T | y) (paper eqs. (5b), (7b), (8)), given measurements y [B, T, n_y].

    `along(path)` gives (loc, scale, h) of every step along a path, computed once
    per path (the model, its KL and its likelihood all use the same values).
    """

    has_rsample = True

    def __init__(self, vrnn, y: torch.Tensor, validate_args=None):
        self.vrnn, self.y = vrnn, y
        self._cached_path = None
        self._cached = None
        super().__init__(y.shape[:-2], torch.Size((y.shape[-2], vrnn.n_x)), validate_args=validate_args)

    def along(self, path: torch.Tensor, memory: torch.Tensor | None = None):
        """(loc, scale, h) of every step along `path`; `memory`: h along that path where the caller has it
        (the guide computed it: ``dsvb.PathMemo``), else it is computed here with one RNN call."""
        if path is not self._cached_path:
            h = memory if memory is not None else self.vrnn.hidden_along(self.y, path)
            loc, scale = self.vrnn.prior_along(h)
            self._cached_path, self._cached = path, (loc, scale, h)
        return self._cached

    def log_prob(self, value):
        loc, scale, _ = self.along(value)
        return Normal(loc, scale).log_prob(value).sum((-2, -1))

    def rsample(self, sample_shape=torch.Size()):
        if torch.Size(sample_shape):
            raise NotImplementedError("draw several prior paths by batching windows")
        return self.vrnn.generate(self.y, batch=self.y.shape[0], steps=self.y.shape[1])["x"]


@register_kl(PathNormal, SequentialPrior)
def _kl_path_sequential(q: PathNormal, p: SequentialPrior) -> torch.Tensor:
    """Sum over steps and dims of KL(N(mu^xy_n, sigma^xy_n) || N(mu^x_n, sigma^x_n)) along q's path: [B]."""
    loc, scale, _ = p.along(q.path)
    return _kl_normal_normal(Normal(q.loc, q.scale), Normal(loc, scale)).sum((-2, -1))
