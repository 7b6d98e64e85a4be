"""The figures people look at (matplotlib, safe under the Agg backend), by subject.

* :mod:`.data`: the simulator and data sets;
* :mod:`.experiment`: the experiment grid;
* :mod:`.ppc`: the posterior, predictive checks and calibration.

Each function takes data (and optionally axes) and returns the matplotlib Figure
it drew on; nothing here writes files. The figures may use :mod:`dsvb_pyro.evaluation`;
that package never imports these.
"""

from ._pyplot import pyplot
from .data import (
    DOMAIN_COLOURS,
    plot_configurations,
    plot_data_ranges,
    plot_finger_shapes,
    plot_hysteresis,
    plot_recording_stretch,
)
from .grid_figures import (
    TRAINING_TERMS,
    plot_force_tip_series,
    plot_forest,
    plot_training_curves,
    plot_tsne_domains,
    resultant_force_and_tip,
)
from .probabilistic import (
    pick_states,
    plot_ppc_density,
    plot_ppc_timeseries,
    plot_reliability,
    plot_state_bands,
    plot_state_series,
)

__all__ = [
    "pyplot",
    "DOMAIN_COLOURS",
    "plot_configurations",
    "plot_data_ranges",
    "plot_finger_shapes",
    "plot_hysteresis",
    "plot_recording_stretch",
    "TRAINING_TERMS",
    "plot_force_tip_series",
    "plot_forest",
    "plot_training_curves",
    "plot_tsne_domains",
    "resultant_force_and_tip",
    "pick_states",
    "plot_ppc_density",
    "plot_ppc_timeseries",
    "plot_reliability",
    "plot_state_bands",
    "plot_state_series",
]
