"""The hostile-input table of the Python API: each row a case, the answer it must get, and nothing lost
(tests/hostile.py has the row and its check; docs/reliability.md lists the rows by theme)."""

from __future__ import annotations

import numpy as np
import pytest
from hostile import Table, api, check_row, estimator_class, flip_bytes, model_copy, swapped_run

ROWS = Table()
row = ROWS.row

row(
    "absurd values",
    "Estimator.predict on rows with NaN",
    api(
        lambda c, t: (
            __import__("dsvb_pyro")
            .Estimator.load(c["run"] / "dsvb+-gru")
            .predict(np.array([[0.1, 0.2], [np.nan, 0.1]] * 20))
        )
    ),
    "DataError",
    "NaN",
    "index [1, 0]",
    "nan='ffill'",
)
row(
    "absurd values",
    "Estimator.predict on rows with inf",
    api(lambda c, t: __import__("dsvb_pyro").Estimator.load(c["run"] / "gru").predict(np.array([[0.1, np.inf]] * 30))),
    "DataError",
    "inf",
)
row(
    "absurd values",
    "StateEstimator.step with a NaN",
    api(lambda c, t: __import__("dsvb_pyro").StateEstimator(c["run"] / "dsvb+-gru").step([np.nan, 1.0])),
    "DataError",
    "NaN",
)
row(
    "model files",
    "Estimator.load of a model.pt whose bytes were changed",
    api(lambda c, t: __import__("dsvb_pyro").Estimator.load(model_copy(c, t, flip_bytes))),
    "ChecksumError",
    "differ from the checksum saved with it",
)
row(
    "absurd values",
    "StateEstimator.step of a measurement of 1e12",
    api(lambda c, t: __import__("dsvb_pyro").StateEstimator(c["run"] / "dsvb+-gru").step([1e12, 0.1])),
    "DataError",
    "times the model's scale",
)
row(
    "absurd values",
    "Estimator.predict of a measurement of 1e30",
    api(lambda c, t: __import__("dsvb_pyro").Estimator.load(c["run"] / "gru").predict(np.array([[0.1, 1e30]] * 30))),
    "DataError",
    "measurement m = 1e+30",
)
row(
    "API",
    "an unknown method",
    api(lambda c, t: estimator_class()("nope")),
    "ConfigError",
    "unknown method 'nope'",
    "dsvb+-gru",
)
row(
    "API",
    "predict before fit",
    api(lambda c, t: estimator_class()("gru").predict(np.zeros((30, 2)))),
    "NotFittedError",
    "not fitted",
)
row(
    "API",
    "predict on measurements of the wrong width",
    api(lambda c, t: estimator_class().load(c["run"] / "gru").predict(np.zeros((30, 3)))),
    "DataError",
    "[30, 3]",
    "expected [T, 2]",
)
row(
    "API",
    "an unknown NaN policy",
    api(lambda c, t: estimator_class().load(c["run"] / "gru").predict(np.zeros((30, 2)), nan="zero")),
    "DataError",
    "nan must be one of error, ffill",
)
row(
    "API",
    "sample_posterior of a point-estimate model",
    api(lambda c, t: estimator_class().load(c["run"] / "gru").sample_posterior(np.zeros((30, 2)), 3)),
    "DataError",
    "point estimate",
)
row(
    "API",
    "calibrate a point-estimate model",
    api(lambda c, t: estimator_class().load(c["run"] / "gru").calibrate(c["ds"], {"osc_rand_30": [(0.0, 10.0)]})),
    "DataError",
    "point estimate",
    "no std to calibrate",
)
row(
    "API",
    "calibrate on seconds without a label",
    api(
        lambda c, t: (
            estimator_class()
            .load(c["run"] / "dsvb+-gru")
            .calibrate(
                __import__("dsvb_pyro").read_table(c["root"] / "ok.csv", c["root"] / "ok.toml"), {"c": [(-5, -1)]}
            )
        )
    ),
    "DataError",
    "no labelled state in the held-out seconds",
)
row(
    "API",
    "calibrate on data of other states",
    api(lambda c, t: estimator_class().load(c["run"] / "dsvb+-gru").calibrate(c["ds"], {"osc_rand_30": [(0.0, 10.0)]})),
    "DataError",
    "the data's measurements",
    "are not the model's",
)
row(
    "API",
    "read_table of a file that does not exist",
    api(lambda c, t: __import__("dsvb_pyro").read_table(t / "no.csv")),
    "DataError",
    "does not exist",
)
row(
    "API",
    "read_table with a columns file that does not exist",
    api(lambda c, t: __import__("dsvb_pyro").read_table(c["root"] / "ok.csv", t / "no.toml")),
    "DataError",
    "does not exist",
)
row(
    "API",
    "convert_logs without measurements",
    api(lambda c, t: __import__("dsvb_pyro").convert_logs(c["bag"], [])),
    "DataError",
    "at least one --measure",
)
row(
    "API",
    "export_estimator in an unknown format",
    api(
        lambda c, t: __import__("dsvb_pyro").export_estimator(
            estimator_class().load(c["run"] / "dsvb+-gru"), t / "x", "tflite"
        )
    ),
    "DataError",
    "--format must be one of",
)
row(
    "API",
    "predict_states on data of other measurements",
    api(lambda c, t: __import__("dsvb_pyro").predict_states(estimator_class().load(c["run"] / "gru"), c["ds"])),
    "DataError",
    "are not the model's (u, m)",
)
row(
    "API",
    "a StateEstimator of a point-estimate model",
    api(lambda c, t: __import__("dsvb_pyro").StateEstimator(c["run"] / "gru")),
    "DataError",
    "needs a DSVB checkpoint",
)
row(
    "API",
    "StateEstimator.step of the wrong width",
    api(lambda c, t: __import__("dsvb_pyro").StateEstimator(c["run"] / "dsvb+-gru").step([1.0, 2.0, 3.0])),
    "DataError",
    "expects 2 measurements",
)
row(
    "API",
    "get_scenario of an unknown scenario",
    api(lambda c, t: __import__("dsvb_pyro").get_scenario(9)),
    "DataError",
    "unknown scenario",
)
row(
    "model files",
    "Estimator.load of a model swapped in from another method's folder",
    api(lambda c, t: __import__("dsvb_pyro").Estimator.load(swapped_run(c, t))),
    "DataError",
    "a gru model in the run's dsvb+-gru folder",
)


@pytest.mark.parametrize("case", ROWS, ids=[r.id for r in ROWS])
def test_a_hostile_input_to_api_gets_its_answer_and_loses_nothing(case, hostile_files, tmp_path, capsys, monkeypatch):
    check_row(case, hostile_files, tmp_path, capsys, monkeypatch)
