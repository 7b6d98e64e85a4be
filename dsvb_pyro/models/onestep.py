"""One step of the DSVB filter as a self-contained module, for TorchScript and ONNX: the estimator on the robot.

``OneStep(y, state, scale, observed) -> (mean, std, new_state, valid)``, one signature:

* inputs: raw measurements ``y`` [B, n_y]; the filter's ``state`` [B, S]; ``scale`` [B, n_x], the
  multiplier of each state's std (ones, or an interval scale the robot keeps online); ``observed``
  [B, n_x], a state label where the row has one and NaN elsewhere (all NaN: no label);
* outputs: the state estimate's ``mean`` and ``std`` [B, n_x] in physical units; the ``new_state``;
  ``valid`` [B], 1 where the measurements are finite and within ``PLAUSIBLE_SCALES`` of the scaler's
  scales from its centre (the rule training applies), 0 elsewhere: there the mean and std are NaN and
  the state is carried over unchanged, as over a sample the robot never sent.

The scalers are inside (the robot feeds raw sensor values), with the measurement angles the model wraps
(``wrap_centre``, ``wrap_period``: moved by whole turns to within half a turn of their centre first), and
the step is ``VRNN.step``, the model's one recursion, with the paper's test-time rule (the encoder mean fed
back). An observed state takes the place of the estimate in the memory, and its difference from the estimate
is carried into the estimates after it, as ``streaming.StateEstimator`` does: halving every
``offset_half_life`` rows, or kept longer where the labels show the error to last longer
(``evaluation.conformal.OnlineScale.carry``: from the sums over the pairs of consecutive labels of the state's
group). The state packs, per row, the memory h (and the LSTM's cell c), the last
scaled state fed back, the last scaled measurement, the carried correction and, per state, those sums (the
last label's normalised error, whether there was one, the rows since it, the sums of b_before b_now, of
b_before^2 and of the gaps, and the number of pairs); a new sequence starts from zeros
(:meth:`initial_state`), as ``VRNN.filter`` and ``streaming.StateEstimator`` do.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from ..data.checks import PLAUSIBLE_SCALES

INPUTS = ("y", "state", "scale", "observed")
OUTPUTS = ("mean", "std", "new_state", "valid")
CARRY_HALF_LIFE = 50.0  # rows over which a label's correction halves, at the shortest (StateEstimator's too)
MAX_RHO = 0.999  # the largest correlation the labels may show (Fisher's z of 1 is infinite); OnlineScale's too
CARRY_SLOTS = 7  # per state: last b, labelled, rows since, sum b_before b_now, sum b_before^2, sum of gaps, pairs


class OneStep(nn.Module):
    def __init__(
        self,
        vrnn,
        y_scale,
        y_offset,
        x_scale,
        x_offset,
        std_factor,
        clip_y: bool = False,
        offset_half_life: float | None = CARRY_HALF_LIFE,
        wrap: tuple | None = None,
        groups=None,
    ):
        super().__init__()
        self.vrnn = vrnn.eval()
        as_buffer = lambda v: torch.as_tensor(v, dtype=torch.float32).reshape(1, -1)  # noqa: E731
        self.register_buffer("y_scale", as_buffer(y_scale))
        self.register_buffer("y_offset", as_buffer(y_offset))
        self.register_buffer("x_scale", as_buffer(x_scale))
        self.register_buffer("x_offset", as_buffer(x_offset))
        self.register_buffer("std_factor", as_buffer(std_factor))
        centre, period = wrap if wrap is not None else ([0.0] * len(y_scale), [0.0] * len(y_scale))
        self.register_buffer("wrap_centre", as_buffer(centre))
        self.register_buffer("wrap_period", as_buffer(period))
        self.clip_y = bool(clip_y)
        self.offset_half_life = None if offset_half_life is None else float(offset_half_life)
        self.decay = 0.0 if offset_half_life is None else 0.5 ** (1.0 / float(offset_half_life))
        self.hidden = vrnn.memory.hidden_size
        self.lstm = vrnn.memory.kind == "lstm"
        self.n_x, self.n_y = vrnn.n_x, vrnn.n_y
        self.state_size = self.hidden * (2 if self.lstm else 1) + (2 + CARRY_SLOTS) * self.n_x + self.n_y
        # pools the carried correction's sums over each state's group (one group of every state by default)
        same = torch.zeros(self.n_x, self.n_x)
        for idx in groups if groups is not None else [range(self.n_x)]:
            idx = torch.as_tensor(list(idx), dtype=torch.long)
            same[idx[:, None], idx[None, :]] = 1.0
        self.register_buffer("same_group", same)

    def initial_state(self, batch: int = 1) -> torch.Tensor:
        return torch.zeros(batch, self.state_size)

    def example_inputs(self, batch: int = 1) -> tuple:
        """Inputs of a first step without a label: zeros, the initial state, scale 1, nothing observed."""
        return (
            torch.zeros(batch, self.n_y),
            self.initial_state(batch),
            torch.ones(batch, self.n_x),
            torch.full((batch, self.n_x), float("nan")),
        )

    def _carry(self, sxy, sxx, gaps, pairs) -> torch.Tensor:
        """[B, n_x] the share of the carried correction kept this row (``OnlineScale.carry``)."""
        if self.decay == 0:
            return torch.zeros_like(sxy)
        sxy, sxx, gaps, pairs = (torch.stack([sxy, sxx, gaps, pairs]) @ self.same_group).unbind(0)
        rho = (sxy / sxx.clamp_min(1e-30)).clamp(0.0, MAX_RHO)
        labels = pairs / self.same_group.sum(0)  # pairs of labelled rows, not of states
        fisher_z = 0.5 * torch.log((1.0 + rho) / (1.0 - rho))  # atanh, which ONNX export lacks
        sure = torch.tanh(fisher_z - 2.0 / torch.sqrt((labels - 3.0).clamp_min(1e-6)))
        kept = sure.clamp_min(1e-30) ** (pairs.clamp_min(1.0) / gaps.clamp_min(1.0))  # sure^(1 / mean gap)
        kept = torch.where(sure > 0, kept, torch.zeros_like(kept)).clamp_min(self.decay)
        return torch.where((labels > 3) & (sxx > 0), kept, torch.full_like(kept, self.decay))

    def forward(self, y: torch.Tensor, state: torch.Tensor, scale: torch.Tensor, observed: torch.Tensor):
        H, n_x = self.hidden, self.n_x
        y, state, scale, observed = (t.to(self.y_scale.dtype) for t in (y, state, scale, observed))
        on = self.wrap_period > 0
        period = torch.where(on, self.wrap_period, torch.ones_like(self.wrap_period))
        y = torch.where(on, y - period * torch.round((y - self.wrap_centre) / period), y)
        y_s = y * self.y_scale + self.y_offset
        valid = (torch.isfinite(y_s) & (y_s.abs() <= PLAUSIBLE_SCALES)).all(dim=1)
        y_s = torch.where(valid[:, None], y_s, torch.zeros_like(y_s))
        if self.clip_y:
            y_s = y_s.clamp(0.0, 1.0)
        if self.lstm:
            memory = (state[:, :H], state[:, H : 2 * H])
            rest = state[:, 2 * H :]
        else:
            memory = state[:, :H]
            rest = state[:, H:]
        x_prev, y_prev = rest[:, :n_x], rest[:, n_x : n_x + self.n_y]
        slots = [rest[:, n_x + self.n_y + k * n_x : n_x + self.n_y + (k + 1) * n_x] for k in range(1 + CARRY_SLOTS)]
        offset, last_b, labelled, since, sxy, sxx, gaps, pairs = slots
        v = self.vrnn
        memory, _, loc, std_s, x = v.step(memory, v.phi_y(y_prev), v.phi_x(x_prev), v.phi_y(y_s), None)
        raw = (loc - self.x_offset) / self.x_scale
        carried = offset * self._carry(sxy, sxx, gaps, pairs)
        seen = torch.isfinite(observed)
        obs = torch.nan_to_num(observed)
        x = torch.where(seen, obs * self.x_scale + self.x_offset, x)  # the label, not the estimate, feeds the memory
        if self.decay > 0:
            carried_next = torch.where(seen, obs - raw, carried)
        else:
            carried_next = carried
        model_std = std_s / self.x_scale * self.std_factor
        # the sums over pairs of consecutive labels that set the carried share (OnlineScale.update's)
        b = (obs - raw) / model_std
        pair = seen & (labelled > 0)
        zero = torch.zeros_like(b)
        sxy = sxy + torch.where(pair, last_b * b, zero)
        sxx = sxx + torch.where(pair, last_b * last_b, zero)
        gaps = gaps + torch.where(pair, since + 1, zero)
        pairs = pairs + pair.to(b.dtype)
        last_b = torch.where(seen, b, last_b)
        labelled = torch.where(seen, torch.ones_like(b), labelled)
        since = torch.where(seen, zero, since + 1)
        mean = torch.where(seen, obs, raw + carried)
        std = torch.where(seen, torch.zeros_like(raw), model_std * scale)
        packed = torch.cat([memory[0], memory[1]], dim=1) if self.lstm else memory
        carry_state = [carried_next, last_b, labelled, since, sxy, sxx, gaps, pairs]
        new_state = torch.where(valid[:, None], torch.cat([packed, x, y_s, *carry_state], dim=1), state)
        nan = torch.full_like(mean, float("nan"))
        mean = torch.where(valid[:, None], mean, nan)
        std = torch.where(valid[:, None], std, nan)
        return mean, std, new_state, valid.to(mean.dtype)
