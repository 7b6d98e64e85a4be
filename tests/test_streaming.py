"""The streaming estimator equals whole-sequence inference; reset restarts; particles."""

import numpy as np
import pytest
import torch

from dsvb_pyro.config import ModelConfig
from dsvb_pyro.data.io import load_dataset
from dsvb_pyro.data.scaling import MinMaxScaler, Scalers
from dsvb_pyro.data.schema import DataError
from dsvb_pyro.estimator import Estimator
from dsvb_pyro.evaluation.point import predict_series
from dsvb_pyro.models.dsvb import DSVB
from dsvb_pyro.streaming import StateEstimator


@pytest.fixture(scope="module")
def loaded(smoke_run):
    return Estimator.load(smoke_run / "dsvb-gru")


@pytest.fixture(scope="module")
def recording(smoke_data_dir, loaded):
    ds = load_dataset(smoke_data_dir)
    return ds.get(loaded.scenario.target[0], "Test")


def test_streaming_equals_whole_sequence_inference(loaded, recording):
    est = StateEstimator(model=loaded)
    mean, std = est.run(recording.y)
    y_s = loaded.scalers.y.transform(recording.y).astype(np.float32)
    whole = predict_series(loaded.predict_scaled, y_s, loaded.preset.train.seq_len, whole=True)
    np.testing.assert_allclose(mean, loaded.scalers.x.inverse_transform(whole), rtol=1e-5, atol=1e-4)
    loc, scale, _, _ = loaded.net.vrnn.filter(torch.as_tensor(y_s[None]), sample=False)
    np.testing.assert_allclose(std, loaded.scalers.x.inverse_scale(scale[0].detach().numpy()), rtol=1e-5, atol=1e-6)
    assert mean.shape == std.shape == recording.x.shape and (std > 0).all()


def test_streaming_at_paper_sizes_and_lstm():
    rng = np.random.default_rng(0)
    scalers = Scalers(
        MinMaxScaler(clip=True).fit(rng.uniform(0, 10, (20, 2))),
        MinMaxScaler(clip=True).fit(rng.uniform(-3, 3, (20, 5))),
    )
    y = rng.uniform(-1, 11, (150, 2))  # some values outside the scaler's range: clipped the same way
    for rnn in ("gru", "lstm"):
        torch.manual_seed(1)
        net = DSVB(2, 5, ModelConfig(rnn=rnn))
        est = StateEstimator.from_network(net.vrnn, scalers)
        mean, std = est.run(y)
        ys = torch.as_tensor(scalers.y.transform(y)[None], dtype=torch.float32)
        pm = net.posterior_mean(ys)
        np.testing.assert_allclose(mean, scalers.x.inverse_transform(pm["loc"][0].numpy()), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(std, scalers.x.inverse_scale(pm["scale"][0].numpy()), rtol=1e-5, atol=1e-6)


def test_reset_restarts(loaded, recording):
    est = StateEstimator(model=loaded)
    first, _ = est.run(recording.y[:40])
    est.run(recording.y[40:60])
    assert est.n_steps == 60
    est.reset()
    again, _ = est.run(recording.y[:40])
    np.testing.assert_array_equal(first, again)
    # without reset the memory carries over: a different estimate
    later, _ = est.run(recording.y[:40])
    assert not np.allclose(first, later)


def test_particles_reproducible_and_spread(loaded, recording):
    est = StateEstimator(model=loaded, particles=64, seed=3)
    m1, s1 = est.run(recording.y[:30])
    est.reset()
    m2, s2 = est.run(recording.y[:30])
    np.testing.assert_array_equal(m1, m2)
    assert (s1 > 0).all() and m1.shape == (30, loaded.scalers.x.n_features_in_)
    # the particles' mean stays near the mean path (same model, small networks)
    mp, _ = StateEstimator(model=loaded).run(recording.y[:30])
    spread = loaded.scalers.x.inverse_scale(np.ones(mp.shape[1]))
    assert np.abs(m1 - mp).mean() < 0.5 * spread.mean()


def test_bad_input(loaded, smoke_run):
    est = StateEstimator(model=loaded)
    with pytest.raises(DataError, match="expects 2 measurements"):
        est.step([1.0, 2.0, 3.0])
    with pytest.raises(DataError, match="NaN"):
        est.step([np.nan, 1.0])
    with pytest.raises(DataError, match="DSVB checkpoint"):
        StateEstimator(smoke_run / "gru")
