"""The device path on a CPU-only machine: device names, fallbacks, and models saved and loaded across device strings."""

import numpy as np
import pytest
import torch

from dsvb_pyro.data.schema import DataError
from dsvb_pyro.training.device import resolve_device


def test_device_names():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto") == torch.device("cuda" if torch.cuda.is_available() else "cpu")
    for bad in ("gpu", "cuda:x", "tpu"):
        with pytest.raises(DataError, match="expected auto, cpu, cuda or cuda:N"):
            resolve_device(bad)
    if not torch.cuda.is_available():
        with pytest.raises(DataError, match="no CUDA device"):
            resolve_device("cuda:0")


def test_a_model_saved_with_one_device_string_loads_with_another(tmp_path):
    from dsvb_pyro.config import get_preset
    from dsvb_pyro.data.scenarios import get_scenario
    from dsvb_pyro.data.simulator import simulate_psf
    from dsvb_pyro.estimator import Estimator
    from dsvb_pyro.training.pipeline import prepare

    prep = prepare(simulate_psf(seed=0, train_len=300, test_len=100), get_scenario(1), get_preset("smoke"))
    y = torch.as_tensor(prep.windows.y[:3])
    for method in ("dsvb-gru", "gru"):
        m = Estimator(method, seed=0, device="cpu").fit(prep, progress=False)
        m.save(tmp_path / method)
        loaded = Estimator.load(tmp_path / method, device="auto")
        assert next(loaded.net.parameters()).device == resolve_device("auto")
        assert torch.allclose(m.predict_scaled(y).cpu(), loaded.predict_scaled(y).cpu())


def test_fit_refuses_a_device_that_is_not_there(tmp_path, capsys):
    from dsvb_pyro import fit

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA: the refusal is for machines without it")
    assert fit.main(["--preset", "smoke", "--device", "cuda", "--out", str(tmp_path / "r")]) == 3
    err = capsys.readouterr().err
    assert "--device cuda: torch sees no CUDA device" in err and len(err.strip().splitlines()) == 1


def test_ppc_takes_the_device_option_and_refuses_a_device_that_is_not_there(tmp_path, capsys):
    from dsvb_pyro import ppc

    assert ppc.build_parser().parse_args(["--checkpoint", "x", "--out", "y"]).device == "auto"
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA: the refusal is for machines without it")
    assert ppc.main(["--checkpoint", str(tmp_path), "--out", str(tmp_path / "o"), "--device", "cuda:1"]) == 3
    assert "--device cuda:1: torch sees no CUDA device" in capsys.readouterr().err


def test_the_draws_follow_the_network_and_come_back_on_the_cpu():
    """Predictive sampling reads the device from the network's weights (on this machine the CPU) and
    returns numpy arrays of the documented shapes."""
    from dsvb_pyro.config import get_preset
    from dsvb_pyro.evaluation.predictive import net_device, prior_predictive, series_posterior
    from dsvb_pyro.models.dsvb import DSVB

    net = DSVB(2, 3, get_preset("smoke").model)
    assert net_device(net) == torch.device("cpu")
    out = series_posterior(net, np.zeros((30, 2), dtype=np.float32), 4, seq_len=10, stride=5, seed=0)
    assert out["samples"].shape == (4, 30, 3) and isinstance(out["loc"], np.ndarray)
    prior = prior_predictive(net, 2, 3, 5, seed=0)
    assert prior["x"].shape == (2, 3, 5, 3) and prior["y"].shape == (2, 3, 5, 2)
