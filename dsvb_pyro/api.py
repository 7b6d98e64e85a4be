"""The functions of the public API: what the command lines do, for a notebook or a script.

``from dsvb_pyro import read_table, simulate_finger, convert_logs, ...``. Each is a thin call of the layer
that does the work.
"""

from __future__ import annotations

from pathlib import Path


def read_table(path, columns=None, trust_pickle: bool | None = None, require_states: bool = True, nan: str = "error"):
    """Read recordings from a tidy table, the paper's pickle layout or a simulated data folder.

    Parameters
    ----------
    path : str or Path
        A ``.csv``/``.parquet`` table, a ``.pkl`` pickle (read only when trusted), or a folder.
    columns : str, Path, ColumnMapping or None
        The table's column mapping: a TOML file (``docs/examples/columns.toml``), a ``ColumnMapping``,
        or None for the names a Parquet file of the package stores, else the PSF layout.
    trust_pickle : bool, optional
        Open a pickle (it runs the code it holds); default: the environment's ``DSVB_TRUST_PICKLE``.
    require_states : bool
        False reads a table without (some of) its state columns; they are unlabelled.
    nan : {"error", "ffill"}
        A NaN measurement is refused, or takes the last finite value before it.

    Returns
    -------
    RobotDataset
        One recording per configuration and split, with names and units.

    Examples
    --------
    >>> data = read_table("docs/examples/arm.csv", "docs/examples/arm.toml")  # doctest: +SKIP
    """
    from .data.columns import ColumnMapping
    from .data.io import load_dataset

    mapping = columns if isinstance(columns, ColumnMapping) or columns is None else ColumnMapping.from_toml(columns)
    return load_dataset(Path(path), mapping, trust_pickle=trust_pickle, require_states=require_states, nan=nan)


def simulate_finger(
    seed: int = 0, train_len: int = 15000, test_len: int = 3000, out=None, progress: bool = False, **params
):
    """Simulate the paper's pneumatic soft finger in its six configurations (the default data).

    Parameters
    ----------
    seed : int
        Seed of the commands, the sensor noise and the contact events.
    train_len, test_len : int
        Samples (at 10 Hz) of each configuration's Train and Test recording.
    out : path, optional
        A folder to keep the data in (``psf.parquet``, ``psf.toml``, ``simulation.json``): read from it
        when it holds this very simulation, else simulated and written there. Without it, nothing is written.
    progress : bool
        Say what is read or simulated, and how long it took.
    **params
        Physical parameters of ``PSFParams`` to change (``docs/data.md``), e.g. ``channel_orifice_kpa=10``.

    Returns
    -------
    RobotDataset
        2 measurements (flex, pressure) and 22 states (2 contact forces, 10 markers' x and z).
    """
    import dataclasses
    import difflib

    from .data.simulator import PSFParams, ensure_simulated, simulate_psf

    fields = {f.name for f in dataclasses.fields(PSFParams)}
    for k in sorted(set(params) - fields):
        close = difflib.get_close_matches(k, fields, 1)
        raise TypeError(f"{k!r}: not a PSFParams parameter" + (f" (did you mean {close[0]!r}?)" if close else ""))
    physics = dataclasses.replace(PSFParams(), **params)
    if out is None:
        return simulate_psf(seed=seed, train_len=train_len, test_len=test_len, params=physics)
    return ensure_simulated(
        Path(out), seed=seed, train_len=train_len, test_len=test_len, params=physics, progress=progress
    )


def convert_logs(logs, measure, state=(), rate: float | None = None, **options):
    """Robot logs (ROS 1/2 bags, MCAP, HDF5, MATLAB) to the tidy table that ``fit`` reads.

    Parameters
    ----------
    logs : path or list of paths
        One file or ROS 2 bag folder per trial.
    measure, state : list of str
        ``TOPIC:FIELD[,FIELD...][=NAME,...][@UNIT]`` specs, e.g. ``"/valve/pressure:data[0:3]=p1,p2,p3@kPa"``.
    rate : float, optional
        The output clock in Hz (default: the fastest measurement topic's own stamps).
    **options
        ``clock``, ``interpolation``, ``max_gap``, ``gaps``, ``time``, ``configuration``,
        ``configuration_pattern``, ``configuration_topic``: as the command's flags (``dsvb convert --help``).

    Returns
    -------
    tuple of (pandas.DataFrame, ColumnMapping)
        The rows (trial, configuration, time, measurements, states) and their column mapping.
    """
    from .data.logs import Sources, convert_logs, parse_spec

    paths = [logs] if isinstance(logs, (str, Path)) else list(logs)
    specs = tuple(parse_spec(t, "measurement") for t in ([measure] if isinstance(measure, str) else measure))
    specs += tuple(parse_spec(t, "state") for t in ([state] if isinstance(state, str) else state))
    conv = convert_logs(paths, Sources(specs, rate=rate, **options))
    return conv.frame, conv.mapping


def predict_states(estimator, data, levels=(90.0,), nan: str = "error"):
    """Predict the states of every recording of `data` with a fitted model, one row per sample.

    ``estimator.predict_table(data)``, for code that holds a model from elsewhere.

    Parameters
    ----------
    estimator : Estimator
        Fitted, or loaded with ``Estimator.load``.
    data : RobotDataset
        Recordings with the model's measurements (states optional).
    levels : sequence of float
        Interval levels in percent.
    nan : {"error", "ffill"}
        What a NaN measurement gets: refused, or the last finite value before it.

    Returns
    -------
    pandas.DataFrame
        ``time``, ``trial``, ``configuration`` and, per state, ``<name>_mean``, ``<name>_std``,
        ``<name>_lo_<L>``, ``<name>_hi_<L>`` in physical units (the mean only for a point estimate).
    """
    return estimator.predict_table(data, levels=levels, nan=nan)


def export_estimator(estimator, out, format: str = "torchscript", carry_half_life: float = 50.0) -> dict:
    """Write a fitted DSVB's one-step estimator (scalers inside) as TorchScript or ONNX.

    Parameters
    ----------
    estimator : Estimator
        A fitted or loaded DSVB model.
    out : str or Path
        The file to write.
    format : {"torchscript", "onnx"}
        ONNX needs the ``deploy`` extra (onnx, onnxruntime).
    carry_half_life : float
        Rows over which a label's correction of the estimates after it halves, at the shortest (longer where
        the labels show the error to last; ``StateEstimator``'s ``offset_half_life``).

    Returns
    -------
    dict
        The metadata written with the file: names, units, state size, sampling interval.
    """
    from .workflows.export import export

    return export(estimator, Path(out), format, carry_half_life)


def run_ppc(run, out, num_samples: int = 100, windows: int = 8, seed: int = 0, data=None, figures: bool = True):
    """Posterior predictive checks and calibration of a saved DSVB run (what ``dsvb ppc`` writes).

    Parameters
    ----------
    run : str or Path
        A run folder of ``fit`` (or its DSVB model folder).
    out : str or Path
        The folder for the ArviZ netCDF, the tables and the figures.
    num_samples : int
        Posterior and predictive draws (>= 2).
    windows : int
        Test windows per configuration in the netCDF.
    seed : int
        Seed of the draws.
    data : str or Path, optional
        The data set (default: the one the run names).
    figures : bool
        Draw the figures.

    Returns
    -------
    dict
        ``paths`` (every file written), ``summary`` (the PPC table), ``calibration`` (coverage, CRPS, NLL
        per state group, and the recalibration), ``loaded`` (the DSVB Estimator).
    """
    from .workflows.ppc import run_ppc as _run_ppc

    return _run_ppc(Path(run), Path(out), data, num_samples, windows, seed, figures=figures)
