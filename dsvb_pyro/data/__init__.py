"""Data layer: what a data set is, the PSF simulator, readers/writers, scenarios, scaling and windows.

Plain numpy and pandas (plus torch in batches, loaded on first use, so that the commands that only read
and write data start without torch); nothing here imports the model.
"""

from .columns import PSF_COLUMNS, ColumnMapping  # noqa: F401
from .io import load_dataset, save_dataset  # noqa: F401
from .psf_pickle import psf_table, read_psf_pickle, write_psf_pickle  # noqa: F401
from .scaling import MinMaxScaler, Scalers, StandardScaler, fit_scalers, scale_recording  # noqa: F401
from .scenarios import PAPER_SCENARIOS, Scenario, custom_scenario, get_scenario  # noqa: F401
from .schema import (  # noqa: F401
    PSF_CONFIGURATIONS,
    PSF_MEASUREMENTS,
    PSF_STATES,
    DataError,
    Recording,
    RobotDataset,
)
from .tidy import read_tidy  # noqa: F401
from .tidy_writer import tidy_frame, write_tidy  # noqa: F401
from .windows import WindowSet, build_windows, make_windows, stitch_windows, validation_split  # noqa: F401


def __getattr__(name: str):
    if name in ("DomainMixBatchSampler", "WindowDataset"):
        from . import batches

        return getattr(batches, name)
    raise AttributeError(f"module 'dsvb_pyro.data' has no attribute {name!r}")
