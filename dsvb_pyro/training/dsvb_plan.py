"""The training plan of DSVB: an SVI step on the VRNN, then a step of the discriminator (paper eq. (13)).

The SVI step is Pyro's ``TraceMeanField_ELBO`` (its lean twin :class:`~dsvb_pyro.models.elbo.MeanFieldELBO`)
on :meth:`DSVB.model` and :meth:`DSVB.guide`; the label terms are sites of the model and the
adversarial term a ``pyro.factor`` (models/dsvb.py). What the trainer needs of the step (the guide's
path, the discriminator's logits, the loss's terms) it reads from the ELBO's last traces.
"""

from __future__ import annotations

import pyro
import torch
import torch.distributions as D

from ..config import ModelConfig, TrainConfig
from ..models.discriminator import domain_bce
from ..models.dsvb import DSVB
from ..models.elbo import MeanFieldELBO


class DSVBPlan:
    """Alternating steps (paper eq. (13)): an SVI step on the VRNN, then a discriminator step."""

    name = "dsvb"
    # True: the discriminator's gradient comes from the SVI step's own backward (the adversarial factor
    # scored the guide's path with the discriminator's current weights, which is what its step learns on);
    # False: the discriminator runs again on the detached path in its own step.
    reuse_adversarial_gradients = True
    # False: no adversarial term and no discriminator step (adapting on one domain, where both mean nothing)
    adversarial = True
    # Pyro's and torch's checks of every distribution's arguments and values (scale > 0, values real): run
    # at every site of every step, over the whole batch, they test what training guarantees otherwise, so
    # training turns them off: the networks' scales are softplus + min_scale, the data are checked on loading, and a
    # non-finite loss still stops the run (``loop.fit``). True: check at every step, e.g. while debugging a model.
    validate_distributions = False
    # True: the warm start (supervised_step): the filter as a regressor on the labelled windows
    supervised = False
    # Weights of the warm start's likelihood terms (encoder std, prior, decoder) beside the squared error. The
    # encoder's std shares its network with the mean, the decoder its state encoding phi_x: either term holds
    # the mean's fit back (docs/benchmarks.md, "Warm start"), so both are left to the joint stage; the prior,
    # on the detached path, starts trained.
    supervised_nll = (0.0, 1.0, 0.0)

    def __init__(self, n_y: int, n_x: int, model_cfg: ModelConfig, train_cfg: TrainConfig, device="cpu"):
        self.cfg = train_cfg
        self.device = torch.device(device)
        self.net = DSVB(
            n_y,
            n_x,
            model_cfg,
            adv_weight=train_cfg.adv_weight,
            posterior_label_weight=train_cfg.posterior_label_weight,
            label_scale=train_cfg.label_scale,
            label_kl_weight=train_cfg.label_kl_weight,
        ).to(self.device)
        self.elbo = MeanFieldELBO(num_particles=train_cfg.num_particles)
        self.opt = torch.optim.Adam(self.net.vrnn.parameters(), lr=train_cfg.lr)
        prior = set(self.net.vrnn.prior.parameters())  # the warm start clips the prior and the rest apart
        rest = [p for p in self.net.vrnn.parameters() if p not in prior]
        self._supervised_clip_groups = (rest, list(self.net.vrnn.prior.parameters()))
        self.disc_opt = torch.optim.Adam(self.net.discriminator.parameters(), lr=train_cfg.disc_lr)
        self.step = 0  # optimiser steps before the next one in the stage (loop.fit sets it)
        self.anchor: tuple[float, list, list] | None = None  # (weight, parameters, their anchored values)
        self.modules = {"net": self.net}
        self.optimizers = {"opt": self.opt, "disc_opt": self.disc_opt}

    def train_step(self, b: dict) -> dict[str, float]:
        if self.supervised:
            return self.supervised_step(b)
        B, T, _ = b["y"].shape
        scale = 1.0 / (B * T)  # per window-step, so clipping at 5 means the same at any batch size
        # `step` (set by loop.fit: optimiser steps before this one in the stage) picks the adversarial steps
        adversarial_step = self.adversarial and self.step % self.cfg.adv_every == 0
        domain = b["domain"] if self.net.adv_weight > 0 and adversarial_step else None
        reuse = domain is not None and self.cfg.num_particles == 1 and self.reuse_adversarial_gradients
        # The discriminator's weights as leaves of their own: the SVI step's backward leaves the adversarial
        # term's gradient in them, never in the discriminator's parameters.
        adversary = (
            {k: v.detach().requires_grad_() for k, v in self.net.discriminator.named_parameters()} if reuse else None
        )
        with pyro.validation_enabled(self.validate_distributions):
            loss = self.elbo.differentiable_loss(
                self.net.model, self.net.guide, b["y"], b["x"], b["mask"], domain, scale=scale, adversary=adversary
            )
        self.opt.zero_grad()
        anchor = self._anchor_penalty()
        (loss if anchor is None else loss + anchor).backward()
        torch.nn.utils.clip_grad_norm_(self.net.vrnn.parameters(), self.cfg.clip_norm)
        self.opt.step()
        anchor_metric = {} if anchor is None else {"anchor": float(anchor.detach())}
        terms = self._terms()
        loglik, label_nll, post = terms["loglik"], terms.get("label_nll", 0.0), terms.get("posterior_label", 0.0)
        post_metric = {"posterior_label": post} if self.net.posterior_label_weight > 0 else {}
        # kl: the KL as the loss weights it (with label_kl_weight < 1 its labelled_kl factor is in the loss)
        if domain is None:
            kl = float(loss.detach()) + loglik - label_nll - post  # loss = -(loglik - kl - label_nll - post) * scale
            return {
                "loss": float(loss.detach()),
                "elbo": loglik - kl,
                "kl": kl,
                "nll_label": label_nll,
                **post_metric,
                **anchor_metric,
            }
        self.disc_opt.zero_grad()
        if reuse:
            # d(VRNN loss)/dw = -adv_weight * scale * d(sum of BCE)/dw; the discriminator's loss is sum of BCE / (B T).
            factor = -1.0 / (self.net.adv_weight * scale * B * T)
            for name, p in self.net.discriminator.named_parameters():
                g = adversary[name].grad
                p.grad = None if g is None else g * factor
            logits = self.elbo.last_model_trace.nodes["domain_logits"]["value"]
            with torch.no_grad():
                disc_loss = domain_bce(logits, b["domain"]).mean() / T
        else:  # the discriminator learns on the detached posterior path of the same batch
            path = self.elbo.last_guide_trace.nodes["x"]["value"].detach()
            logits = self.net.discriminator(path)
            disc_loss = domain_bce(logits, b["domain"]).mean() / T
            disc_loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.discriminator.parameters(), self.cfg.clip_norm)
        self.disc_opt.step()
        adv = self.net.adv_weight * terms.get("bce", float("nan"))
        # loss = -(loglik - kl - label_nll + adv - post) * scale, all terms already scaled
        kl = float(loss.detach()) + loglik - label_nll + adv - post
        acc = ((logits.detach() > 0).float() == b["domain"][:, None]).float().mean()
        return {
            "loss": float(loss.detach()),
            "elbo": loglik - kl,
            "kl": kl,
            "nll_label": label_nll,
            **post_metric,
            **anchor_metric,
            "bce": float(disc_loss.detach()),
            "disc_acc": float(acc),
        }

    def supervised_step(self, b: dict) -> dict[str, float]:
        """The warm start: the posterior filter along its mean path (the test-time rule) regressed on the labels;
        beside it, at the weights of `supervised_nll`, the encoder's std by the labels' Gaussian likelihood and
        the prior and the decoder by theirs along that path, detached."""
        vrnn = self.net.vrnn
        y, x, mask = b["y"], b["x"], b["mask"]
        m = mask.float()
        n = m.sum().clamp_min(1.0)
        loc, scale, path, h = vrnn.filter(y, sample=False)
        mse = ((loc - x) ** 2 * m).sum() / n
        enc_nll = -(D.Normal(loc.detach(), scale).log_prob(x) * m).sum() / n
        hd, pd = h.detach(), path.detach()
        p_loc, p_scale = vrnn.prior_along(hd)
        prior_nll = -(D.Normal(p_loc, p_scale).log_prob(x) * m).sum() / n
        y_loc, y_scale = vrnn.likelihood_along(pd, hd)
        y_nll = -D.Normal(y_loc, y_scale).log_prob(y).mean()
        we, wp, wd = self.supervised_nll
        loss = mse + (we * enc_nll + wp * prior_nll + wd * y_nll) / self.net.vrnn.n_x
        self.opt.zero_grad()
        loss.backward()
        # The prior learns on the detached path: clipped apart, its large early gradients cannot shrink the
        # filter's (one global norm held the arm table's filter at 0.24 cm against 0.19 cm; docs/benchmarks.md)
        for group in self._supervised_clip_groups:
            torch.nn.utils.clip_grad_norm_(group, self.cfg.clip_norm)
        self.opt.step()
        return {"loss": float(loss.detach()), "mse": float(mse.detach()), "y_nll": float(y_nll.detach())}

    def anchor_filter(self, weight: float) -> None:
        """Pull the filter's parameters (phi_y, phi_x, memory, encoder: what the warm start trained) back to
        their values now, by `weight` times their squared distance, in every step until :meth:`release_anchor`."""
        params = self.net.vrnn.filter_parameters()
        self.anchor = (float(weight), params, [p.detach().clone() for p in params])

    def release_anchor(self) -> None:
        self.anchor = None

    def _anchor_penalty(self) -> torch.Tensor | None:
        if self.anchor is None:
            return None
        weight, params, values = self.anchor
        return weight * sum(((p - v) ** 2).sum() for p, v in zip(params, values, strict=True))

    @property
    def mixes_domains(self) -> bool:
        return not self.supervised

    def _terms(self) -> dict[str, float]:
        """The loss's terms of the last step, scaled as the loss is, read from the ELBO's model trace (the
        last particle's): loglik, and where their sites exist label_nll, posterior_label and bce (the
        adversarial factor over its weight)."""
        nodes = self.elbo.last_model_trace.nodes
        total = lambda name: float(nodes[name]["log_prob_sum"].detach())  # noqa: E731
        terms = {"loglik": total("y")}
        if "labels" in nodes:
            terms["label_nll"] = -total("labels")
        if "posterior_labels" in nodes:
            terms["posterior_label"] = -total("posterior_labels")
        if "adversarial" in nodes:
            terms["bce"] = total("adversarial") / self.net.adv_weight
        return terms

    def predict(self, y: torch.Tensor) -> torch.Tensor:
        return self.net.posterior_mean(y.to(self.device))["loc"]

    @torch.no_grad()
    def hidden(self, y: torch.Tensor) -> torch.Tensor:
        """The filter's memory states h_n [B, T, H] along the test-time mean path."""
        return self.net.vrnn.filter(y.to(self.device), sample=False)[3]
