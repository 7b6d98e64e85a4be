"""Online state estimation, one measurement at a time (the robot samples every 100 ms).

:class:`StateEstimator` loads a saved model and runs the DSVB posterior filter
(paper eqs. (7c), (8): ``VRNN.step``) one step per call: raw measurement in, state mean and std out,
in physical units. The default is the paper's test-time rule: the encoder mean
x_n fed back into the memory, the encoder std as the uncertainty. It computes
exactly what ``VRNN.filter(y, sample=False)`` / ``predict_series(..., whole=True)``
compute over the whole sequence, from the same weights and the same initial
memory (zeros), so its output matches whole-sequence inference to float tolerance.

``particles=N`` propagates N posterior samples instead (each draws its own
x_n = mu_n + sigma_n eps_n and feeds it back, as ``DSVB.posterior_samples``),
and reports their mean and std: the uncertainty then includes the spread of
the paths, not only the last step's encoder std.

    est = StateEstimator("runs/tip_to_surface-fast-seed0/dsvb-gru")
    for y_n in stream:            # y_n: [n_y] raw measurements
        mean, std = est.step(y_n)  # [n_x] each, physical units
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .data.schema import DataError


class StateEstimator:
    """Per-sample DSVB state estimate: raw measurement in, state mean and std out, physical units.

    Parameters
    ----------
    checkpoint : path
        A model folder (holding model.pt), or a run folder holding one model.
    particles : int, optional
        None for the mean path (deterministic, the paper's test-time rule), or N >= 1 sampled paths.
    seed : int
        Seed of the particles' draws (``reset()`` restarts the same stream).
    recalibration : dict, optional
        {group: factor} that multiplies the std of each state group (e.g. the ``gaussian_factors`` of
        ``dsvb_pyro.ppc``'s recalibration.json); by default the model's own calibration
        (``Estimator.calibrate``, ``fit --set calibration_s=C``), where it has one.
    model : Estimator, optional
        A fitted estimator instead of a checkpoint.

    Examples
    --------
    >>> est = StateEstimator("runs/arm/dsvb+-gru")   # doctest: +SKIP
    >>> mean, std = est.step([25.3, 53.2, -0.1])     # doctest: +SKIP
    """

    def __init__(
        self,
        checkpoint=None,
        particles: int | None = None,
        seed: int = 0,
        recalibration: dict | None = None,
        *,
        model=None,
    ):
        from .estimator import Estimator
        from .evaluation.model_folders import find_model

        loaded = model if model is not None else Estimator.load(find_model(Path(checkpoint)))
        if not loaded.has_posterior:
            raise DataError(
                f"StateEstimator needs a DSVB checkpoint; {checkpoint} holds a {loaded.label!r} model (no posterior)"
            )
        if recalibration is None:
            recalibration = (getattr(loaded, "meta", None) or {}).get("calibration", {}).get("factors")
        self._setup(
            loaded.net.vrnn,
            loaded.scalers,
            loaded.state_names,
            loaded.measurement_names,
            loaded.state_groups,
            particles,
            seed,
            recalibration,
        )
        self.loaded = loaded

    @classmethod
    def from_network(
        cls,
        vrnn,
        scalers,
        particles: int | None = None,
        seed: int = 0,
        state_names=None,
        measurement_names=None,
        state_groups=None,
    ):
        """Make an estimator around a VRNN and its (y, x) scalers, without a checkpoint (tests, benchmarks)."""
        self = cls.__new__(cls)
        self._setup(vrnn, scalers, state_names, measurement_names, state_groups, particles, seed, None)
        self.loaded = None
        return self

    def _setup(self, vrnn, scalers, state_names, measurement_names, state_groups, particles, seed, recalibration):
        if particles is not None and int(particles) < 1:
            raise DataError(f"particles must be None or >= 1, got {particles}")
        self.vrnn = vrnn.eval()
        self.y_scaler, self.x_scaler = scalers
        self.n_y, self.n_x = vrnn.n_y, vrnn.n_x
        self.state_names = tuple(state_names or (f"x{i}" for i in range(self.n_x)))
        self.measurement_names = tuple(measurement_names or (f"y{i}" for i in range(self.n_y)))
        self.particles = None if particles is None else int(particles)
        self.seed = int(seed)
        # physical = scaled / scale_ + offset; std_phys = std_scaled / scale_ (times a recalibration factor)
        xs = self.x_scaler
        self._x_div = np.asarray(xs.scale_, dtype=np.float64)
        self._x_min = np.asarray(xs.min_, dtype=np.float64)
        self._std_factor = np.ones(self.n_x)
        if recalibration:
            groups = state_groups or {}
            for g, k in recalibration.items():
                if g not in groups:
                    raise DataError(f"recalibration names state group {g!r}; groups are {list(groups)}")
                self._std_factor[list(groups[g])] = float(k)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Start a new sequence: memory h_0 = 0, x_{-1} = 0, y_{-1} = 0 (as the whole-sequence filter)."""
        rows = self.particles or 1
        like = next(self.vrnn.parameters())
        with torch.inference_mode():
            self._state = self.vrnn.memory.initial_state(rows, like)
            self._ex_prev = self.vrnn.phi_x(like.new_zeros(rows, self.n_x))
            self._ey_prev = self.vrnn.phi_y(like.new_zeros(rows, self.n_y))
        self._generator = torch.Generator().manual_seed(self.seed)
        self.n_steps = 0

    # ------------------------------------------------------------------ one step
    def step_scaled(self, y_scaled: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One filter step on a scaled measurement [n_y]: (mean, std) of x_n, scaled units, [n_x] tensors."""
        v = self.vrnn
        rows = self.particles or 1
        with torch.inference_mode():
            ey = v.phi_y(y_scaled.reshape(1, self.n_y)).expand(rows, -1)
            eps = (
                None
                if self.particles is None
                else torch.randn((rows, self.n_x), generator=self._generator, dtype=ey.dtype)
            )
            self._state, _, loc, scale, x = v.step(self._state, self._ey_prev, self._ex_prev, ey, eps)
            if self.particles is None:
                mean, std = loc[0], scale[0]
            else:
                mean = x.mean(0)
                std = x.std(0, unbiased=False) if rows > 1 else scale[0]
            self._ex_prev, self._ey_prev = v.phi_x(x), ey
        self.n_steps += 1
        return mean, std

    def step(self, y_n) -> tuple[np.ndarray, np.ndarray]:
        """One raw measurement [n_y] in; state mean and std [n_x] out, physical units."""
        y = np.asarray(y_n, dtype=np.float64).reshape(-1)
        if y.shape[0] != self.n_y:
            raise DataError(f"step expects {self.n_y} measurements {self.measurement_names}; got shape {np.shape(y_n)}")
        if not np.all(np.isfinite(y)):
            raise DataError(f"step: measurement {y.tolist()} contains NaN or inf")
        ys = self.y_scaler.transform(y[None])[0]
        mean, std = self.step_scaled(torch.from_numpy(ys.astype(np.float32)))
        mean = (mean.numpy().astype(np.float64) - self._x_min) / self._x_div
        std = std.numpy().astype(np.float64) / self._x_div * self._std_factor
        return mean, std

    def run(self, y_seq) -> tuple[np.ndarray, np.ndarray]:
        """`step` over a raw sequence [T, n_y] (continuing from the current memory): means, stds [T, n_x]."""
        out = [self.step(y) for y in np.asarray(y_seq)]
        return np.stack([m for m, _ in out]), np.stack([s for _, s in out])
