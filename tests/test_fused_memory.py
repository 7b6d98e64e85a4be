"""The fused training path frees each step's memory: no output kept alive by its own autograd node."""

import gc
import weakref

import torch

from dsvb_pyro.config import ModelConfig
from dsvb_pyro.models.discriminator import Discriminator
from dsvb_pyro.models.vrnn import VRNN

SMALL = ModelConfig(
    hidden=8, y_encoding=(4,), x_encoding=(4,), prior=(8,), encoder=(8,), decoder=(8,), disc_hidden=8, disc_fnn=(8,)
)


def test_filter_and_discriminator_outputs_are_freed_after_backward():
    torch.manual_seed(0)
    vrnn, disc = VRNN(2, 3, SMALL), Discriminator(3, SMALL)
    y = torch.rand(4, 6, 2)
    loc, sd, path, h = vrnn.filter(y, sample=True, fused=True)
    logits = disc(path, fused=True)
    (loc.sum() + sd.sum() + h.sum() + logits.sum()).backward()
    refs = [weakref.ref(t) for t in (loc, sd, path, h, logits)]
    gc.disable()  # freed by reference counting alone: a cycle would wait for the collector, which big
    try:  # tensors hardly ever trigger, so each training step's buffers piled up (GBs per epoch)
        del loc, sd, path, h, logits
        assert all(r() is None for r in refs)
    finally:
        gc.enable()


def test_without_gradients_large_batches_run_in_chunks_with_the_same_draws(monkeypatch):
    """Posterior sampling runs tens of thousands of rows without gradients: the fused filter runs them in
    chunks (its backward's buffers would otherwise take tens of GB) and gives the rows, noise included,
    that one call over the whole batch gives."""
    from dsvb_pyro.models import fused

    torch.manual_seed(0)
    vrnn = VRNN(2, 3, SMALL)
    y = torch.rand(10, 6, 2)
    calls = []
    inner = fused._fused_filter
    monkeypatch.setattr(fused, "_fused_filter", lambda v, yy, eps: calls.append(len(yy)) or inner(v, yy, eps))
    with torch.no_grad():
        whole = vrnn.filter(y, sample=True, generator=torch.Generator().manual_seed(1), fused=True)
        monkeypatch.setattr(fused, "NO_GRAD_CHUNK", 4)
        chunked = vrnn.filter(y, sample=True, generator=torch.Generator().manual_seed(1), fused=True)
    assert calls == [10, 4, 4, 2]
    for a, b in zip(whole, chunked):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-6)
