"""The PSF simulator's public names, in one place: ``from dsvb_pyro.data.simulator import ...``.

The code lives in the package :mod:`dsvb_pyro.data.psf_sim` (parameters,
commands, dynamics, sensors, entry points, storage; its docstring gives the
overview of the physics). This module keeps the short, stable import path
that the CLIs, notebooks, benchmarks and ``docs/data.md`` use.
"""

from __future__ import annotations

from .psf_sim import (  # noqa: F401
    OUTPUT_DT_S,
    SIMULATOR_VERSION,
    PSFParams,
    __all__,  # noqa: F401
    channel_step,
    default_data_dir,
    ensure_simulated,
    flex_adc,
    markers_from_angles,
    oscillatory_command,
    random_command,
    read_simulation_record,
    simulate_psf,
    simulate_response,
    static_shape,
    surface_bulb_z,
    write_simulation,
)
