"""Evaluation of DSVB's probabilistic outputs, one idea per module.

* :mod:`.scores`: metrics as pure functions of numpy arrays (coverage, CRPS,
  Gaussian CRPS / NLL, predictive p-values) and the one per-group scoring loop.
* :mod:`.predictive`: posterior / prior predictive draws and state posteriors
  along a series, through Pyro.
* :mod:`.calibration`: post-hoc std recalibration, reliability curves and the
  calibration table of a checkpoint.
* :mod:`.arviz_export`: the ArviZ ``InferenceData`` of a check and its PPC summary.
* :mod:`.checkpoint`: which model folders and which data a check uses.

Nothing here draws figures (:mod:`dsvb_pyro.plots` does, and may import this
package; the reverse never happens). The CLI is ``python -m dsvb_pyro.ppc``.
"""
