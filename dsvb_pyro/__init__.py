"""dsvb_pyro: DSVB (domain-adaptable sequential variational Bayes) for soft-robot state inference, in Pyro.

The public API, importable from the package root::

    from dsvb_pyro import Estimator, get_scenario, read_table, simulate_finger

    data = simulate_finger(train_len=600, test_len=200)       # or read_table("robot.csv", "robot.toml")
    est = Estimator("dsvb+-gru", preset="smoke").fit(data, get_scenario(1))
    pred = est.predict(data.get("osc_rand_30", "Test").y)     # states in physical units: pred.loc, pred.scale

The names load on first use, so that ``import dsvb_pyro`` stays light. (The commands are the submodules
of the same names: ``dsvb_pyro.convert``, ``dsvb_pyro.simulate``, ...; ``python -m dsvb_pyro.<command>``.)
"""

from __future__ import annotations

import importlib

__version__ = "0.5.0"

#: public name -> (module, attribute)
_PUBLIC = {
    "Estimator": ("dsvb_pyro.estimator", "Estimator"),
    "Prediction": ("dsvb_pyro.estimator", "Prediction"),
    "StateEstimator": ("dsvb_pyro.streaming", "StateEstimator"),
    "RobotDataset": ("dsvb_pyro.data.schema", "RobotDataset"),
    "Recording": ("dsvb_pyro.data.schema", "Recording"),
    "DataError": ("dsvb_pyro.data.schema", "DataError"),
    "ColumnMapping": ("dsvb_pyro.data.columns", "ColumnMapping"),
    "Scenario": ("dsvb_pyro.data.scenarios", "Scenario"),
    "get_scenario": ("dsvb_pyro.data.scenarios", "get_scenario"),
    "custom_scenario": ("dsvb_pyro.data.scenarios", "custom_scenario"),
    "read_table": ("dsvb_pyro.api", "read_table"),
    "simulate_finger": ("dsvb_pyro.api", "simulate_finger"),
    "convert_logs": ("dsvb_pyro.api", "convert_logs"),
    "predict_states": ("dsvb_pyro.api", "predict_states"),
    "export_estimator": ("dsvb_pyro.api", "export_estimator"),
    "run_ppc": ("dsvb_pyro.api", "run_ppc"),
    "plots": ("dsvb_pyro.plots", None),
    "get_preset": ("dsvb_pyro.config", "get_preset"),
}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str):
    if name in _PUBLIC:
        module, attr = _PUBLIC[name]
        value = importlib.import_module(module) if attr is None else getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'dsvb_pyro' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
