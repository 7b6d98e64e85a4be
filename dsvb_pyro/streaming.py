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

A row may carry a label (``step(y_n, observed)``, ``stream --labels``). Three things follow:

* the observed states take the place of the filter's x_n in its memory (as a labelled x_n would be);
* the label's difference from the network's estimate is added to the estimates after it, halving every
  `offset_half_life` rows, or kept longer where the labels show the error to last longer
  (``OnlineScale.carry``: a sensor offset that lasts minutes is kept for minutes): the estimates after a
  label start from it, and drift back to the network's own as the label ages;
* the interval scale of each state group it touches is set again by ``evaluation.conformal.OnlineScale``
  (the conformal quantile of the last labels' scores, adaptive conformal inference, and a profile of the
  time since the last label, as narrow as the carried correction makes the error), scored against the
  estimate made before the label was seen.

    est = StateEstimator("runs/tip_to_surface-fast-seed0/dsvb-gru")
    for y_n in stream:            # y_n: [n_y] raw measurements
        mean, std = est.step(y_n)  # [n_x] each, physical units
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .data.checks import plausible_for_model
from .data.schema import DataError
from .evaluation.conformal import OnlineScale
from .models.onestep import CARRY_HALF_LIFE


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
    online_gamma : float
        Step of the online interval scale per revealed label (``evaluation.conformal.OnlineScale``).
    offset_half_life : float
        Rows over which a label's correction of the estimates halves, at the shortest (None: no carried
        correction).
    level : float
        The coverage the online update aims the intervals at.
    online_window : int
        Revealed labels whose scores set the online scale's windowed quantile.
    learn_carry : bool
        Whether a label's correction is kept longer where the labels show the error to last longer (the
        default, as the exported step does) or halves every `offset_half_life` rows throughout.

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
        online_gamma: float = 0.05,
        level: float = 0.9,
        offset_half_life: float | None = CARRY_HALF_LIFE,
        online_window: int = 100,
        learn_carry: bool = True,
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
            (online_gamma, level, offset_half_life, online_window, learn_carry),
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
        online_gamma: float = 0.05,
        level: float = 0.9,
        offset_half_life: float | None = CARRY_HALF_LIFE,
        online_window: int = 100,
        learn_carry: bool = True,
    ):
        """Make an estimator around a VRNN and its (y, x) scalers, without a checkpoint (tests, benchmarks)."""
        self = cls.__new__(cls)
        self._setup(
            vrnn,
            scalers,
            state_names,
            measurement_names,
            state_groups,
            particles,
            seed,
            None,
            (online_gamma, level, offset_half_life, online_window, learn_carry),
        )
        self.loaded = None
        return self

    def _setup(
        self,
        vrnn,
        scalers,
        state_names,
        measurement_names,
        state_groups,
        particles,
        seed,
        recalibration,
        labels,
    ):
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
        self._groups = dict(state_groups or {"states": tuple(range(self.n_x))})
        gamma, level, half_life, window, learn_carry = labels
        if half_life is not None and not (np.isfinite(half_life) and half_life > 0):
            raise DataError(f"offset_half_life must be None or a positive number of rows, got {half_life}")
        self._online_args = (float(gamma), float(level), int(window), bool(learn_carry))
        self._offset_decay = 0.0 if half_life is None else 0.5 ** (1.0 / float(half_life))
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, keep_scale: bool = False) -> None:
        """Start a new sequence: memory h_0 = 0, x_{-1} = 0, y_{-1} = 0 (as the whole-sequence filter).

        No correction is carried into it. `keep_scale`: keep the interval scale that the labels of the past
        sequences set (it describes the model on this robot, not the sequence); by default it starts from the
        model's own intervals again.
        """
        rows = self.particles or 1
        like = next(self.vrnn.parameters())
        with torch.inference_mode():
            self._state = self.vrnn.memory.initial_state(rows, like)
            self._ex_prev = self.vrnn.phi_x(like.new_zeros(rows, self.n_x))
            self._ey_prev = self.vrnn.phi_y(like.new_zeros(rows, self.n_y))
        self._generator = torch.Generator().manual_seed(self.seed)
        self.n_steps = 0
        gamma, level, window, learn_carry = self._online_args
        if keep_scale and getattr(self, "online", None) is not None:
            self.online.new_sequence()
        else:
            self.online = OnlineScale(
                self._groups, level=level, gamma=gamma, decay=self._offset_decay, window=window, learn_carry=learn_carry
            )
        self.offset = np.zeros(self.n_x)  # physical units: the last labels' correction, as it has decayed

    # ------------------------------------------------------------------ one step
    def step_scaled(
        self, y_scaled: torch.Tensor, x_observed: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One filter step on a scaled measurement [n_y]: (mean, std) of x_n, scaled units, [n_x] tensors.

        `x_observed` [n_x] (scaled, NaN where not observed): those states replace x_n in the memory that the
        next step reads. The returned mean and std are the estimate before the observation.
        """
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
            if v.cfg.feed_mean:
                x = loc  # the memory reads the mean path, as in training
            if x_observed is not None:
                seen = torch.isfinite(x_observed)
                x = torch.where(seen, torch.nan_to_num(x_observed).to(x.dtype), x)
            self._ex_prev, self._ey_prev = v.phi_x(x), ey
        self.n_steps += 1
        return mean, std

    def step(self, y_n, observed=None) -> tuple[np.ndarray, np.ndarray]:
        """One raw measurement [n_y] in; state mean and std [n_x] out, physical units.

        `observed` [n_x], physical units, NaN where not known: a label of this row. Its states come out as
        the label with std 0, feed the filter's memory in place of its estimate, and move the interval scale
        of their groups (``online``).
        """
        y = np.asarray(y_n, dtype=np.float64).reshape(-1)
        if y.shape[0] != self.n_y:
            raise DataError(f"step expects {self.n_y} measurements {self.measurement_names}; got shape {np.shape(y_n)}")
        if not np.all(np.isfinite(y)):
            raise DataError(f"step: measurement {y.tolist()} contains NaN or inf")
        ys = self.y_scaler.transform(y[None])[0]
        plausible_for_model(y, ys, self.measurement_names)
        obs_scaled = None
        if observed is not None:
            observed = np.asarray(observed, dtype=np.float64).reshape(-1)
            if observed.shape[0] != self.n_x:
                raise DataError(f"step: a label has {self.n_x} states {self.state_names}; got shape {observed.shape}")
            if np.isinf(observed).any():
                raise DataError(f"step: label {observed.tolist()} contains inf")
            obs_scaled = torch.from_numpy((observed * self._x_div + self._x_min).astype(np.float32))
        mean, std = self.step_scaled(torch.from_numpy(ys.astype(np.float32)), obs_scaled)
        raw = (mean.numpy().astype(np.float64) - self._x_min) / self._x_div
        std = std.numpy().astype(np.float64) / self._x_div * self._std_factor
        self.offset *= self.online.carry(self.n_x)  # the share the labels' own correlation says to keep
        mean = raw + self.offset
        k = self.online.factor(self.n_x)  # this row's interval scale, before its own label is seen
        self.online.update(mean, std, observed, raw)
        if observed is not None:
            seen = np.isfinite(observed)
            if self._offset_decay:
                self.offset = np.where(seen, observed - raw, self.offset)
            mean, std = np.where(seen, observed, mean), np.where(seen, 0.0, std)
        return mean, std * k

    def run(self, y_seq) -> tuple[np.ndarray, np.ndarray]:
        """`step` over a raw sequence [T, n_y] (continuing from the current memory): means, stds [T, n_x]."""
        out = [self.step(y) for y in np.asarray(y_seq)]
        if not out:
            return np.zeros((0, self.n_x)), np.zeros((0, self.n_x))
        return np.stack([m for m, _ in out]), np.stack([s for _, s in out])
