"""DSVB as a Pyro model and guide (paper, Section II), side by side.

model: the generative story. Sequential prior over the latent *physical state*
  x_1:T, measurement likelihood y_n ~ N(f_dec(phi_x(x_n), h_n)), the prior
  supervised by state labels where they exist (a masked observed site), and the
  domain-adversarial binary cross-entropy entering through ``pyro.factor``.
guide: the posterior q(x_n | y_<=n, x_<n), drawn step by step.

Trained with ``TraceMeanField_ELBO`` (analytic KL, see distributions.py; training uses its
lean twin ``elbo.MeanFieldELBO``, the same loss); the
discriminator is a separate torch module trained on its own (training/dsvb_plan.py).
Inputs are scaled windows: y [B, T, n_y], labels [B, T, n_x], mask [B, T, n_x]
(True = labelled), domain [B] (1 = source, 0 = target).
"""

from __future__ import annotations

import pyro
import pyro.distributions as dist
import torch
import torch.nn as nn
from pyro import poutine
from torch.distributions.kl import _kl_normal_normal
from torch.func import functional_call

from ..config import ModelConfig
from .discriminator import Discriminator, domain_bce
from .distributions import PathNormal, SequentialPrior
from .vrnn import VRNN


class PathMemo:
    """What the guide computed along the path it drew at a site, kept for the model's next look at that site.

    The VRNN's prior and posterior share one memory h_n along the sampled path (eq. (8)); the guide has
    computed it, and the model would compute the same values again. The guide puts them here under the
    site's name with the value it drew; the model takes them back only for that very value (the same
    tensor: its replay of the guide's trace), and computes them itself for any other (prior predictive,
    another guide). Taking an entry removes it, so no step's graph outlives the step.
    """

    def __init__(self):
        self._entries: dict[str, tuple[torch.Tensor, dict]] = {}

    def put(self, site: str, value: torch.Tensor, **computed: torch.Tensor) -> None:
        self._entries[site] = (value, computed)

    def pop(self, site: str, value: torch.Tensor) -> dict | None:
        entry = self._entries.get(site)
        if entry is None or entry[0] is not value:
            return None
        del self._entries[site]
        return entry[1]


class DSVB(nn.Module):
    def __init__(
        self,
        n_y: int,
        n_x: int,
        cfg: ModelConfig = ModelConfig(),
        adv_weight: float = 1.0,
        posterior_label_weight: float = 0.0,
        label_scale: float = 0.0,
        label_kl_weight: float = 1.0,
    ):
        super().__init__()
        self.cfg = cfg
        self.vrnn = VRNN(n_y, n_x, cfg)
        self.discriminator = Discriminator(n_x, cfg)
        self.adv_weight = float(adv_weight)
        # alpha of the labels' squared error on the encoder mean (0: the paper's objective). With it, labels
        # supervise the posterior that the test-time rule reads, not only the prior (docs/model.md).
        self.posterior_label_weight = float(posterior_label_weight)
        # The label term's std: 0 = the prior's own sigma^x_n (the paper's); > 0 = fixed, so that the term is a
        # squared error on the prior mean and cannot be eased by widening the prior (docs/model.md).
        self.label_scale = float(label_scale)
        # beta: the KL term's weight where a state is labelled (1: the paper's). The KL pulls the encoder mean toward
        # the prior's, which does not see y_n, against the labels' pull (docs/model.md).
        self.label_kl_weight = float(label_kl_weight)
        # What the guide computed along the path it drew, for the model to reuse instead of running the
        # memory again (see PathMemo); nothing else passes between them but sample sites and arguments.
        self.memo = PathMemo()

    # ------------------------------------------------------------------ model
    def model(
        self,
        y,
        labels=None,
        mask=None,
        domain=None,
        scale: float = 1.0,
        observe_y: bool = True,
        batch: int = 1,
        steps: int = 100,
        adversary: dict | None = None,
    ):
        """p(y, x) with label supervision and the adversarial factor.

        y: [B, T, n_y] measurements, or None to generate `batch` windows of `steps`
        steps of both x and y ancestrally (prior predictive). With `observe_y=False` the
        measurement site is sampled instead of observed (replicated measurements
        for posterior predictive checks); the memory still sees the observed y_<n.
        `adversary`: the discriminator's weights to score the path with (leaves of the trainer's, so
        that the step's backward leaves the adversarial term's gradient in them); default its own,
        detached. The discriminator's logits are recorded as the deterministic site ``domain_logits``.
        """
        pyro.module("vrnn", self.vrnn)
        if y is None:
            return self._generate(batch, steps)
        B, T, _ = y.shape
        with pyro.plate("windows", B), poutine.scale(scale=scale):
            prior = SequentialPrior(self.vrnn, y)
            x = pyro.sample("x", prior)  # eqs. (5b), (7b): x_n ~ N(f_prior(h_n))
            along = self.memo.pop("x", x)  # the guide's memory and encoder means along x, when it drew x
            h = along["memory"] if along else self.vrnn.hidden_along(y, x)
            x_loc, x_scale, h = prior.along(x, memory=h)
            y_loc, y_scale = self.vrnn.likelihood_along(x, h)  # eqs. (5a), (7a)
            y_site = pyro.sample("y", dist.Normal(y_loc, y_scale).to_event(2), obs=y if observe_y else None)
            if labels is not None and mask is not None:
                # eq. (11): log N(x*_n; mu^x_n, sigma^x_n) of the prior where a label exists, nothing elsewhere.
                filled = torch.where(mask, labels, torch.zeros_like(labels))
                label_dist = dist.Normal(x_loc, self._label_sd(x_scale)).mask(mask).to_event(2)
                pyro.sample("labels", label_dist, obs=filled)
                if self.label_kl_weight < 1 or self.posterior_label_weight > 0:
                    # the encoder's means and stds along x: the guide's, or computed from h (the same values)
                    q_loc, q_scale = (
                        (along["posterior_loc"], along["posterior_scale"]) if along else self.vrnn.posterior_along(y, h)
                    )
                if self.label_kl_weight < 1:
                    # TraceMeanField_ELBO takes the whole KL of site x; this gives back 1 - beta of it where labelled
                    kl = _kl_normal_normal(dist.Normal(q_loc, q_scale), dist.Normal(x_loc, x_scale))
                    relief = torch.where(mask, kl, torch.zeros_like(kl)).sum((-2, -1))
                    pyro.factor("labelled_kl", (1.0 - self.label_kl_weight) * relief)
                if self.posterior_label_weight > 0:
                    sq = torch.where(mask, (q_loc - filled) ** 2, torch.zeros_like(q_loc)).sum((-2, -1))
                    pyro.factor("posterior_labels", -self.posterior_label_weight * sq)
            if domain is not None and self.adv_weight > 0:
                # eqs. (12)-(13): the VRNN maximises the discriminator's BCE on its posterior samples.
                logits = self._discriminate(x, adversary)
                pyro.deterministic("domain_logits", logits.detach(), event_dim=1)
                bce = domain_bce(logits, domain)
                pyro.factor("adversarial", self.adv_weight * bce)
        return y_site

    def _label_sd(self, x_scale: torch.Tensor) -> torch.Tensor:
        """The std of the label term (eq. (11)): the prior's, or the fixed `label_scale`."""
        return x_scale if self.label_scale <= 0 else torch.full_like(x_scale, self.label_scale)

    def _discriminate(self, x: torch.Tensor, weights: dict | None = None) -> torch.Tensor:
        """The discriminator's logits of path `x` under `weights`, by default its own weights detached: the
        VRNN step needs the gradient w.r.t. x only (the discriminator learns in its own step)."""
        if weights is None:
            weights = {k: v.detach() for k, v in self.discriminator.named_parameters()}
        return functional_call(self.discriminator, weights, (x,))

    def _generate(self, batch: int, steps: int):
        with pyro.plate("windows", batch):
            s = self.vrnn.generate(None, batch, steps)
            pyro.sample("x", PathNormal(s["x_loc"], s["x_scale"], s["x"]))
            return pyro.sample("y", PathNormal(s["y_loc"], s["y_scale"], s["y"]))

    # ------------------------------------------------------------------ guide
    def guide(
        self,
        y,
        labels=None,
        mask=None,
        domain=None,
        scale: float = 1.0,
        observe_y: bool = True,
        batch: int = 1,
        steps: int = 100,
        adversary: dict | None = None,
    ):
        """q(x_1:T | y): x_n ~ N(f_enc(phi_y(y_n), h_n)) drawn step by step (eqs. (6), (7c))."""
        pyro.module("vrnn", self.vrnn)
        B = y.shape[0]
        with pyro.plate("windows", B), poutine.scale(scale=scale):
            loc, sd, path, h = self.vrnn.filter(y, sample=True)
            x = pyro.sample("x", PathNormal(loc, sd, path))
        self.memo.put("x", x, memory=h, posterior_loc=loc, posterior_scale=sd)
        return x

    # -------------------------------------------------------------- inference
    @torch.no_grad()
    def posterior_mean(self, y: torch.Tensor) -> dict[str, torch.Tensor]:
        """The paper's test-time rule: the encoder mean fed back as x_n. Returns loc, scale [B, T, n_x]."""
        loc, sd, _, _ = self.vrnn.filter(y, sample=False)
        return {"loc": loc, "scale": sd}

    @torch.no_grad()
    def posterior_samples(
        self, y: torch.Tensor, num_samples: int, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """`num_samples` posterior paths per window: [S, B, T, n_x]."""
        B = y.shape[0]
        rep = y.repeat(num_samples, 1, 1)
        _, _, path, _ = self.vrnn.filter(rep, sample=True, generator=generator)
        return path.reshape(num_samples, B, *path.shape[1:])


def reference_loss(dsvb: DSVB, y, labels=None, mask=None, domain=None, scale: float = 1.0) -> torch.Tensor:
    """The negative DSVB objective (paper eq. (4), with the sELBO as in eq. (10)) written in plain torch, one particle.

    Same math as ``TraceMeanField_ELBO`` on (model, guide): the tests check the Pyro wiring against it, and
    benchmarks/step_time.py times it as the speed baseline.
    """
    vrnn = dsvb.vrnn
    q_loc, q_scale, path, h = vrnn.filter(y, sample=True)
    x_loc, x_scale = vrnn.prior_along(h)
    y_loc, y_scale = vrnn.likelihood_along(path, h)
    objective = torch.distributions.Normal(y_loc, y_scale).log_prob(y).sum()
    kl = _kl_normal_normal(torch.distributions.Normal(q_loc, q_scale), torch.distributions.Normal(x_loc, x_scale))
    if labels is not None and mask is not None:
        kl = torch.where(mask, dsvb.label_kl_weight * kl, kl)  # beta where labelled
    objective = objective - kl.sum()
    if labels is not None and mask is not None:
        filled = torch.where(mask, labels, torch.zeros_like(labels))
        lp = torch.distributions.Normal(x_loc, dsvb._label_sd(x_scale)).log_prob(filled)
        objective = objective + torch.where(mask, lp, torch.zeros_like(lp)).sum()
        if dsvb.posterior_label_weight > 0:
            sq = torch.where(mask, (q_loc - filled) ** 2, torch.zeros_like(q_loc))
            objective = objective - dsvb.posterior_label_weight * sq.sum()
    if domain is not None and dsvb.adv_weight > 0:
        objective = objective + dsvb.adv_weight * domain_bce(dsvb._discriminate(path), domain).sum()
    return -objective * scale
