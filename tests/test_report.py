"""The report generator's tables from a hand-made CSV: RMSE cells, paired ratios, another metric's cells."""

import pandas as pd

from dsvb_pyro.experiments.results_page import build_report


def _spec(tmp_path, table: str) -> str:
    rows = []
    for seed, (a, b, cov) in enumerate([(1.0, 2.0, 0.80), (2.0, 4.0, 0.90), (3.0, 6.0, 1.00)]):
        for method, rmse in (("base", a), ("new", b)):
            rows.append(
                {"scenario": 1, "method": method, "seed": seed, "domain": "target", "rmse_force_phys": rmse,
                 "coverage90_force": cov if method == "new" else 0.5}
            )  # fmt: skip
    pd.DataFrame(rows).to_csv(tmp_path / "runs.csv", index=False)
    spec = tmp_path / "report.toml"
    spec.write_text(
        '[[section]]\ntitle = "s"\n\n  [[section.table]]\n  domains = ["target"]\n  scenarios = [1]\n'
        + table
        + '  rows = [\n    { label = "base", csv = "runs.csv", where = { method = "base" }, baseline = true },\n'
        '    { label = "new", csv = "runs.csv", where = { method = "new" } },\n  ]\n'
    )
    return build_report(spec)


def test_a_table_gives_mean_and_std_over_seeds_and_the_paired_ratio(tmp_path):
    md = _spec(tmp_path, "")
    new = next(line for line in md.splitlines() if line.startswith("| 1 | new"))
    assert "| 4 ± 2 |" in new and "2.00x [2.00, 2.00] worse" in new


def test_a_rows_where_may_list_values_to_keep_any_of(tmp_path):
    """`where = { seed = [0, 2] }` keeps the rows of either value: the mean over those seeds alone."""
    _spec(tmp_path, "")
    spec = tmp_path / "report.toml"
    spec.write_text(spec.read_text().replace('where = { method = "new" }', 'where = { method = "new", seed = [0, 2] }'))
    new = next(line for line in build_report(spec).splitlines() if line.startswith("| 1 | new"))
    assert new.startswith("| 1 | new | 2 | 4 ± 2.8 |"), new


def test_a_table_of_another_metric_shows_that_column(tmp_path):
    md = _spec(tmp_path, '  metric = "coverage90"\n')
    assert "target force coverage90" in md
    new = next(line for line in md.splitlines() if line.startswith("| 1 | new"))
    assert "| 0.9 ± 0.1 |" in new


def test_a_benchmarks_paired_runs_are_a_table_per_split_paired_by_seed_across_presets(tmp_path):
    """A CSV of one row per run (source and target in it, the split in `name`): each split is a scenario of
    the table, a row may pair with a baseline of another preset, and a split without a row is left out."""
    rows = []
    for seed in range(3):
        for name, preset, method, source, target in (
            ("day", "fast", "gru", 1.0, 4.0),
            ("day", "fast+w", "m", 2.0, 1.0 + seed),
            ("motion", "fast", "gru", 5.0, 5.0),
        ):
            rows.append(
                {"name": name, "preset": preset, "method": method, "seed": seed, "source": source, "target": target}
            )
    pd.DataFrame(rows).to_csv(tmp_path / "paired.csv", index=False)
    spec = tmp_path / "report.toml"
    spec.write_text(
        '[[section]]\ntitle = "s"\n\n  [[section.table]]\n  scenarios = ["day", "motion"]\n'
        '  units = { platform = "mm" }\n'
        '  rows = [\n    { label = "GRU", csv = "paired.csv", method = "gru", preset = "fast", group = "platform", '
        "baseline = true },\n"
        '    { label = "M", csv = "paired.csv", method = "m", preset = "fast+w", group = "platform" },\n  ]\n'
    )  # fmt: skip
    md = build_report(spec)
    assert "| scenario | method | seeds | source platform (mm) | target platform (mm) |" in md
    m = next(line for line in md.splitlines() if line.startswith("| day | M"))
    assert "| 2 ± 0 | 2 ± 1 |" in m and "2.00x [2.00, 2.00] worse" in m
    target = (1.0 * 2.0 * 3.0) ** (1 / 3) / 4.0  # the geometric mean of the paired ratios
    assert f"{target:.2f}x" in m and "level" in m  # three seeds this spread: an interval across 1
    assert "| motion | GRU |" in md and "| motion | M" not in md


def test_a_tables_forest_holds_each_ratio_but_the_baselines_and_the_report_draws_it(tmp_path):
    from dsvb_pyro.experiments.results_page import forest_entries
    from dsvb_pyro.workflows.report import ReportRequest, run

    _spec(tmp_path, '  forest = "figures/forest.png"\n')
    entries = forest_entries(tmp_path / "report.toml")
    assert list(entries) == ["figures/forest.png"]
    (label, ratio), *rest = entries["figures/forest.png"]
    assert not rest and label == "scenario 1 force, target: new" and ratio.text() == "2.00x [2.00, 2.00]"
    run(ReportRequest(spec=tmp_path / "report.toml", out=tmp_path / "results.md"))
    assert (tmp_path / "figures" / "forest.png").read_bytes()[:4] == b"\x89PNG"
    (tmp_path / "figures" / "forest.png").unlink()
    run(ReportRequest(spec=tmp_path / "report.toml", out=tmp_path / "results.md", check=True))
    assert not (tmp_path / "figures" / "forest.png").exists()  # a check writes nothing


def test_a_listing_table_shows_its_csvs_rows_in_the_columns_it_names(tmp_path):
    import pandas as pd
    import pytest

    from dsvb_pyro.experiments import ExperimentError

    pd.DataFrame(
        {"name": ["a", "b", "a"], "group": ["force", "force", "markers"], "share": [0.61234, 0.5, float("nan")]}
    ).to_csv(tmp_path / "cases.csv", index=False)
    spec = tmp_path / "report.toml"
    spec.write_text(
        '[[section]]\ntitle = "s"\n\n  [[section.table]]\n  listing = "cases.csv"\n  caption = "c"\n'
        '  where = { name = "a" }\n  columns = { group = "state group", share = "in the band" }\n'
    )  # fmt: skip
    md = build_report(spec)
    assert "| state group | in the band |\n|---|---:|\n| force | 0.612 |\n| markers | - |" in md and "*c*" in md
    spec.write_text(spec.read_text().replace('share = "in', 'shares = "in'))
    with pytest.raises(ExperimentError, match="no column 'shares'"):
        build_report(spec)
