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


def test_a_table_of_another_metric_shows_that_column(tmp_path):
    md = _spec(tmp_path, '  metric = "coverage90"\n')
    assert "target force coverage90" in md
    new = next(line for line in md.splitlines() if line.startswith("| 1 | new"))
    assert "| 0.9 ± 0.1 |" in new
