"""One step of the DSVB filter as a self-contained module, for TorchScript and ONNX: the estimator on the robot.

``OneStep(y, state) -> (mean, std, new_state)``: raw measurements [B, n_y] and the filter's state
[B, S] in, the state estimate's mean and std [B, n_x] in physical units and the next state out. The
scalers are inside (the robot feeds raw sensor values), and the step is ``VRNN.step``, the model's one
recursion, with the paper's test-time rule (the encoder mean fed back). The state packs, per row,
the memory h (and the LSTM's cell c), the last scaled state estimate and the last scaled measurement;
a new sequence starts from zeros (:meth:`initial_state`), as ``VRNN.filter`` and
``streaming.StateEstimator`` do.
"""

from __future__ import annotations

import torch
import torch.nn as nn


class OneStep(nn.Module):
    def __init__(self, vrnn, y_scale, y_offset, x_scale, x_offset, std_factor, clip_y: bool = False):
        super().__init__()
        self.vrnn = vrnn.eval()
        as_buffer = lambda v: torch.as_tensor(v, dtype=torch.float32).reshape(1, -1)  # noqa: E731
        self.register_buffer("y_scale", as_buffer(y_scale))
        self.register_buffer("y_offset", as_buffer(y_offset))
        self.register_buffer("x_scale", as_buffer(x_scale))
        self.register_buffer("x_offset", as_buffer(x_offset))
        self.register_buffer("std_factor", as_buffer(std_factor))
        self.clip_y = bool(clip_y)
        self.hidden = vrnn.memory.hidden_size
        self.lstm = vrnn.memory.kind == "lstm"
        self.n_x, self.n_y = vrnn.n_x, vrnn.n_y
        self.state_size = self.hidden * (2 if self.lstm else 1) + self.n_x + self.n_y

    def initial_state(self, batch: int = 1) -> torch.Tensor:
        return torch.zeros(batch, self.state_size)

    def forward(self, y: torch.Tensor, state: torch.Tensor):
        H = self.hidden
        y_s = y * self.y_scale + self.y_offset
        if self.clip_y:
            y_s = y_s.clamp(0.0, 1.0)
        if self.lstm:
            memory = (state[:, :H], state[:, H : 2 * H])
            rest = state[:, 2 * H :]
        else:
            memory = state[:, :H]
            rest = state[:, H:]
        x_prev, y_prev = rest[:, : self.n_x], rest[:, self.n_x :]
        v = self.vrnn
        memory, _, loc, scale, x = v.step(memory, v.phi_y(y_prev), v.phi_x(x_prev), v.phi_y(y_s), None)
        packed = torch.cat([memory[0], memory[1]], dim=1) if self.lstm else memory
        new_state = torch.cat([packed, x, y_s], dim=1)
        mean = (loc - self.x_offset) / self.x_scale
        std = scale / self.x_scale * self.std_factor
        return mean, std, new_state
