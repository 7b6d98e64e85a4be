"""The benchmarks of benchmarks/ run on the smoke preset and constructed rows: each reads what it should, and
its numbers are the package's own."""

import re

import numpy as np
import pandas as pd
import pytest

from dsvb_pyro.experiments.store import run_dir


@pytest.fixture(scope="module")
def grid(smoke_grid):
    return smoke_grid


def _benchmark(name: str):
    """Import benchmarks/<name>.py (the folder is not a package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_decoder_check_reads_a_grid_run(grid, capsys):
    """benchmarks/decoder_check.py on a saved smoke DSVB run: one line per domain, finite numbers."""
    mod = _benchmark("decoder_check")
    run = run_dir(grid["out"], "smoke+scaling=paper", 1, "dsvb-gru", 0)
    rows = mod.check(str(run), str(grid["data"]), stride=20)
    assert [r["domain"] for r in rows] == ["source", "target"]
    assert all(np.isfinite([r[k] for k in ("posterior", "truth", "shuffled", "constant")]).all() for r in rows)
    with pytest.raises(SystemExit, match="needs a DSVB run"):
        mod.check(str(run_dir(grid["out"], "smoke+scaling=paper", 1, "gru", 0)), str(grid["data"]))


def test_step_profile_splits_a_step_into_its_outermost_calls_and_the_python_between(capsys):
    """benchmarks/step_time.py's --profile table: a step of one product, one nested call and a 20-ms
    Python pause shows the product and the outer call (not the product inside it), and the pause between calls."""
    import time

    import torch

    mod = _benchmark("step_time")
    a, bias = torch.rand(64, 64), torch.rand(64)

    def step():
        a.mm(a)
        torch.nn.functional.linear(a, a, bias)  # aten::linear calls aten::addmm inside
        time.sleep(0.02)

    mod.print_profile(step, 3)
    out = capsys.readouterr().out
    lines = {line.split("ms")[1].strip(): float(line.split("ms")[0]) for line in out.splitlines()[1:]}
    assert {"aten::mm", "aten::linear"} <= set(lines), out
    assert not any(name.startswith("aten::addmm") for name in lines), out  # nested: inside aten::linear
    assert lines["between calls (Python, Pyro)"] >= 19.0, out
    wall = float(out.splitlines()[0].split(": ")[1].split(" ms")[0])
    assert wall >= 20.0 and abs(sum(lines.values()) - wall) < 0.5, out


def test_per_configuration_reads_the_grid(grid, capsys):
    """benchmarks/per_configuration.py: one line per scenario x method found, every configuration named."""
    mod = _benchmark("per_configuration")
    values = mod.collect(grid["out"], "smoke+scaling=paper", 1, "gru")
    assert set(values) == {"osc_tip_30", "rand_tip_30", "osc_rand_30", "rand_rand_60"}
    assert all(len(v) == 1 and np.isfinite(v).all() for v in values.values())
    assert mod.main(["--out", str(grid["out"]), "--preset", "smoke+scaling=paper", "--scenarios", "1"]) == 0
    out = capsys.readouterr().out
    assert "S1 gru" in out and "S1 dsvb-gru" in out and "rand_rand_60" in out
    assert mod.main(["--out", str(grid["out"]), "--preset", "nosuch"]) == 1


def test_label_efficiency_report_computes_gaps_and_ratios_from_the_rows(tmp_path):
    """benchmarks/label_efficiency.py on constructed rows: the gap closed, the ratio to the best GRU and the
    zero-shot ratios are what the numbers give by hand, and only seeds both methods have count."""
    le = _benchmark("label_efficiency")
    rows = []
    for seed in (0, 1):
        for domain in ("source", "target"):
            rows.append(_grid_row(1, "gru", seed, domain, 0, 1.0 if domain == "target" else 0.1, 10.0))
            rows.append(_grid_row(1, "oracle-gru", seed, domain, 0, 0.2, 2.0))
            rows.append(_grid_row(1, "gru", seed, domain, 30, 0.6, 6.0))
            rows.append(_grid_row(1, "gru-ft", seed, domain, 30, 0.5 + 0.1 * seed, 8.0))
            rows.append(_grid_row(1, "dsvb+-gru", seed, domain, 30, 0.3, 4.0))
            rows.append(_grid_row(1, "gru", seed, domain, 30, 0.4, 7.0, share=0.25))  # a GRU given the same labels
            rows.append(_grid_row(1, "gru", seed, domain, 30, 0.5, 5.0, select="random"))  # other labels: not a rival
            rows.append(_grid_row(1, "dsvb+-gru", seed, domain, 30, 0.25, 4.0, select="random"))
        rows.append(_grid_row(1, "dsvb+-gru", seed, "source", 0, 0.12, 11.0))
        rows.append(_grid_row(1, "dsvb+-gru", seed, "target", 0, 0.9, 9.0))
    rows.append(_grid_row(1, "gru", 2, "source", 0, 5.0, 50.0))  # no DSVB+ seed 2: left out of the ratios
    rows.append(_grid_row(1, "gru", 2, "target", 0, 1.0, 10.0))
    csv = tmp_path / "labels_runs.csv"
    pd.DataFrame(rows).to_csv(csv, index=False)
    rt = le.ratios(csv).set_index("seconds")
    zs = rt.loc[0.0]
    assert zs.seeds == "0, 1" and rt.loc[30.0, "source force"] == pytest.approx(0.3 / 0.6)
    assert zs["source force"] == pytest.approx(1.2) and zs["source markers"] == pytest.approx(1.1)
    assert zs["target force"] == pytest.approx(0.9) and zs["target markers"] == pytest.approx(0.9)
    table = le.gap_table(le.summary(le.runs(csv)))
    rand = table[table["select"] == "random"].set_index("method")
    assert float(rand.loc["dsvb+-gru", "force / best GRU"]) == pytest.approx(0.25 / 0.5, abs=0.005)  # the random GRU
    gaps = table[table["select"] == "first"].set_index("method")
    # force: zero-shot GRU 1.0, oracle 0.2; DSVB+ 0.3 closes (1.0 - 0.3) / 0.8 of the gap; the best GRU is the
    # GRU with a labelled share on the forces (0.4), the plain GRU on the markers (6.0)
    assert (
        gaps.loc["dsvb+-gru", "force gap closed"] == "88 %"
        and gaps.loc["gru, labelled_share=0.25", "force gap closed"] == "75 %"
    )
    assert float(gaps.loc["dsvb+-gru", "force / best GRU"]) == pytest.approx(0.3 / 0.4, abs=0.005)
    assert float(gaps.loc["dsvb+-gru", "markers / best GRU"]) == pytest.approx(4.0 / 6.0, abs=0.005)
    assert (
        le.main(
            ["--csv", str(csv), "--figure", str(tmp_path / "le.png"), "--selection-figure", str(tmp_path / "sel.png")]
        )
        == 0
    )
    assert (tmp_path / "le.png").stat().st_size > 1000 and (tmp_path / "sel.png").stat().st_size > 1000
    # coverage: only the rows that record it, in per cent, mean +- sd over seeds
    df = pd.DataFrame(rows)
    df["coverage90_force"] = [0.8 + 0.1 * r["seed"] if r["method"] == "dsvb+-gru" else np.nan for r in rows]
    df["coverage90_markers"] = df["coverage90_force"] / 2
    df.to_csv(csv, index=False)
    cov = le.coverage_table(le.runs(csv)).set_index(["select", "seconds", "method"])
    assert list(cov.index) == [("first", 0.0, "dsvb+-gru"), ("first", 30.0, "dsvb+-gru"), ("random", 30.0, "dsvb+-gru")]
    cell = cov.loc[("first", 30.0, "dsvb+-gru")]
    assert cell["force covered"] == "85.0 ± 7.1 %" and cell["seeds"] == 2


def test_adaptation_probe_trains_only_what_its_variant_names(grid, capsys):
    """benchmarks/adaptation_probe.py on the grid's DSVB run: `encoder` moves the encoder's weights and no
    other; the labelled variant on a zero-shot run says there is nothing to train on."""
    import torch

    from dsvb_pyro.estimator import Estimator

    probe = _benchmark("adaptation_probe")
    run = run_dir(grid["out"], "smoke+scaling=paper", 1, "dsvb-gru", 0)
    before = Estimator.load(run).net.vrnn.state_dict()
    moved = {}
    original = probe.fit

    def spy(method, *args, **kwargs):
        state = original(method, *args, **kwargs)
        moved.update({k: not torch.equal(v, before[k]) for k, v in method.net.vrnn.state_dict().items()})
        return state

    probe.fit = spy
    try:
        result = probe.main(
            [str(run), "--data", str(grid["data"]), "--variant", "encoder", "--epochs", "1", "--lr", "1e-2"]
        )
    finally:
        probe.fit = original
    assert result["windows"] > 0 and set(result["after"]) == {"source", "target"}
    assert any(moved[k] for k in moved if k.startswith("encoder.")) and not any(
        moved[k] for k in moved if not k.startswith("encoder.")
    )
    with pytest.raises(SystemExit, match="no target window holds a label"):
        probe.main([str(run), "--data", str(grid["data"]), "--variant", "labelled", "--epochs", "1"])


def test_test_time_rule_probe_reads_the_encoder_as_the_package_does_and_the_prior_otherwise(grid):
    """benchmarks/test_time_rule.py: its encoder rule gives the package's own Test RMSE; its prior rule
    is the prior mean f_prior(h_n) along the same path of encoder means."""
    import torch

    from dsvb_pyro.data.io import load_dataset
    from dsvb_pyro.estimator import Estimator

    probe = _benchmark("test_time_rule")
    run = run_dir(grid["out"], "smoke+scaling=paper", 1, "dsvb-gru", 0)
    model, data = Estimator.load(run), load_dataset(grid["data"])
    errs = probe.main([str(run), "--data", str(grid["data"])])[0]
    own = model.evaluate(data)
    assert errs["encoder"]["target force"] == pytest.approx(own["target"]["rmse_force_phys"], rel=1e-6)
    assert errs["encoder"]["source markers"] == pytest.approx(own["source"]["rmse_markers_phys"], rel=1e-6)
    y = torch.randn(3, model.preset.train.seq_len, model.net.vrnn.n_y)
    vrnn = model.net.vrnn
    with torch.no_grad():
        _, _, _, h = vrnn.filter(y, sample=False)
        torch.testing.assert_close(probe.rule_predictor(model, "prior")(y), vrnn.prior(h)[0])
    assert errs["prior"]["target force"] != errs["encoder"]["target force"]


def test_time_to_model_lever_and_stability_benchmarks_run_on_the_smoke_preset(tmp_path, capsys):
    """benchmarks/time_to_model.py --lever trains DSVB+ once more with the lever and compares it with DSVB+;
    benchmarks/stability.py trains each seed and two roundings of seed 0 per method, one CSV row each, its
    preset column naming the --set settings."""
    ttm = _benchmark("time_to_model")
    ttm.main(["--preset", "smoke", "--threads", "1", "--lever", "adv_every=2,disc_hidden=8"])
    out = capsys.readouterr().out
    assert re.search(r"lever adv_every=2,disc_hidden=8: wall \d+\.\d\d of dsvb\+'s", out), out
    assert re.search(r"ratio dsvb\+/gru wall: \d+\.\d\d", out), out
    st = _benchmark("stability")
    assert st.spread([1.0, 1.0]) == 0.0 and st.spread([1.0, 3.0]) == pytest.approx(1.0)
    rows = tmp_path / "rows.csv"
    st.main(
        ["--preset", "smoke", "--threads", "1", "--seeds", "0", "1", "--set", "average_last=0.5", "--csv", str(rows)]
    )
    out = capsys.readouterr().out
    table = pd.read_csv(rows)
    assert set(table["preset"]) == {"smoke+average_last=0.5"}  # the settings the rows trained with
    # per method: seeds 0 and 1 on the fused path, then seed 0 on the plain path (1 thread: no second count)
    assert list(table["method"]) == ["gru"] * 3 + ["dsvb+"] * 3
    assert list(table["path"]) == ["fused", "fused", "plain"] * 2
    assert np.isfinite(table[["source", "target"]].to_numpy()).all()
    assert re.search(r"spread dsvb\+/gru: seeds source \d+\.\d\d target \d+\.\d\d; rounding source", out), out
    alone = tmp_path / "alone.csv"
    st.main(["--preset", "smoke", "--threads", "1", "--seeds", "0", "--methods", "gru", "--csv", str(alone)])
    out = capsys.readouterr().out
    assert list(pd.read_csv(alone)["method"]) == ["gru", "gru"] and "spread dsvb+/gru" not in out
    more = tmp_path / "more.csv"  # more seeds beside a CSV's rows: those seeds alone, no seed 0, no rounding
    st.main(
        ["--preset", "smoke", "--threads", "1", "--seeds", "2", "--seeds-only", "--methods", "gru", "--csv", str(more)]
    )
    out = capsys.readouterr().out
    assert list(pd.read_csv(more)["seed"]) == [2] and "over 1 seeds" in out and "rounding" not in out


def test_small_gap_benchmark_appends_a_row_per_run_resumes_and_sums_up_the_rows(tmp_path, capsys):
    """benchmarks/small_gap.py: one CSV row per method and seed, a second call runs nothing, and its summary
    is the oracle gap and DSVB+'s paired ratios to the GRU computed from those rows."""
    sg = _benchmark("small_gap")
    rows = tmp_path / "rows.csv"
    argv = ["--preset", "smoke", "--threads", "1", "--seeds", "0", "1", "--csv", str(rows)]
    sg.main(argv)
    out = capsys.readouterr().out
    table = pd.read_csv(rows)
    assert sorted(zip(table["method"], table["seed"])) == sorted(
        (m, s) for m in ("gru", "oracle-gru", "dsvb+") for s in (0, 1)
    )
    assert ((table["domain_gap"] >= 0) & (table["domain_gap"] <= 1)).all()
    sg.main(argv)
    again = capsys.readouterr().out
    assert len(pd.read_csv(rows)) == 6 and " seed 0: " not in again  # nothing trained twice
    gap = (table.set_index(["method", "seed"])["target"]).unstack(0)
    ratio = float(np.exp(np.mean(np.log(gap["dsvb+"] / gap["gru"]))))
    assert f"target {ratio:.2f}x [" in again and "oracle gap: gru target / oracle target" in out


def test_paired_seeds_benchmark_appends_rows_resumes_and_pairs_the_ratios_by_seed(tmp_path, capsys):
    """benchmarks/paired_seeds.py: one CSV row per method and seed under the split's name, a second call
    trains nothing, and its summary is the paired ratio computed from those rows."""
    ps = _benchmark("paired_seeds")
    rows = tmp_path / "rows.csv"
    argv = ["--name", "toy", "--preset", "smoke", "--threads", "1", "--seeds", "0", "1", "--csv", str(rows)]
    ps.main(argv)
    table = pd.read_csv(rows)
    assert sorted(zip(table["method"], table["seed"])) == [("dsvb+", 0), ("dsvb+", 1), ("gru", 0), ("gru", 1)]
    assert set(table["name"]) == {"toy"} and set(table["preset"]) == {"smoke"}
    capsys.readouterr()
    ps.main(argv)
    again = capsys.readouterr().out
    assert len(pd.read_csv(rows)) == 4 and " seed 0: " not in again  # nothing trained twice
    by = table.set_index(["method", "seed"])["target"].unstack(0)
    ratio = float(np.exp(np.mean(np.log(by["dsvb+"] / by["gru"]))))
    assert "dsvb+/gru source " in again and f"target {ratio:.2f}x [" in again


def _grid_row(scenario, method, seed, domain, seconds, force, markers, share=0.0, select="first"):
    preset = (
        "fast"
        + (f"+label_select={select}" if select != "first" else "")
        + (f"+labelled_share={share}" if share else "")
        + "+scaling=standard"
        + (f"+target_label_s={seconds:.1f}" if seconds else "")
    )
    return {
        "scenario": scenario,
        "method": method,
        "seed": seed,
        "domain": domain,
        "preset": preset,
        "target_label_s": float(seconds),
        "label_select": select,
        "labelled_share": share,
        "rmse_force_phys": force,
        "rmse_markers_phys": markers,
    }


def test_label_efficiency_figure_gives_a_method_one_colour_in_every_panel(tmp_path):
    """A method that runs in one scenario only (here the GRUs of scenario 3) keeps the colour it has where
    more methods ran, and the legend names every method once."""
    import matplotlib.pyplot as plt

    le = _benchmark("label_efficiency")
    rows = []
    for scenario, methods in ((1, ("dsvb+-gru", "gru", "gru-ft")), (3, ("gru", "gru-ft"))):
        for method in methods:
            for seconds in (0, 30):
                if seconds or method == "gru":
                    rows.append(_grid_row(scenario, method, 0, "target", seconds, 0.5, 5.0))
    csv = tmp_path / "labels_runs.csv"
    pd.DataFrame(rows).to_csv(csv, index=False)
    plt.close("all")
    le.figure(le.summary(le.runs(csv)), tmp_path / "le.png")
    fig = plt.figure(plt.get_fignums()[-1])
    colours = {}
    for ax in fig.axes:
        for bars in ax.containers:
            colours.setdefault(bars.get_label(), set()).add(bars.lines[0].get_color())
    assert set(colours) == {"dsvb+-gru", "gru", "gru-ft"} and all(len(c) == 1 for c in colours.values()), colours
    assert len(set.union(*colours.values())) == 3
    names = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert sorted(n for n in names if n in colours) == ["dsvb+-gru", "gru", "gru-ft"] and len(names) == len(set(names))
    plt.close("all")


def test_stream_labels_benchmark_scores_only_unrevealed_rows_and_appends_a_row_per_group(
    smoke_run, smoke_data_dir, tmp_path, capsys
):
    bench = _benchmark("stream_labels")
    rows = tmp_path / "rows.csv"
    argv = ["--model", str(smoke_run / "dsvb-gru"), "--data", str(smoke_data_dir), "--every", "5"]
    drift = tmp_path / "drift.csv"
    options = ["--window", "30", "--warmup", "10", "--csv", str(rows), "--drift-csv", str(drift), "--name", "smoke"]
    assert bench.main([*argv, *options]) == 0
    out = capsys.readouterr().out
    assert "a label every 5 s (50 rows of 0.1 s)" in out and "RMSE by time since the last label" in out
    table = pd.read_csv(rows)
    assert list(table["group"]) == ["force", "markers"] and (table["name"] == "smoke").all()
    assert table["coverage90"].between(0, 1).all() and (table["rmse_after_label_ratio"] > 0).all()
    assert (
        table["in_band_share_hindsight"].between(0, 1).all() and table["in_band_share_calibrated"].between(0, 1).all()
    )
    assert (table["correlation_time_s"] >= 0).all() and (table["label_window"] == 100).all()
    # the drift rows: per group, 2-s bins of the time since the last label up to the 5 s between labels
    bins = pd.read_csv(drift)
    assert list(bins[bins["group"] == "force"]["since_from_s"]) == [0.0, 2.0, 4.0]
    assert (bins["rmse"] > 0).all() and bins["coverage90"].between(0, 1).all() and set(bins["unit"]) == {"N", "mm"}
    # the running share over the trailing window: NaN rows (nothing scored) count for nothing
    share = bench.running_share(np.array([1.0, 0.0, np.nan, 1.0]), np.array([0.0, 1.0, 2.0, 3.0]), 1.5)
    assert np.allclose(share, [1.0, 0.5, 0.0, 1.0])


def test_the_calibrated_surrogate_covers_90_percent_and_keeps_the_errors_correlation_in_time():
    """stream_labels.calibrated_surrogate: unit variance, so |r| <= z on 90 % of rows; the errors' autocorrelation
    (and so correlation_time) kept; an error whose size swings in time made stationary."""
    bench = _benchmark("stream_labels")
    rng = np.random.default_rng(1)
    T, dt, rho = 20000, 0.1, 0.95
    slow = np.zeros((T, 2))
    for t in range(1, T):  # AR(1): autocorrelation rho^lag, 1/e after -1/ln(rho) rows
        slow[t] = rho * slow[t - 1] + rng.normal(size=2)
    swing = slow * np.where(np.arange(T) % 4000 < 2000, 0.2, 3.0)[:, None]  # the error's size jumps in time
    tau = -dt / np.log(rho)
    for resid in (slow, swing):
        r = bench.calibrated_surrogate(resid, rng)
        assert r.shape == resid.shape and np.allclose(r.std(0), 1.0)
        assert abs((np.abs(r) <= 1.6449).mean() - 0.9) < 0.02
    r = bench.calibrated_surrogate(slow, rng)
    assert abs(bench.correlation_time(r, dt) - tau) < 0.3 * tau
    assert abs(bench.correlation_time(slow, dt) - tau) < 0.3 * tau
    assert bench.correlation_time(rng.normal(size=(T, 2)), dt) <= dt
    # the swing's coverage over a window far from 0.9, the surrogate's near it
    window = slice(0, 2000)
    assert (np.abs(swing[window] / swing.std(0)) <= 1.6449).mean() > 0.99
    assert abs((np.abs(bench.calibrated_surrogate(swing, rng)[window]) <= 1.6449).mean() - 0.9) < 0.1


def test_filter_capacity_trains_the_gru_and_each_filter_variant_in_one_loop(capsys):
    """benchmarks/filter_capacity.py: one line for the GRU and one per filter variant, each with its training
    RMSE, the variant named as it was given."""
    fc = _benchmark("filter_capacity")
    fc.main(["--preset", "smoke", "--threads", "1", "--steps", "3", "--variant", "y_encoding=64"])
    out = capsys.readouterr().out
    assert re.search(r"gru: training rmse \(scaled\) \d+\.\d{4}", out), out
    assert re.search(r"filter as configured: training rmse \(scaled\) \d+\.\d{4} .*ratio filter/gru", out), out
    assert re.search(r"filter y_encoding=64: training rmse \(scaled\) \d+\.\d{4}", out), out
    assert re.search(r"gru: .*Test rmse source \d+\.\d{4} cm, target \d+\.\d{4} cm", out), out
    assert re.search(r"filter as configured: .*Test rmse source \d+\.\d{4} cm \(\d+\.\d{2}x the gru's\)", out), out


def test_filter_capacity_screen_paths_are_the_models_recursion_until_changed(capsys):
    """The screen's plain path without noise is VRNN.filter's mean path; the memory reading y_n changes it; the
    training keys are taken from a variant, not passed to the model's settings."""
    import torch

    from dsvb_pyro.config import get_preset
    from dsvb_pyro.models.vrnn import VRNN

    fc = _benchmark("filter_capacity")
    torch.manual_seed(0)
    vrnn = VRNN(3, 2, get_preset("smoke").model)
    y = torch.randn(4, 7, 3)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        mean = vrnn.filter(y, sample=False, fused=False)[0]
        assert torch.allclose(fc.plain_path(vrnn, y, 0.0, g, False), mean, atol=1e-6)
        assert not torch.allclose(fc.plain_path(vrnn, y, 0.0, g, True), mean, atol=1e-4)
        assert not torch.allclose(fc.plain_path(vrnn, y, 0.5, g, False), mean, atol=1e-4)
        fc.no_feedback(vrnn)
        assert torch.allclose(fc.plain_path(vrnn, y, 0.0, g, False), fc.plain_path(vrnn, y, 5.0, g, False))
        # without a direct path the encoder reads h_n alone: y_n changes the state only from the next step on
        fc.constraints({"direct": "none"})(vrnn)
        changed = y.clone()
        changed[:, -1] += 1.0
        before, after = vrnn.filter(y, sample=False, fused=False)[0], vrnn.filter(changed, sample=False, fused=False)[0]
        assert torch.allclose(before, after, atol=1e-6)
    assert fc.constraints({}) is None
    spec = "y_encoding=64,feedback=none,weight_decay=0.01,feedback_noise=0.1,memory=current"
    fc.main(["--preset", "smoke", "--threads", "1", "--steps", "2", "--variant", spec])
    assert re.search(rf"filter {spec}: training rmse \(scaled\) \d+\.\d{{4}}", capsys.readouterr().out)
    spec = "y_encoding=64,encoding=linear,direct=none"
    fc.main(["--preset", "smoke", "--threads", "1", "--steps", "2", "--variant", spec])
    assert re.search(rf"filter {spec}: training rmse \(scaled\) \d+\.\d{{4}}", capsys.readouterr().out)
    with pytest.raises(SystemExit, match="encoding=relu"):
        fc.main(["--preset", "smoke", "--threads", "1", "--steps", "1", "--variant", "encoding=relu"])
    with pytest.raises(SystemExit, match="memory=previous"):
        fc.main(["--preset", "smoke", "--threads", "1", "--steps", "1", "--variant", "memory=previous"])


def test_objective_terms_reads_each_terms_pull_on_a_trained_filter(smoke_run, smoke_data_dir, capsys):
    """benchmarks/objective_terms.py on the smoke run's DSVB: the source line with both means' errors, the target
    line without them, and a positive gradient norm of each term in each part of the filter."""
    ot = _benchmark("objective_terms")
    argv = ["--model", str(smoke_run / "dsvb-gru"), "--data", str(smoke_data_dir), "--preset", "smoke"]
    ot.main([*argv, "--source", "osc_tip_30", "rand_tip_30", "--target", "osc_rand_30", "rand_rand_60"])
    out = capsys.readouterr().out
    assert re.search(r"source \(\d+ windows\): rmse \(scaled\) encoder mean \d\.\d{4}, prior mean \d\.\d{4}", out), out
    assert re.search(r"target \(\d+ windows\): median std encoder", out), out
    norms = re.findall(r"(decoder|kl|prior label): encoder (\S+), phi_y (\S+), memory (\S+)", out)
    assert [n[0] for n in norms] == ["decoder", "kl", "prior label", "decoder", "kl"], out
    assert all(float(v) > 0 for n in norms for v in n[1:]), out


def test_a_benchmarks_set_replaces_the_methods_own_setting(capsys):
    import argparse

    ttm = _benchmark("time_to_model")
    own = {"posterior_label_weight": 100.0}
    assert ttm.method_settings(own, argparse.Namespace(set=[])) == own
    given = argparse.Namespace(set=["posterior_label_weight=1000", "feed_mean=true"])
    assert ttm.method_settings(own, given) == {"posterior_label_weight": 1000.0}  # feed_mean: a model setting
    # and the estimator trains with the user's value, not the method's
    from dsvb_pyro.config import get_preset, with_overrides
    from dsvb_pyro.estimator import Estimator

    est = Estimator("dsvb+-gru", preset=with_overrides(get_preset("smoke"), train={"posterior_label_weight": 1000.0}))
    assert est.settings(est.preset).train.posterior_label_weight == 100.0  # the method's own wins over the preset
    est = Estimator("dsvb+-gru", preset=est.preset, train=ttm.method_settings(own, given))
    assert est.settings(est.preset).train.posterior_label_weight == 1000.0
    assert "replaces the method's posterior_label_weight=100.0" in capsys.readouterr().out
