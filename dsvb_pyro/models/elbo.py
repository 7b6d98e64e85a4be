"""The training ELBO: Pyro's ``TraceMeanField_ELBO``, computing only the densities its loss reads.

``TraceMeanField_ELBO`` scores a latent site by its analytic KL (``distributions.py`` registers
the one of DSVB's state path), yet Pyro's trace machinery first evaluates every site's log
density in both traces, the latent path's under the prior and under the posterior, and drops
them: two Normal log-densities over every window-step and state per training step. Here, where
every latent site has a registered KL and Pyro's validation is off (as in training), only the
observed sites and factors are scored; the loss is the same sum, term for term, in the same order.
Otherwise Pyro's own traces are used. The last traces are kept (``last_model_trace``,
``last_guide_trace``), so that the trainer reads the loss's terms, the guide's path and the
discriminator's logits from them instead of computing them again.
"""

from __future__ import annotations

from pyro import poutine
from pyro.infer import TraceMeanField_ELBO
from pyro.infer.util import is_validation_enabled
from pyro.poutine.util import prune_subsample_sites
from torch.distributions.kl import _dispatch_kl


def _has_analytic_kl(q, p) -> bool:
    return _dispatch_kl(type(q), type(p)) is not NotImplemented


class MeanFieldELBO(TraceMeanField_ELBO):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.last_model_trace = None
        self.last_guide_trace = None

    def _get_trace(self, model, guide, args, kwargs):
        if is_validation_enabled():  # Pyro's checks need its full traces
            model_trace, guide_trace = super()._get_trace(model, guide, args, kwargs)
        else:
            guide_trace = prune_subsample_sites(poutine.trace(guide).get_trace(*args, **kwargs))
            model_trace = prune_subsample_sites(
                poutine.trace(poutine.replay(model, trace=guide_trace)).get_trace(*args, **kwargs)
            )
            latent = [
                (name, site)
                for name, site in model_trace.nodes.items()
                if site["type"] == "sample" and not site["is_observed"]
            ]
            auxiliary = any(
                site["type"] == "sample" and name not in model_trace.nodes for name, site in guide_trace.nodes.items()
            )
            if not auxiliary and all(
                _has_analytic_kl(guide_trace.nodes[name]["fn"], site["fn"]) for name, site in latent
            ):
                model_trace.compute_log_prob(site_filter=lambda name, site: site["is_observed"])
            else:  # a latent site scored by sampling, or a guide-only site, needs the densities
                model_trace.compute_log_prob()
                guide_trace.compute_score_parts()
        self.last_model_trace, self.last_guide_trace = model_trace, guide_trace
        return model_trace, guide_trace
