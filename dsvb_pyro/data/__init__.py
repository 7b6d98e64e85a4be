"""Data layer: what a data set is, the PSF simulator, readers/writers, scenarios, scaling and windows.

Plain numpy and pandas (plus a torch Dataset in preprocessing); nothing here imports the model.
"""

from .schema import (  # noqa: F401
    PSF_CONFIGURATIONS,
    PSF_MEASUREMENTS,
    PSF_STATES,
    DataError,
    Recording,
    RobotDataset,
)
from .psf_pickle import psf_table, read_psf_pickle, write_psf_pickle  # noqa: F401
from .tidy import PSF_COLUMNS, ColumnMapping, read_tidy, tidy_frame, write_tidy  # noqa: F401
from .io import load_dataset, save_dataset  # noqa: F401
from .scenarios import PAPER_SCENARIOS, Scenario, custom_scenario, get_scenario  # noqa: F401
from .preprocessing import (  # noqa: F401
    DomainMixBatchSampler,
    MinMaxScaler,
    Scalers,
    StandardScaler,
    WindowDataset,
    WindowSet,
    build_windows,
    fit_scalers,
    make_windows,
    scale_recording,
    stitch_windows,
    validation_split,
)
