"""The streaming estimator equals whole-sequence inference; reset restarts; particles."""

from pathlib import Path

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


def _errors_after_labels(loaded, rec, every: int, ahead: int):
    """Mean absolute error (scaled units) of the `ahead` rows after each label, with and without it."""
    sc = loaded.scalers.x.scale_
    plain, _ = StateEstimator(model=loaded).run(rec.y)
    with_label, without = [], []
    for t in range(0, len(rec.y) - ahead - 1, every):
        est = StateEstimator(model=loaded)
        est.run(rec.y[:t])
        mean, std = est.step(rec.y[t], rec.x[t])
        assert np.allclose(mean, rec.x[t]) and np.all(std == 0)  # a labelled row says its label
        after = est.run(rec.y[t + 1 : t + 1 + ahead])[0]
        truth = rec.x[t + 1 : t + 1 + ahead]
        with_label.append(np.abs((after - truth) * sc).mean())
        without.append(np.abs((plain[t + 1 : t + 1 + ahead] - truth) * sc).mean())
    return np.array(with_label), np.array(without)


def test_a_revealed_label_moves_the_next_estimates_toward_it(loaded, recording):
    with_label, without = _errors_after_labels(loaded, recording, every=10, ahead=3)
    assert with_label.mean() < 0.8 * without.mean(), (with_label.mean(), without.mean())
    assert np.mean(with_label < without) >= 0.7


def test_a_label_replaces_the_filters_estimate_in_its_memory(loaded, recording):
    # without the carried correction, what the label changes is the memory: the next step's encoder differs
    a = StateEstimator(model=loaded, offset_half_life=None)
    b = StateEstimator(model=loaded, offset_half_life=None)
    a.run(recording.y[:20])
    b.run(recording.y[:20])
    a.step(recording.y[20])
    b.step(recording.y[20], recording.x[20] + 5.0)
    assert not np.allclose(a.step(recording.y[21])[0], b.step(recording.y[21])[0])


def test_a_stream_with_a_shifted_scale_recovers_its_coverage(loaded, smoke_data_dir):
    # intervals shrunk to a fifth: the stream's labels (one every 10 rows) must bring their coverage back
    rec = load_dataset(smoke_data_dir).get(loaded.scenario.target[0], "Train")
    shrunk = {g: 0.2 for g in loaded.state_groups}

    def coverage(labels: bool) -> float:
        est = StateEstimator(model=loaded, recalibration=shrunk, online_gamma=0.05)
        hits = []
        for t in range(len(rec.y)):
            labelled = labels and t % 10 == 0
            mean, std = est.step(rec.y[t], rec.x[t] if labelled else None)
            if not labelled and t >= len(rec.y) // 2:  # scored on the rows whose label was not revealed
                hits.append(np.abs(mean - rec.x[t]) <= 1.6449 * std)
        return float(np.mean(hits))

    before, after = coverage(False), coverage(True)
    assert before < 0.5 and 0.8 <= after <= 0.98, (before, after)


def test_the_online_window_is_the_number_of_labels_the_scale_remembers(loaded, recording):
    est = StateEstimator(model=loaded, online_window=3)
    for t in range(10):
        est.step(recording.y[t], recording.x[t])
    assert all(len(scores) == 3 for scores in est.online.scores.values())
    with pytest.raises(DataError, match="window must be at least 1 label"):
        StateEstimator(model=loaded, online_window=0)


def _stream(loaded, text: str, **req):
    import io

    from dsvb_pyro.workflows.stream import StreamRequest, run

    out, err = io.StringIO(), io.StringIO()
    stats = run(
        StreamRequest(model=Path("unused"), **req),
        stdin=io.BytesIO(text.encode()),
        stdout=out,
        stderr=err,
        estimator=StateEstimator(model=loaded),
    )
    return stats, [list(map(float, line.split(","))) for line in out.getvalue().splitlines()], err.getvalue()


def test_the_stream_grammar(loaded, recording):
    u, m = loaded.measurement_names
    y = recording.y[:3]
    plain = StateEstimator(model=loaded).run(y)[0]
    rows = "\n".join(f"{a},{b}" for a, b in y[:, ::-1])
    # a comment and a blank line before a reordered header: the header still gives the order
    stats, out, err = _stream(loaded, f"# robot log\n\n{m},{u}\n{rows}\n")
    assert stats.rows == 3 and np.allclose(np.array(out)[:, ::2], plain, rtol=1e-5, atol=1e-6), err
    # an extra value, a missing one, 2_5 and hex are bad rows, and the stream goes on past them
    stats, out, err = _stream(loaded, f"{m},{u}\n1,2,3\n1\n2_5,1\n0x10,1\n{rows}\n")
    assert stats.bad == 4 and stats.rows == 3
    assert "row 2: 3 fields, expected 2" in err and "row 4: not a number: '2_5'" in err and "'0x10'" in err
    assert np.allclose(np.array(out)[:, ::2], plain, rtol=1e-5, atol=1e-6)
    # a header with more names than a row has values: that row is a bad row, not a crash
    stats, out, err = _stream(loaded, f"t,{u},{m}\n0.1,0.2\n")
    assert stats.bad == 1 and "2 fields, expected 3" in err


def test_stream_labels_read_the_header_state_columns(loaded, recording):
    u, m = loaded.measurement_names
    s0 = loaded.state_names[0]
    x0 = recording.x[1, 0]
    text = f"{u},{m},{s0}\n{recording.y[0, 0]},{recording.y[0, 1]},\n{recording.y[1, 0]},{recording.y[1, 1]},{x0}\n"
    stats, out, err = _stream(loaded, text, labels=True)
    assert stats.rows == 2 and stats.labelled == 1, err
    assert out[1][0] == pytest.approx(x0, rel=1e-5) and out[1][1] == 0.0  # the labelled state, std 0
    with pytest.raises(DataError, match="needs a header"):
        _stream(loaded, "0.1,0.2\n", labels=True)
    with pytest.raises(DataError, match="names none of the model's states"):
        _stream(loaded, f"{u},{m}\n0.1,0.2\n", labels=True)
    # without --labels, state columns are read past, and the stream says so
    stats, out, err = _stream(loaded, text)
    assert stats.labelled == 0 and "give --labels" in err


def test_every_default_of_the_carry_half_life_is_the_one_constant():
    import inspect

    from dsvb_pyro.api import export_estimator
    from dsvb_pyro.models.onestep import CARRY_HALF_LIFE, OneStep
    from dsvb_pyro.workflows.export import ExportRequest
    from dsvb_pyro.workflows.stream import StreamRequest

    def default(f, name):
        return inspect.signature(f).parameters[name].default

    # the public export function keeps a literal so that `import dsvb_pyro` needs no torch: held to it here
    assert default(export_estimator, "carry_half_life") == CARRY_HALF_LIFE
    assert default(StateEstimator, "offset_half_life") == default(OneStep, "offset_half_life") == CARRY_HALF_LIFE
    assert ExportRequest.carry_half_life == StreamRequest.carry_half_life == CARRY_HALF_LIFE
