"""Scaling, windows, batches, validation split and stitching."""

import numpy as np
import pytest
import sklearn.preprocessing
import torch

from dsvb_pyro.data import (
    DataError,
    DomainMixBatchSampler,
    MinMaxScaler,
    Recording,
    RobotDataset,
    StandardScaler,
    WindowDataset,
    WindowSet,
    build_windows,
    custom_scenario,
    fit_scalers,
    get_scenario,
    make_windows,
    scale_recording,
    stitch_windows,
    validation_split,
)
from dsvb_pyro.data.scaling import scaler_from_dict
from dsvb_pyro.data.schema import PSF_MEASUREMENTS, PSF_STATES

CONFIGS = ("osc_tip_30", "osc_rand_30", "rand_tip_30", "rand_rand_60")


def small_dataset(T=(60, 30), seed=0) -> RobotDataset:
    rng = np.random.default_rng(seed)
    recs = {}
    for k, cfg in enumerate(CONFIGS):
        for split, n in zip(("Train", "Test"), T):
            y = rng.normal(size=(n, 2)) * (k + 1) + k
            x = rng.normal(size=(n, 22)) + k
            x[rng.random(x.shape) < 0.2] = np.nan
            recs[(cfg, split)] = Recording(y=y, x=x, mask=np.isfinite(x), time=0.1 * np.arange(n))
    return RobotDataset(recs, PSF_MEASUREMENTS, PSF_STATES)


# ------------------------------------------------------------------------------------ scaler


@pytest.mark.parametrize("clip", [False, True])
@pytest.mark.parametrize("feature_range", [(0.0, 1.0), (-1.0, 2.0)])
def test_scaler_equals_sklearn(clip, feature_range):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(50, 4)) * [1, 10, 100, 0]  # last feature constant
    X[:, 3] = 7.0
    X[rng.random(X.shape) < 0.1] = np.nan
    X_new = rng.normal(size=(20, 4)) * 200  # outside the fitted range: clipping matters
    ours = MinMaxScaler(feature_range, clip=clip).fit(X)
    ref = sklearn.preprocessing.MinMaxScaler(feature_range=feature_range, clip=clip).fit(X)
    for attr in ("data_min_", "data_max_", "data_range_", "scale_", "min_"):
        np.testing.assert_allclose(getattr(ours, attr), getattr(ref, attr), rtol=1e-12)
    np.testing.assert_allclose(ours.transform(X_new), ref.transform(X_new), rtol=1e-12)
    np.testing.assert_allclose(ours.transform(X), ref.transform(X), rtol=1e-12)  # NaN passed through
    np.testing.assert_allclose(ours.inverse_transform(X_new), ref.inverse_transform(X_new), rtol=1e-12)
    assert ours.scale_[3] == 1.0 / 1.0 * (feature_range[1] - feature_range[0])  # constant feature: range 1
    # NaNs are ignored in the fit.
    np.testing.assert_allclose(ours.data_min_, np.nanmin(X, 0))
    # Any leading dims.
    np.testing.assert_allclose(ours.transform(X_new.reshape(4, 5, 4)).reshape(20, 4), ref.transform(X_new))
    back = MinMaxScaler.from_dict(ours.to_dict())
    np.testing.assert_allclose(back.transform(X_new), ours.transform(X_new))


def test_scaler_errors():
    with pytest.raises(DataError, match="no finite value for features \\['b'\\]"):
        MinMaxScaler().fit(np.array([[1.0, np.nan], [2.0, np.nan]]), names=["a", "b"])
    with pytest.raises(DataError, match="not fitted"):
        MinMaxScaler().transform(np.zeros((2, 2)))


def test_fit_scalers_source_default_and_paper_convention():
    ds = small_dataset()
    sc = get_scenario(3)  # source osc_tip_30, osc_rand_30
    first = ds.get("osc_tip_30", "Train")
    y_p, x_p = fit_scalers(ds, sc, scaling="paper")
    np.testing.assert_allclose(y_p.data_min_, first.y.min(0))
    np.testing.assert_allclose(x_p.data_max_, np.nanmax(first.x, 0))
    assert y_p.clip and x_p.clip
    both = np.concatenate([first.y, ds.get("osc_rand_30", "Train").y])
    y_all, x_all = fit_scalers(ds, sc, scaling="minmax")  # all source Train data, not clipped
    np.testing.assert_allclose(y_all.data_max_, both.max(0))
    assert not y_all.clip and not x_all.clip and type(y_all) is MinMaxScaler
    y_std, x_std = fit_scalers(ds, sc)  # the default: standardised on all source Train data
    assert isinstance(y_std, StandardScaler) and not y_std.clip
    np.testing.assert_allclose(y_std.transform(both).mean(0), 0.0, atol=1e-9)
    np.testing.assert_allclose(y_std.transform(both).std(0), 1.0, atol=1e-9)
    with pytest.raises(DataError, match="scaling"):
        fit_scalers(ds, sc, scaling="everything")


def test_standard_scaler_equals_sklearn_and_round_trips():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(50, 4)) * [1.0, 10.0, 1e-3, 5.0] + [0.0, -3.0, 2.0, 7.0]
    X[:, 3] = 7.0  # a constant feature gets scale 1, as in scikit-learn
    ours = StandardScaler().fit(X)
    ref = sklearn.preprocessing.StandardScaler().fit(X)
    X_new = rng.normal(size=(20, 4)) * 30
    np.testing.assert_allclose(ours.transform(X_new), ref.transform(X_new), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(ours.inverse_transform(ours.transform(X_new)), X_new, rtol=1e-10, atol=1e-9)
    back = scaler_from_dict(ours.to_dict())
    assert isinstance(back, StandardScaler)
    np.testing.assert_allclose(back.transform(X_new), ours.transform(X_new))
    np.testing.assert_allclose(back.outside_share(X_new), ours.outside_share(X_new))
    assert isinstance(scaler_from_dict(MinMaxScaler().fit(X).to_dict()), MinMaxScaler)


def test_outside_share_counts_what_clipping_would_change():
    s = MinMaxScaler(clip=True).fit(np.array([[0.0, 10.0], [1.0, 20.0]]))
    X = np.array([[0.5, 5.0], [1.5, 15.0], [-0.1, 25.0], [0.2, np.nan]])
    share = s.outside_share(X)
    np.testing.assert_allclose(share, [2 / 4, 2 / 3])  # NaN is not a value
    changed = (s.transform(X) != MinMaxScaler().fit(np.array([[0.0, 10.0], [1.0, 20.0]])).transform(X)) & np.isfinite(X)
    np.testing.assert_allclose(share, changed.sum(0) / np.isfinite(X).sum(0))
    mask = np.array([[True, True], [False, True], [True, False], [True, True]])
    np.testing.assert_allclose(s.outside_share(X, mask), [1 / 3, 1 / 2])


# ------------------------------------------------------------------------------------ windows


@pytest.mark.parametrize("stride", [1, 3, 7])  # 7 == L: windows tile the sequence
def test_windows_equal_slicing_and_stitch_inverts(stride):
    a = np.arange(40 * 3, dtype=float).reshape(40, 3)
    L = 7
    w = make_windows(a, L, stride)
    W = (40 - L) // stride + 1
    assert w.shape == (W, L, 3) and w.flags.writeable
    for i in range(W):
        np.testing.assert_array_equal(w[i], a[i * stride : i * stride + L])
    w[0, 0, 0] = -1  # a copy
    assert a[0, 0] == 0
    w[0, 0, 0] = 0
    s = stitch_windows(w, stride)
    T = L + (W - 1) * stride
    assert s.shape == (T, 3)
    np.testing.assert_array_equal(s, a[:T])
    if stride == 1:
        assert T == L + W - 1 == 40


def test_stitch_uses_first_window_then_last_steps():
    pred = np.stack([np.full((4, 1), i, float) for i in range(3)])  # window i is all i
    np.testing.assert_array_equal(stitch_windows(pred)[:, 0], [0, 0, 0, 0, 1, 2])
    np.testing.assert_array_equal(stitch_windows(pred, stride=2)[:, 0], [0, 0, 0, 0, 1, 1, 2, 2])


def test_build_windows_masks_target_and_scales():
    ds = small_dataset()
    sc = get_scenario(1)
    scalers = fit_scalers(ds, sc)
    ws = build_windows(ds, sc, scalers, length=10, stride=2)
    assert ws.configurations == sc.source + sc.target
    n_per = (60 - 10) // 2 + 1
    assert len(ws) == 4 * n_per and ws.n_source == 2 * n_per == ws.n_target
    assert ws.y.dtype == np.float32 and ws.x.dtype == np.float32 and ws.mask.dtype == bool
    assert not ws.mask[ws.domain == 0].any()
    assert ws.mask[ws.domain == 1].any()
    assert np.isfinite(ws.x).all() and (ws.x[~ws.mask] == 0).all()
    # Source windows equal slices of the scaled recording.
    k = ws.configurations.index("rand_tip_30")
    sub = ws.of_configuration("rand_tip_30")
    y, x, m = scale_recording(ds.get("rand_tip_30", "Train"), scalers)
    np.testing.assert_array_equal(sub.y[5], y[10:20])
    np.testing.assert_array_equal(sub.mask[5], m[10:20])
    np.testing.assert_array_equal(sub.x[5], x[10:20])
    assert (sub.config == k).all() and (sub.domain == 1).all()
    np.testing.assert_array_equal(sub.start, 2 * np.arange(n_per))
    # The default scaler standardises the source Train data, unclipped: the source windows have mean ~0.
    assert abs(ws.y[ws.domain == 1].mean()) < 0.2 and ws.y.min() < 0
    # The paper's scaler clips every window to [0, 1].
    paper = build_windows(ds, sc, fit_scalers(ds, sc, scaling="paper"), length=10, stride=2)
    assert paper.y.min() >= 0 and paper.y.max() <= 1
    # The oracle keeps target labels; domain selection.
    oracle = build_windows(ds, sc, scalers, length=10, domains="target", label_target=True)
    assert oracle.configurations == sc.target and (oracle.domain == 0).all() and oracle.mask.any()
    src = build_windows(ds, sc, scalers, split="Test", length=10, domains=("source",))
    assert len(src) == 2 * 21 and (src.domain == 1).all()


def test_build_windows_absent_configuration():
    ds = small_dataset()
    sc = custom_scenario(["osc_tip_30"], ["nowhere_30"])
    with pytest.raises(DataError, match="'nowhere_30', absent"):
        build_windows(ds, sc, fit_scalers(ds, sc), length=10)


def test_windowset_subset_concat():
    ds = small_dataset()
    sc = get_scenario(2)
    scalers = fit_scalers(ds, sc)
    a = build_windows(ds, sc, scalers, length=10, domains="source")
    b = build_windows(ds, sc, scalers, length=10, domains="target")
    both = WindowSet.concat(b, a)
    assert both.configurations == sc.target + sc.source and len(both) == len(a) + len(b)
    np.testing.assert_array_equal(both.subset(np.arange(len(b), len(both))).y, a.y)
    back = both.of_configuration(sc.source[1])
    np.testing.assert_array_equal(back.x, a.of_configuration(sc.source[1]).x)
    assert len(a.subset([])) == 0


# ------------------------------------------------------------------------------------ validation split


def test_validation_split_source_only_disjoint():
    ds = small_dataset(T=(120, 30))
    sc = get_scenario(1)
    ws = build_windows(ds, sc, fit_scalers(ds, sc), length=10)
    train, val = validation_split(ws, share=0.1)
    assert (val.domain == 1).all() and len(val) == 2 * round(0.1 * 111)
    assert train.n_target == ws.n_target  # targets untouched
    for k in range(len(sc.source)):
        vs = val.start[val.config == k]
        ts = train.start[train.config == k]
        assert vs.min() == ts.max() + 10  # contiguous block at the end, overlapping windows dropped
        assert np.all(ts + 10 <= vs.min())  # no sample shared
        # The validation block is the chronological end of the configuration.
        assert vs.max() == ws.start[ws.config == k].max()
    allsplit, val2 = validation_split(ws, share=0.1, only_source=False)
    assert val2.n_target > 0
    tr0, v0 = validation_split(ws, share=0.0)
    assert len(v0) == 0 and len(tr0) == len(ws)
    with pytest.raises(DataError, match="too few windows"):
        validation_split(build_windows(ds, sc, fit_scalers(ds, sc), length=100), share=0.5)


# ------------------------------------------------------------------------------------ torch glue


def test_window_dataset_items():
    ds = small_dataset()
    ws = build_windows(ds, 1, fit_scalers(ds, 1), length=10)
    td = WindowDataset(ws)
    item = td[3]
    assert set(item) == {"y", "x", "mask", "domain"}
    assert all(v.dtype == torch.float32 for v in item.values())
    assert item["y"].shape == (10, 2) and item["domain"].shape == ()
    batch = td.batch([0, 5, 7])
    assert batch["mask"].shape == (3, 10, 22)
    loader = torch.utils.data.DataLoader(td, batch_sampler=DomainMixBatchSampler(ws.domain, 16, seed=1))
    first = next(iter(loader))
    assert first["y"].shape == (16, 10, 2) and first["domain"].sum() == 8


def test_sampler_shares_and_epoch_length():
    domain = np.array([1.0] * 100 + [0.0] * 37)
    s = DomainMixBatchSampler(domain, batch_size=20, target_share=0.25, seed=3)
    assert s.n_target_per_batch == 5 and s.n_source_per_batch == 15
    batches = list(s)
    assert len(batches) == len(s) == 7  # ceil(100 / 15)
    for b in batches:
        assert len(b) == 20 and (domain[b] == 0).sum() == 5
    src = np.concatenate([[i for i in b if domain[i] == 1] for b in batches])
    assert set(src) == set(range(100))  # every source window each epoch
    tgt = np.concatenate([[i for i in b if domain[i] == 0] for b in batches])
    assert len(tgt) == 35 and len(set(tgt)) == 35  # without replacement (35 draws from a pool of 37)
    # A smaller target pool is cycled: each pass over it is a permutation.
    small = np.array([1.0] * 100 + [0.0] * 10)
    tgt = [i for b in DomainMixBatchSampler(small, 20, target_share=0.25) for i in b if small[i] == 0]
    assert len(tgt) == 35
    for k in range(3):
        assert sorted(tgt[10 * k : 10 * k + 10]) == list(range(100, 110))
    short = DomainMixBatchSampler(domain, batch_size=20, target_share=0.25, seed=3, drop_last=False)
    bs = list(short)
    assert len(bs) == 7 and all(len(b) == 20 for b in bs[:-1])
    last = np.asarray(bs[-1])
    assert (domain[last] == 1).sum() == 10 and (domain[last] == 0).sum() == round(5 * 10 / 15)
    src_short = np.concatenate([[i for i in b if domain[i] == 1] for b in bs])
    assert sorted(src_short) == list(range(100))


def test_sampler_source_only_and_determinism():
    domain = np.array([1.0] * 50 + [0.0] * 10)
    plain = DomainMixBatchSampler(domain, 8, target_share=0.0, seed=0)
    assert all((domain[b] == 1).all() for b in plain)
    no_target = DomainMixBatchSampler(np.ones(30), 8, target_share=0.5)
    assert no_target.n_target_per_batch == 0 and len(no_target) == 4
    a = DomainMixBatchSampler(domain, 8, seed=5)
    b = DomainMixBatchSampler(domain, 8, seed=5)
    e0, e1 = list(a), list(a)
    assert e0 == list(b) and e1 == list(b)  # same seed, same epochs
    assert e0 != e1  # reshuffled each epoch
    b.set_epoch(0)
    assert list(b) == e0
    c = DomainMixBatchSampler(domain, 8, seed=6)
    assert list(c) != e0
    with pytest.raises(DataError, match="no source windows"):
        DomainMixBatchSampler(np.zeros(10), 4)
    with pytest.raises(DataError, match="target_share"):
        DomainMixBatchSampler(domain, 4, target_share=1.0)


def test_sampler_gives_labelled_target_windows_their_share():
    """labelled_share draws that share of every batch from the labelled target windows (a permutation
    of them per pass), out of the target part for DSVB's mixed batches and out of the source part where
    there is no target part (the baselines); at 0 the batches are those of a sampler without it."""
    domain = np.array([1.0] * 100 + [0.0] * 300)
    labelled = np.zeros(400, bool)
    labelled[100:110] = True
    plain = list(DomainMixBatchSampler(domain, 20, target_share=0.5, seed=3))
    assert (
        list(DomainMixBatchSampler(domain, 20, target_share=0.5, seed=3, labelled=labelled, labelled_share=0.0))
        == plain
    )
    mixed = DomainMixBatchSampler(domain, 20, target_share=0.5, seed=3, labelled=labelled, labelled_share=0.25)
    assert (mixed.n_source_per_batch, mixed.n_target_per_batch, mixed.n_labelled_per_batch) == (10, 5, 5)
    batches = list(mixed)
    assert len(batches) == 10 and all(len(b) == 20 and (domain[b] == 1).sum() == 10 for b in batches)
    tail = np.concatenate([b[-5:] for b in batches])  # the labelled part of each batch
    assert labelled[tail].all()
    for k in range(5):
        assert sorted(tail[10 * k : 10 * k + 10]) == list(range(100, 110))
    # Baselines: source + labelled target windows, no target share
    base = DomainMixBatchSampler(
        domain[:110], 20, target_share=0.0, seed=3, labelled=labelled[:110], labelled_share=0.25
    )
    assert (base.n_source_per_batch, base.n_labelled_per_batch) == (15, 5) and len(base) == 7
    assert all((domain[:110][b] == 0).sum() == 5 for b in base)
    with pytest.raises(DataError, match="labelled_share"):
        DomainMixBatchSampler(domain, 20, labelled=labelled, labelled_share=1.0)
    with pytest.raises(DataError, match="leave no source window"):
        DomainMixBatchSampler(domain, 4, target_share=0.5, labelled=labelled, labelled_share=0.9)


# ------------------------------------------------------------------------------------ angle wraps


def _angles(units=("rad", "kPa")) -> RobotDataset:
    """Three configurations: an angle and a pressure, each day's angle counted one turn further."""
    rng = np.random.default_rng(5)
    turn = 360.0 if units[0] == "deg" else 2 * np.pi
    recs = {}
    for k, cfg in enumerate(("day1", "day2", "day3")):
        for split in ("Train", "Test"):
            angle = rng.uniform(0.0, 0.4, 80) * turn + k * turn
            y = np.stack([angle, rng.normal(size=80)], axis=1)
            x = rng.normal(size=(80, 1))
            recs[(cfg, split)] = Recording(y=y, x=x, mask=np.isfinite(x), time=0.1 * np.arange(80))
    return RobotDataset(recs, ("theta", "p"), ("tip",), measurement_units=units, state_units=("mm",))


@pytest.mark.parametrize("units", [("rad", "kPa"), ("deg", "kPa"), ("", "kPa")])
def test_a_wrapped_angle_reads_the_same_a_turn_further_and_the_scaler_keeps_the_wrap(units):
    ds = _angles(units)
    turn = 360.0 if units[0] == "deg" else 2 * np.pi
    sc = custom_scenario(("day1",), ("day2",))
    y_scaler, _ = fit_scalers(ds, sc, wrap=("theta",))
    source, target = ds.get("day1", "Train").y, ds.get("day2", "Train").y
    np.testing.assert_allclose(y_scaler.wrap_period_, [turn, 0.0])
    phase = source[:, 0] * 2 * np.pi / turn  # the circular mean of the source's angles
    mean = np.arctan2(np.sin(phase).mean(), np.cos(phase).mean()) * turn / (2 * np.pi)
    assert y_scaler.wrap_centre_[0] == pytest.approx(mean)
    # the target's angle, a turn further, is scaled as the same angle a turn back; the pressure is left alone
    back = target - [turn, 0.0]
    np.testing.assert_allclose(y_scaler.transform(target), y_scaler.transform(back), atol=1e-9)
    moved = target + [0.0, 1.0]
    assert not np.allclose(y_scaler.transform(moved)[:, 1], y_scaler.transform(target)[:, 1])
    # fitted on the wrapped values: the source is standardised as without the wrap (nothing of it moves)
    np.testing.assert_allclose(y_scaler.transform(source).mean(0), 0.0, atol=1e-9)
    assert y_scaler.outside_share(target)[0] < 0.2  # without the wrap: all of it
    assert fit_scalers(ds, sc)[0].outside_share(target)[0] == 1.0
    again = scaler_from_dict(y_scaler.to_dict())  # the model file's round trip keeps the wrap
    np.testing.assert_allclose(again.transform(target), y_scaler.transform(target))
    assert scaler_from_dict(fit_scalers(ds, sc)[0].to_dict()).wrap_period_ is None


@pytest.mark.parametrize(
    "wrap, units, words",
    [
        (("p",), ("rad", "kPa"), ("'p'", "'kPa'", "not an angle")),
        (("tip",), ("rad", "kPa"), ("'tip'", "a state", "theta, p")),
        (("thta",), ("rad", "kPa"), ("'thta'", "not a column", "theta, p")),
    ],
)
def test_a_wrap_of_anything_but_a_measured_angle_is_refused_naming_the_column(wrap, units, words):
    with pytest.raises(DataError) as err:
        fit_scalers(_angles(units), custom_scenario(("day1",), ("day2",)), wrap=wrap)
    for word in words:
        assert word in str(err.value)


def test_a_source_whose_sessions_read_a_turn_apart_is_wrapped_into_one():
    """Both days in the source, the second a turn further: the centre is the days' common angle, not the
    median between them, so each day's angles come out as the first day's."""
    ds = _angles()
    both = custom_scenario(("day1", "day2"), ("day3",))
    y_scaler, _ = fit_scalers(ds, both, wrap=("theta",))
    day2 = ds.get("day2", "Train").y
    assert 0.0 <= y_scaler.wrap_centre_[0] <= 0.4 * 2 * np.pi  # the first day's range, where the most sit
    np.testing.assert_allclose(y_scaler.transform(day2), y_scaler.transform(day2 - [2 * np.pi, 0.0]), atol=1e-9)
    assert y_scaler.wrapped(day2)[:, 0].max() < 0.4 * 2 * np.pi + 1e-9
