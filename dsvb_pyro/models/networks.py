"""The neural networks of DSVB and of the baselines, under one name.

The networks live by their role: ``layers`` (fully connected networks, Gaussian
heads, the recurrent memory), ``vrnn`` (the VRNN and its recursion), ``fused``
and ``native`` (the faster twin of the recursions), ``discriminator`` (the domain
classifier and its cross-entropy) and ``baselines`` (the supervised RNNs). This
module only gathers their public names.
"""

from .baselines import RecurrentRegressor
from .discriminator import Discriminator, domain_bce
from .fused import FUSED_ENV, fused_enabled
from .layers import GaussianHead, Memory, mlp
from .native import NATIVE_ENV, native_loops, native_status
from .vrnn import VRNN

__all__ = ["FUSED_ENV", "NATIVE_ENV", "VRNN", "Discriminator", "GaussianHead", "Memory", "RecurrentRegressor",
           "domain_bce", "fused_enabled", "mlp", "native_loops", "native_status"]
