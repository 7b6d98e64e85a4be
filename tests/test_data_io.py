"""Readers, writers, scenarios and the errors of the data layer, on small synthetic data made here."""

import pickle

import numpy as np
import pandas as pd
import pytest

from dsvb_pyro.data import (
    PAPER_SCENARIOS,
    PSF_COLUMNS,
    PSF_STATES,
    ColumnMapping,
    DataError,
    Recording,
    RobotDataset,
    build_windows,
    custom_scenario,
    fit_scalers,
    get_scenario,
    load_dataset,
    make_windows,
    read_psf_pickle,
    read_tidy,
    write_psf_pickle,
    write_tidy,
)
from dsvb_pyro.data.schema import PSF_MEASUREMENTS, PSF_STATE_GROUPS, PSF_STATE_UNITS

CONFIGS = ("osc_tip_30", "osc_rand_30", "rand_tip_30", "rand_rand_60")


def psf_dataset(lengths=(40, 12), seed=0, configs=CONFIGS, unlabelled=()) -> RobotDataset:
    """A small PSF-shaped data set (2 measurements, 22 states); `unlabelled` configs have no labels."""
    rng = np.random.default_rng(seed)
    recs = {}
    for cfg in configs:
        for split, T in zip(("Train", "Test"), lengths):
            y = rng.normal(size=(T, 2)) * [100.0, 10.0] + [500.0, 30.0]
            x = rng.normal(size=(T, 22))
            x[rng.random(x.shape) < 0.1] = np.nan  # some missing labels
            if cfg in unlabelled:
                x[:] = np.nan
            recs[(cfg, split)] = Recording(y=y, x=x, mask=np.isfinite(x), time=0.1 * np.arange(T))
    return RobotDataset(
        recs,
        PSF_MEASUREMENTS,
        PSF_STATES,
        ("ADC counts", "kPa"),
        PSF_STATE_UNITS,
        dict(PSF_STATE_GROUPS),
        meta={"seed": seed, "params": {"k": [1.0, 2.0]}},
    )


def assert_same_recordings(a: RobotDataset, b: RobotDataset, exact_time=True):
    assert a.configurations == b.configurations
    assert set(a.recordings) == set(b.recordings)
    for key, ra in a.recordings.items():
        rb = b.recordings[key]
        np.testing.assert_array_equal(ra.y, rb.y)
        np.testing.assert_array_equal(ra.x, rb.x)  # NaN == NaN here
        np.testing.assert_array_equal(ra.mask, rb.mask)
        np.testing.assert_array_equal(ra.time, rb.time)


# ------------------------------------------------------------------------------------ PSF pickle


def original_layout_pickle(path, T=(30, 10), configs=("osc_tip_30", "rand_rand_60")):
    """A pickle built by hand in the original layout (not by our writer)."""
    rng = np.random.default_rng(1)
    index = pd.MultiIndex.from_product([["Flex", "Pressure", "Force", "PosX", "PosY"], ["Train", "Test"]])
    n = {"Flex": 1, "Pressure": 1, "Force": 2, "PosX": 10, "PosY": 10}
    data = {}
    for cfg in configs:
        cells = [[rng.normal(size=T[0] if s == "Train" else T[1]) for _ in range(n[f])] for f, s in index]
        data[cfg] = pd.Series(cells, index=index, dtype=object)
    table = pd.DataFrame(data)
    table.to_pickle(path)
    return table


def test_read_original_layout(tmp_path):
    path = tmp_path / "new_soro_all.pkl"
    table = original_layout_pickle(path)
    ds = read_psf_pickle(path)
    assert ds.configurations == ("osc_tip_30", "rand_rand_60")
    assert ds.state_names == PSF_STATES and ds.n_y == 2
    assert ds.meta == {"source": str(path), "format": "psf_pickle"}
    cfg = table.xs("Train", axis=0, level=1)["rand_rand_60"]
    rec = ds.get("rand_rand_60", "Train")
    np.testing.assert_array_equal(rec.y[:, 0], cfg["Flex"][0])
    np.testing.assert_array_equal(rec.y[:, 1], cfg["Pressure"][0])
    f1, f2 = cfg["Force"]
    np.testing.assert_array_equal(rec.x[:, :2], np.stack([f1, f2], 1))
    np.testing.assert_array_equal(rec.x[:, 2:12], np.stack(cfg["PosX"], 1))
    np.testing.assert_array_equal(rec.x[:, 12:], np.stack(cfg["PosY"], 1))
    np.testing.assert_allclose(rec.time, 0.1 * np.arange(30))
    assert ds.get("osc_tip_30", "Test").length == 10
    only = read_psf_pickle(path, configurations=["rand_rand_60"])
    assert only.configurations == ("rand_rand_60",)


def test_pickle_round_trip_and_access_pattern(tmp_path):
    ds = psf_dataset()
    path = write_psf_pickle(ds, tmp_path / "sub" / "new_soro_all.pkl")
    back = read_psf_pickle(path)
    assert_same_recordings(ds, back)
    assert back.meta["seed"] == 0 and back.meta["format"] == "psf_pickle"
    assert back.state_groups == ds.state_groups

    # The published loader's access pattern, unchanged.
    table = pd.read_pickle(path)
    for split in ("Train", "Test"):
        cfg = table.xs(split, axis=0, level=1)["osc_tip_30"]
        rec = ds.get("osc_tip_30", split)
        np.testing.assert_array_equal(cfg["Flex"][0], rec.y[:, 0])
        np.testing.assert_array_equal(cfg["Pressure"][0], rec.y[:, 1])
        f1, f2 = cfg["Force"]
        np.testing.assert_array_equal(f2, rec.x[:, 1])
        px, py = cfg["PosX"], cfg["PosY"]
        assert len(px) == 10 and len(py) == 10
        np.testing.assert_array_equal(py[9], rec.x[:, 21])


def test_write_pickle_rejects_non_psf_shape(tmp_path):
    rec = Recording.fully_labelled(np.zeros((5, 3)), np.zeros((5, 4)))
    ds = RobotDataset({("a", "Train"): rec, ("a", "Test"): rec}, ("m1", "m2", "m3"), ("s1", "s2", "s3", "s4"))
    with pytest.raises(DataError, match="22 states"):
        write_psf_pickle(ds, tmp_path / "x.pkl")


def test_truncated_pickle(tmp_path):
    path = write_psf_pickle(psf_dataset(), tmp_path / "new_soro_all.pkl")
    blob = path.read_bytes()
    bad = tmp_path / "cut.pkl"
    bad.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(DataError, match="cut.pkl"):
        read_psf_pickle(bad)
    (tmp_path / "garbage.pkl").write_bytes(b"not a pickle at all")
    with pytest.raises(DataError, match="garbage.pkl.*truncated or corrupted"):
        load_dataset(tmp_path / "garbage.pkl", trust_pickle=True)


def test_pickle_missing_field_split_config(tmp_path):
    path = tmp_path / "t.pkl"
    table = original_layout_pickle(path)
    table.drop(index="PosY", level=0).to_pickle(tmp_path / "nofield.pkl")
    with pytest.raises(DataError, match="'PosY'"):
        read_psf_pickle(tmp_path / "nofield.pkl")
    table.drop(index="Test", level=1).to_pickle(tmp_path / "nosplit.pkl")
    with pytest.raises(DataError, match="'Test'"):
        read_psf_pickle(tmp_path / "nosplit.pkl")
    with pytest.raises(DataError, match="'osc_free_30'.*available configurations: osc_tip_30, rand_rand_60"):
        read_psf_pickle(path, configurations=["osc_free_30"])
    t2 = table.copy()
    t2.loc[("PosX", "Train"), "rand_rand_60"] = np.nan
    t2.to_pickle(tmp_path / "nan_cell.pkl")
    with pytest.raises(DataError, match="'rand_rand_60'.*'PosX'"):
        read_psf_pickle(tmp_path / "nan_cell.pkl")
    with open(tmp_path / "series.pkl", "wb") as fh:
        pickle.dump(pd.Series([1, 2]), fh)
    with pytest.raises(DataError, match="DataFrame"):
        read_psf_pickle(tmp_path / "series.pkl")


def test_pickle_lengths_differ(tmp_path):
    path = tmp_path / "t.pkl"
    table = original_layout_pickle(path)
    cell = table.loc[("Flex", "Train"), "osc_tip_30"]
    table.loc[("Flex", "Train"), "osc_tip_30"][0] = cell[0][:-3]
    table.loc[("Pressure", "Train"), "osc_tip_30"][0] = table.loc[("Pressure", "Train"), "osc_tip_30"][0][:-3]
    table.to_pickle(path)
    with pytest.raises(
        DataError,
        match="measurement and state lengths differ.*'osc_tip_30'|'osc_tip_30'.*measurement and state lengths differ",
    ):
        read_psf_pickle(path)
    table.loc[("Pressure", "Train"), "osc_tip_30"][0] = np.zeros(30)
    table.to_pickle(path)
    with pytest.raises(DataError, match="different lengths"):
        read_psf_pickle(path)


# ------------------------------------------------------------------------------------ tidy tables


@pytest.mark.parametrize("suffix", [".parquet", ".csv", ".pq"])
def test_tidy_round_trip(tmp_path, suffix):
    ds = psf_dataset()
    path = write_tidy(ds, tmp_path / f"psf{suffix}")
    back = read_tidy(path)
    assert_same_recordings(ds, back)
    assert back.measurement_names == ds.measurement_names and back.state_names == ds.state_names
    assert back.state_units == ds.state_units and back.measurement_units == ds.measurement_units
    assert back.state_groups == ds.state_groups
    if suffix != ".csv":
        assert back.meta["seed"] == 0 and back.meta["params"] == {"k": [1.0, 2.0]}
    assert back.meta["source"] == str(path)
    frame = pd.read_parquet(path) if suffix != ".csv" else pd.read_csv(path)
    assert list(frame.columns[:5]) == ["configuration", "split", "time", "flex", "pressure"]
    assert len(frame) == sum(r.length for r in ds.recordings.values())


def test_parquet_round_trip_non_psf_keeps_names(tmp_path):
    rec = Recording(
        y=np.arange(12.0).reshape(6, 2),
        x=np.array([[1.0], [np.nan], [3], [4], [5], [6]]),
        mask=np.array([[1], [0], [1], [1], [1], [1]], bool),
        time=np.linspace(0, 1, 6),
    )
    ds = RobotDataset(
        {("a", "Train"): rec, ("b", "Test"): rec},
        ("u", "v"),
        ("w",),
        ("V", "A"),
        ("m",),
        {"only": (0,)},
        meta={"note": "x"},
    )
    back = load_dataset(write_tidy(ds, tmp_path / "robot.parquet"))  # mapping from the file's metadata
    assert_same_recordings(ds, back)
    assert back.measurement_units == ("V", "A") and back.state_groups == {"only": (0,)}
    assert back.meta["note"] == "x"


def tidy_frame_for(configs=("a", "b"), T=20, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for cfg in configs:
        for t in range(T):
            rows.append(
                {
                    "setup": cfg,
                    "t": 0.05 * t,
                    "bend": rng.normal(),
                    "p": rng.normal(),
                    "fx": rng.normal(),
                    "tipx": rng.normal(),
                }
            )
    return pd.DataFrame(rows)


def test_tidy_nan_labels_become_masks(tmp_path):
    frame = tidy_frame_for()
    frame.loc[3, "fx"] = np.nan
    frame["split"] = ["Train"] * 15 + ["test"] * 5 + ["Train"] * 15 + ["TEST"] * 5
    frame.to_csv(tmp_path / "r.csv", index=False)
    m = ColumnMapping(measurements=("bend", "p"), states=("fx", "tipx"), configuration="setup", time="t")
    ds = read_tidy(tmp_path / "r.csv", m)
    rec = ds.get("a", "Train")
    assert rec.length == 15 and ds.get("b", "Test").length == 5
    assert not rec.mask[3, 0] and rec.mask[3, 1] and rec.mask.sum() == 29
    assert np.isnan(rec.x[3, 0])
    assert ds.state_groups == {"all": (0, 1)}


def test_tidy_explicit_mask_column(tmp_path):
    frame = tidy_frame_for(configs=("a",), T=10)
    frame["fx_lab"] = 1
    frame["tipx_lab"] = [0] * 5 + [1] * 5
    frame["split"] = "Train"
    path = tmp_path / "r.parquet"
    frame.to_parquet(path)
    m = ColumnMapping(
        measurements=("bend", "p"), states=("fx", "tipx"), configuration="setup", time="t", mask_suffix="_lab"
    )
    rec = read_tidy(path, m).get("a", "Train")
    np.testing.assert_array_equal(rec.mask[:, 1], [False] * 5 + [True] * 5)
    assert rec.mask[:, 0].all() and np.isnan(rec.x[:5, 1]).all()
    frame.loc[2, "tipx_lab"] = 3
    frame.to_parquet(path)
    with pytest.raises(DataError, match="tipx_lab"):
        read_tidy(path, m)
    frame = frame.drop(columns="fx_lab")
    frame.to_parquet(path)
    with pytest.raises(DataError, match="fx_lab"):
        read_tidy(path, m)


def test_tidy_chronological_split_without_split_column(tmp_path):
    frame = tidy_frame_for(T=50)
    frame.to_csv(tmp_path / "r.csv", index=False)
    m = ColumnMapping(
        measurements=("bend", "p"), states=("fx", "tipx"), configuration="setup", time="t", test_share=0.2
    )
    ds = read_tidy(tmp_path / "r.csv", m)
    train, test = ds.get("a", "Train"), ds.get("a", "Test")
    assert (train.length, test.length) == (40, 10)
    assert np.all(np.diff(train.time) > 0) and train.time.max() < test.time.min()
    np.testing.assert_allclose(test.time, 0.05 * np.arange(40, 50))
    expected = frame[frame.setup == "a"].sort_values("t")["bend"].to_numpy()[40:]
    np.testing.assert_array_equal(test.y[:, 0], expected)
    assert "chronological" in ds.meta["split_from"]
    # Configurations may interleave; within one, time must increase row by row.
    frame.iloc[np.r_[0:30, 50:80, 30:50, 80:100]].to_csv(tmp_path / "interleaved.csv", index=False)
    np.testing.assert_array_equal(read_tidy(tmp_path / "interleaved.csv", m).get("a", "Test").y, test.y)
    # No time column at all: file order, dt spacing.
    m2 = ColumnMapping(
        measurements=("bend", "p"),
        states=("fx", "tipx"),
        configuration="setup",
        time=None,
        split=None,
        dt=0.5,
        test_share=0.3,
    )
    frame.drop(columns="t").to_csv(tmp_path / "r2.csv", index=False)
    ds2 = read_tidy(tmp_path / "r2.csv", m2)
    assert ds2.get("b", "Test").length == 15
    np.testing.assert_allclose(ds2.get("b", "Train").time, 0.5 * np.arange(35))


@pytest.mark.parametrize(
    "fault, needle",
    [
        ("shuffled", r"time column 't' runs backwards in configuration '(a|b)': row \d+ has t="),
        ("duplicate", r"time column 't' repeats in configuration 'a': row 6 has t=0.25 after row 5 with t=0.25"),
        ("backwards", r"time column 't' runs backwards in configuration 'a': row 6 has t=0.2 after row 5 with t=0.25"),
    ],
)
@pytest.mark.parametrize("split", [None, "split"])
def test_tidy_time_must_increase_within_a_configuration(tmp_path, fault, needle, split):
    frame = tidy_frame_for(T=50)
    if split:
        frame["split"] = np.where(frame.t < 2.0, "Train", "Test")
    if fault == "shuffled":
        frame = frame.sample(frac=1.0, random_state=0)
    elif fault == "duplicate":
        frame.loc[6, "t"] = frame.loc[5, "t"]
    else:
        frame.loc[6, "t"] = frame.loc[4, "t"]
    frame.to_csv(tmp_path / "r.csv", index=False)
    m = ColumnMapping(measurements=("bend", "p"), states=("fx", "tipx"), configuration="setup", time="t", split=split)
    with pytest.raises(DataError, match=needle):
        read_tidy(tmp_path / "r.csv", m)


def test_toml_mapping(tmp_path):
    toml = tmp_path / "cols.toml"
    toml.write_text(
        'measurements = ["bend", "p"]\nstates = ["fx", "tipx"]\nconfiguration = "setup"\ntime = "t"\n'
        'split = ""\ntest_share = 0.25\nstate_units = ["N", "mm"]\n[state_groups]\nforce = ["fx"]\ntip = ["tipx"]\n'
    )
    m = ColumnMapping.from_toml(toml)
    assert m.split is None and m.states == ("fx", "tipx") and m.state_groups == {"force": ("fx",), "tip": ("tipx",)}
    tidy_frame_for(T=8).to_csv(tmp_path / "r.csv", index=False)
    ds = load_dataset(tmp_path / "r.csv", mapping=m)
    assert ds.get("a", "Test").length == 2 and ds.state_units == ("N", "mm")
    assert ds.state_groups == {"force": (0,), "tip": (1,)}
    toml.write_text('measurements = ["a"]\nstates = ["b"]\ncolour = "red"\n')
    with pytest.raises(DataError, match="colour"):
        ColumnMapping.from_toml(toml)


def test_example_toml_is_valid():
    from pathlib import Path

    m = ColumnMapping.from_toml(Path(__file__).parents[1] / "docs" / "examples" / "columns.toml")
    assert m.measurements and m.states and m.mask_suffix


def test_psf_columns_default():
    assert PSF_COLUMNS.measurements == ("flex", "pressure") and PSF_COLUMNS.states == PSF_STATES
    assert set(PSF_COLUMNS.state_groups) == {"force", "markers"}


# ------------------------------------------------------------------------------------ bad tidy input


def _mapping():
    return ColumnMapping(measurements=("bend", "p"), states=("fx", "tipx"), configuration="setup", time="t")


def test_missing_column(tmp_path):
    tidy_frame_for().drop(columns="p").to_csv(tmp_path / "r.csv", index=False)
    with pytest.raises(DataError, match=r"'p' missing; available columns: setup, t, bend, fx, tipx"):
        read_tidy(tmp_path / "r.csv", _mapping())
    # An explicitly named time column must exist (the default 'time' is optional).
    m = ColumnMapping(measurements=("bend", "p"), states=("fx", "tipx"), configuration="setup", time="seconds")
    tidy_frame_for().to_csv(tmp_path / "r.csv", index=False)
    with pytest.raises(DataError, match="'seconds'"):
        read_tidy(tmp_path / "r.csv", m)


def test_non_numeric_column(tmp_path):
    frame = tidy_frame_for()
    frame["tipx"] = frame["tipx"].astype(object)
    frame.loc[7, "tipx"] = "n/a?"
    frame.to_csv(tmp_path / "r.csv", index=False)
    with pytest.raises(DataError, match=r"column 'tipx' is not numeric.*row 7"):
        read_tidy(tmp_path / "r.csv", _mapping())


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_or_inf_in_measurements(tmp_path, bad):
    frame = tidy_frame_for()
    frame.loc[25, "bend"] = bad
    frame.to_parquet(tmp_path / "r.parquet")
    with pytest.raises(DataError, match=r"'bend'.*configuration 'b', row 25"):
        read_tidy(tmp_path / "r.parquet", _mapping())


def test_unknown_split_values(tmp_path):
    frame = tidy_frame_for()
    frame["split"] = "Train"
    frame.loc[4, "split"] = "validation"
    frame.to_csv(tmp_path / "r.csv", index=False)
    with pytest.raises(DataError, match="unknown split values 'validation'"):
        read_tidy(tmp_path / "r.csv", _mapping())


def test_corrupted_parquet_and_csv(tmp_path):
    path = write_tidy(psf_dataset(), tmp_path / "psf.parquet")
    blob = path.read_bytes()
    (tmp_path / "cut.parquet").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(DataError, match="cut.parquet"):
        read_tidy(tmp_path / "cut.parquet")
    (tmp_path / "junk.parquet").write_bytes(b"PAR1 this is junk \x00\x01\x02")
    with pytest.raises(DataError, match="junk.parquet"):
        load_dataset(tmp_path / "junk.parquet")
    csv_path = write_tidy(psf_dataset(), tmp_path / "psf.csv")
    text = csv_path.read_text()
    (tmp_path / "cut.csv").write_text(text[: len(text) // 2 + 7])
    with pytest.raises(DataError, match="cut.csv"):
        read_tidy(tmp_path / "cut.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(DataError, match="empty.csv"):
        read_tidy(tmp_path / "empty.csv")


def test_lengths_differ_and_state_dims_differ():
    with pytest.raises(DataError, match="measurement and state lengths differ"):
        Recording(y=np.zeros((10, 2)), x=np.zeros((9, 22)), mask=np.ones((9, 22), bool), time=np.arange(10.0))
    good = Recording.fully_labelled(np.zeros((10, 2)), np.zeros((10, 22)))
    short = Recording.fully_labelled(np.zeros((10, 2)), np.zeros((10, 20)))
    with pytest.raises(DataError, match=r"state dims differ across configurations: 'b'"):
        RobotDataset({("a", "Train"): good, ("b", "Train"): short}, PSF_MEASUREMENTS, PSF_STATES)


# ------------------------------------------------------------------------------------ load_dataset


def test_load_dataset_dispatch(tmp_path, monkeypatch):
    monkeypatch.delenv("DSVB_TRUST_PICKLE", raising=False)
    ds = psf_dataset()
    write_psf_pickle(ds, tmp_path / "new_soro_all.pkl")
    with pytest.raises(DataError, match="new_soro_all.pkl.* is a pickle.*--trust-pickle"):
        load_dataset(tmp_path)  # a pickle is opened only when trusted
    assert load_dataset(tmp_path, trust_pickle=True).meta["format"] == "psf_pickle"
    monkeypatch.setenv("DSVB_TRUST_PICKLE", "1")
    assert load_dataset(tmp_path).meta["format"] == "psf_pickle"
    with pytest.raises(DataError, match="is a pickle"):
        load_dataset(tmp_path, trust_pickle=False)  # an explicit False wins over the environment
    monkeypatch.delenv("DSVB_TRUST_PICKLE")
    write_tidy(ds, tmp_path / "psf.parquet")
    assert load_dataset(tmp_path).meta["format"] == "parquet"  # psf.parquet preferred, no trust needed
    assert_same_recordings(
        load_dataset(tmp_path / "psf.parquet"), load_dataset(tmp_path / "new_soro_all.pkl", trust_pickle=True)
    )
    with pytest.raises(DataError, match="nothere.pkl"):
        load_dataset(tmp_path / "nothere.pkl")
    (tmp_path / "data.h5").write_bytes(b"")
    with pytest.raises(DataError, match=r"unknown data file suffix '\.h5'"):
        load_dataset(tmp_path / "data.h5")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="psf.parquet"):
        load_dataset(tmp_path / "empty")


# ------------------------------------------------------------------------------------ scenarios


def test_paper_scenarios_and_lookup():
    assert [s.number for s in PAPER_SCENARIOS.values()] == [1, 2, 3, 4]
    s1 = get_scenario(1)
    assert s1 is get_scenario("1") is get_scenario("tip_to_surface")
    assert s1.source == ("osc_tip_30", "rand_tip_30") and s1.target == ("osc_rand_30", "rand_rand_60")
    s2, s3, s4 = get_scenario(2), get_scenario("osc_to_rand"), get_scenario(4)
    assert s2.source == s1.target and s2.target == s1.source
    assert s3.source == ("osc_tip_30", "osc_rand_30") and s3.target == ("rand_tip_30", "rand_rand_60")
    assert s4.source == s3.target and s4.target == s3.source
    with pytest.raises(DataError, match="choices: 1 / 'tip_to_surface'"):
        get_scenario(7)
    with pytest.raises(DataError, match="unknown scenario 'tip'"):
        get_scenario("tip")
    c = custom_scenario(["a"], ["b", "c"], name="mine")
    assert c.configurations == ("a", "b", "c") and c.number is None
    with pytest.raises(DataError, match="both source and target"):
        custom_scenario(["a", "b"], ["b"])
    with pytest.raises(DataError, match="empty"):
        custom_scenario([], ["b"])


def test_scenario_validate():
    ds = psf_dataset()
    for s in PAPER_SCENARIOS.values():
        assert s.validate(ds) is s
    with pytest.raises(DataError, match=r"'osc_free_30', absent.*available configurations: osc_tip_30"):
        custom_scenario(["osc_tip_30"], ["osc_free_30"]).validate(ds)
    with pytest.raises(DataError, match="source configurations without a single label.*osc_tip_30"):
        get_scenario(1).validate(psf_dataset(unlabelled=("osc_tip_30",)))
    # Unlabelled targets are fine (that is the point).
    get_scenario(2).validate(psf_dataset(unlabelled=("osc_tip_30",)))
    partial = psf_dataset()
    del partial.recordings[("rand_tip_30", "Test")]
    with pytest.raises(DataError, match="'rand_tip_30' has no 'Test' split"):
        get_scenario(1).validate(partial)


def test_sequence_shorter_than_window():
    with pytest.raises(DataError, match=r"'osc_tip_30'.*length 12 is shorter than the window length 20"):
        make_windows(np.zeros((12, 2)), 20, name="osc_tip_30")
    ds = psf_dataset(lengths=(40, 12))
    sc = fit_scalers(ds, 1)
    with pytest.raises(DataError, match=r"osc_tip_30 \(Test\).*shorter than the window length 20"):
        build_windows(ds, 1, sc, split="Test", length=20)


def test_units_convert_within_a_quantity_and_never_across():
    from dsvb_pyro.data.units import conversion_factor, parse_unit

    assert conversion_factor("Pa", "kPa") == pytest.approx(1e-3)
    assert conversion_factor("psi", "kPa") == pytest.approx(6.894757293168361)
    assert conversion_factor("mm", "cm") == pytest.approx(0.1)
    assert conversion_factor("deg", "rad") == pytest.approx(np.pi / 180)
    assert conversion_factor("ms", "s") == pytest.approx(1e-3) and conversion_factor("h", "min") == 60.0
    assert conversion_factor("mN", "N") == pytest.approx(1e-3) and conversion_factor("hPa", "Pa") == 100.0
    assert conversion_factor("kPa", "kPa") == 1.0 and conversion_factor("", "kPa") == 1.0  # undeclared: the model's
    assert conversion_factor("mm", "kPa") is None  # a length is no pressure
    assert conversion_factor("ADC counts", "kPa") is None and parse_unit("ADC counts") is None


def test_a_table_in_other_units_reaches_a_model_in_its_own(tmp_path):
    from dsvb_pyro.data.units import in_units

    ds = read_tidy(_write_units_table(tmp_path), _units_mapping(["Pa", "V"], ["mm"]))
    converted, said = in_units(ds, ("kPa", "V"), ("cm",), "t.csv")
    rec, new = ds.get("a", "Train"), converted.get("a", "Train")
    np.testing.assert_allclose(new.y[:, 0], rec.y[:, 0] / 1000)
    np.testing.assert_allclose(new.y[:, 1], rec.y[:, 1])
    np.testing.assert_allclose(new.x[:, 0], rec.x[:, 0] / 10)
    assert converted.measurement_units == ("kPa", "V") and converted.state_units == ("cm",)
    assert said == ["measurement p from Pa to kPa (x 0.001)", "state s from mm to cm (x 0.1)"]
    with pytest.raises(DataError, match="measurement 'p' is declared in 'Pa', but the model was trained in 'mm'"):
        in_units(ds, ("mm", "V"), ("cm",), "t.csv")


def _units_mapping(mu, su):
    return ColumnMapping(measurements=("p", "v"), states=("s",), measurement_units=mu, state_units=su, split=None)


def _write_units_table(tmp_path):
    t = np.arange(20) * 0.1
    frame = pd.DataFrame({"configuration": "a", "time": t, "p": 1000 + t, "v": t, "s": 10 * t})
    frame.to_csv(tmp_path / "t.csv", index=False)
    return tmp_path / "t.csv"
