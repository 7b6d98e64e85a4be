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
