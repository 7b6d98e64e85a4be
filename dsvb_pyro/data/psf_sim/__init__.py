"""Physics simulator of the pneumatic soft finger (PSF) rig.

The real PSF recordings are not public, so this package simulates the same rig
(see ``docs/data.md`` for the model, the equations and the reasons behind
every parameter value). In short:

* **Mechanics** -- a pseudo-rigid-body chain of ``N = 10`` segments of
  ``L/N = 10 mm`` on an inextensible base layer. Joint ``i`` (relative angle
  ``theta_i``, at the proximal end of segment ``i``) carries a mildly
  stiffening torsional spring (stiffer toward the base) in parallel with a
  Maxwell element (a standard linear solid), and a viscous damper. The chain
  is overdamped: it relaxes toward the minimum of elastic energy minus
  pressure work plus contact energy with a time constant of ~0.1 s.
* **Pneumatics** -- the chamber pressure follows the commanded pressure with
  a first-order lag (faster inflating than deflating); the chambers along the
  finger fill in series through orifice channels (flow ~ sqrt of the pressure
  difference), so the distal chambers lag after fast steps but hardly under
  slow oscillation. Pressure produces a bending moment at every joint that
  saturates in ``p``.
* **Contact** -- a rigid circular bulb on a load cell; the finger's front
  surface (a capsule of radius ``front_thickness_mm`` around the base layer)
  touches it through a Hertz penalty law ``F = k * delta**1.5`` plus
  Hunt-Crossley damping. The load cell reports the total reaction on the bulb.
  Tip contact: the bulb is fixed near the tip's bending path. Surface
  contact: a robot arm moves the finger base smoothly and randomly along the
  finger axis, so the bulb (in the finger-base frame) wanders along the front
  surface. Free: no bulb, force identically zero.
* **Sensors** -- a resistive flex sensor (Spectra Symbol type) along joints
  2..9 with a saturating resistance curve, creep, contact-pressure
  sensitivity, read through a voltage divider by a 10-bit ADC with noise and a
  slow drift; a pressure sensor with white noise.

Integration is linearly implicit (a Rosenbrock-Euler step with the exact
elastic and contact stiffness), so it is stable for every parameter inside
the ranges :meth:`PSFParams.validate` enforces. All recordings of a data set
are integrated as one batch in one vectorised time loop.

Coordinates (all in the finger-base frame, mm): ``z`` along the unactuated
finger (base at 0, tip at 100), ``x`` the bending direction, toward the bulb.

Modules, one idea each:

* :mod:`.params` -- :class:`PSFParams`, its ranges and derived per-joint
  quantities; ``OUTPUT_DT_S`` and ``SIMULATOR_VERSION``;
* :mod:`.commands` -- the pressure commands and the arm's motion;
* :mod:`.dynamics` -- pneumatics, joint mechanics, contact and the batched
  integrator;
* :mod:`.sensors` -- markers, the flex sensor's ADC counts, the noisy readings;
* :mod:`.simulate` -- :func:`simulate_response`, :func:`static_shape`,
  :func:`simulate_psf`;
* :mod:`.store` -- simulated data folders on disk and their cache.

``dsvb_pyro.data.simulator`` re-exports the public names.
"""

from __future__ import annotations

from .commands import oscillatory_command, random_command, surface_bulb_z
from .dynamics import channel_step
from .generate import simulate_psf, simulate_response, static_shape
from .params import OUTPUT_DT_S, SIMULATOR_VERSION, PSFParams
from .sensors import flex_adc, markers_from_angles
from .store import default_data_dir, ensure_simulated, read_simulation_record, write_simulation

__all__ = [
    "SIMULATOR_VERSION",
    "OUTPUT_DT_S",
    "PSFParams",
    "simulate_psf",
    "simulate_response",
    "static_shape",
    "markers_from_angles",
    "flex_adc",
    "channel_step",
    "oscillatory_command",
    "random_command",
    "surface_bulb_z",
    "default_data_dir",
    "ensure_simulated",
    "read_simulation_record",
    "write_simulation",
]
