"""Actuator faults, sensor errors and moment disturbances, per environment.

The plant sees the faulty surfaces (loss of effectiveness scales a surface's deflection, a bias adds
to it, a stuck surface stops moving); the controller measures the actuator positions and a state
corrupted by sensor bias and white noise; a moment disturbance adds to the body moments. Only the
environments listed in ``FaultSpec.envs`` (all when empty) are affected. The noise of an environment is a
counter-based draw (:mod:`hsuav_torch.counter_rng`) of (seed, environment index, time, channel), so an
environment sees the same noise in a batch of any size.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from typing import ClassVar, NamedTuple, Sequence

import torch
from torch import Tensor

from ..columns import columns
from ..counter_rng import environment_indices, hash32, normal, seed_key
from ..vehicle.state import STATE_NAMES, VehicleState, named, stacked

__all__ = ["Faults", "FaultInputs", "FaultSpec", "SURFACES", "SENSOR_CHANNELS"]

SURFACES = ("left", "right", "rudder")
SENSOR_CHANNELS = STATE_NAMES
_ANGULAR = {"gamma", "chi", "alpha", "beta", "mu", "p", "q", "r"}
_NOISE_STREAM = zlib.crc32(b"sensor_noise")


@dataclass
class FaultSpec:
    """Faults and disturbances, applied to the environments ``envs`` (empty: every environment).

    Surfaces are named ``left``, ``right`` (elevons) and ``rudder``; sensor channels by state name
    (``alpha``, ``q``, ...; angles in deg, rates in deg/s, V in m/s, h in m).
    """

    envs: list[int] = field(default_factory=list)
    onset_time: float = 5.0  # s, when the actuator faults (effectiveness, bias, stuck) start
    effectiveness: dict[str, float] = field(default_factory=dict)  # surface -> remaining fraction (LOE)
    bias_deg: dict[str, float] = field(default_factory=dict)  # surface -> deflection bias
    stuck_surface: str = ""  # surface frozen from onset_time on
    stuck_at_deg: float | None = None  # None: where it is at stuck_time
    sensor_noise: dict[str, float] = field(default_factory=dict)  # channel -> white-noise std
    sensor_bias: dict[str, float] = field(default_factory=dict)  # channel -> bias
    moment_amplitude: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # N m (roll, pitch, yaw)
    moment_shape: str = "gust"  # gust: one 1 - cos pulse of moment_length; sine: from moment_start on
    moment_start: float = 5.0
    moment_length: float = 2.0  # s, pulse length or sine period


class FaultInputs(NamedTuple):
    """The faults of one controller period, as inputs of the period (tensors: one compiled period serves every value),
    made by :meth:`Faults.inputs` on the host before each period.

    time : s, [] float64: the period's time, which keys the sensor noise.
    effectiveness, bias : [B, 3] (left, right, rudder): the surfaces' remaining fraction and bias (rad), 1 and 0
        before ``onset_time``.
    stuck, stuck_position : bool [B, 3] and rad [B, 3]: the stuck surfaces and where they stuck.
    moment : [B, 3] N m, the moment disturbance (roll, pitch, yaw).
    """

    time: Tensor
    effectiveness: Tensor
    bias: Tensor
    stuck: Tensor
    stuck_position: Tensor
    moment: Tensor


class Faults:
    """The faults of one run for a batch of B environments (see :class:`FaultSpec`): what they are per environment
    (tensors it holds, fixed for the run) and, by :meth:`inputs`, what they are at each period.

    ``env_ids`` are the environments' indices (default 0 .. B - 1), which ``FaultSpec.envs`` refer to."""

    # The spec's numbers reach the traced period only as the tensors and flags made of them here (the host's
    # inputs() and disturbance() read the spec itself), so a compiled period serves every amplitude, onset and bias.
    _untraced: ClassVar[frozenset[str]] = frozenset({"cfg"})

    def __init__(self, cfg: FaultSpec, batch_size: int, dtype: torch.dtype, device: torch.device,
                 seed: int | Sequence[int],
                 env_ids: Sequence[int] | None = None) -> None:
        self.cfg = cfg
        ids = environment_indices(batch_size, env_ids)
        mask = torch.isin(ids, torch.as_tensor(list(cfg.envs), dtype=torch.int64)) if cfg.envs else \
            torch.ones(batch_size, dtype=torch.bool)
        mask = mask.to(device)
        m = mask.to(dtype).unsqueeze(-1)
        self.mask = mask
        eff = torch.tensor([cfg.effectiveness.get(s, 1.0) for s in SURFACES], dtype=dtype, device=device)
        bias = torch.tensor([math.radians(cfg.bias_deg.get(s, 0.0)) for s in SURFACES], dtype=dtype, device=device)
        self._effectiveness = 1.0 + m * (eff - 1.0)  # [B, 3], from onset_time on
        self._bias = m * bias  # [B, 3]
        self.has_surface_faults = bool(cfg.effectiveness) or bool(cfg.bias_deg)
        self.stuck_index = SURFACES.index(cfg.stuck_surface) if cfg.stuck_surface else None
        # What the inputs are where nothing is active: each its own tensor (inputs that share storage would make a
        # compiled period guard on the sharing).
        self._healthy = (torch.ones_like(self._effectiveness), torch.zeros_like(self._bias),
                         torch.zeros(batch_size, 3, dtype=torch.bool, device=device),
                         torch.zeros(batch_size, 3, dtype=dtype, device=device),
                         torch.zeros(batch_size, 3, dtype=dtype, device=device))
        k = lambda name: math.radians(1.0) if name in _ANGULAR else 1.0  # noqa: E731
        noise = torch.tensor([cfg.sensor_noise.get(n, 0.0) * k(n) for n in STATE_NAMES], dtype=dtype, device=device)
        sbias = torch.tensor([cfg.sensor_bias.get(n, 0.0) * k(n) for n in STATE_NAMES], dtype=dtype, device=device)
        self.noise_std, self.sensor_bias = m * noise, m * sbias
        self.has_sensor_faults = bool(cfg.sensor_noise) or bool(cfg.sensor_bias)
        # The noise's keys that do not change in a run (seed, environment, stream), hashed once: a period hashes on
        # from there with its time and the channel (fewer integer mixes in a compiled period; docs/performance.md).
        self.noise_start = hash32(seed_key(seed), ids, _NOISE_STREAM).unsqueeze(-1).to(device)  # int64 [B, 1]
        self.noise_channels = torch.arange(len(STATE_NAMES), device=device)
        self.moment = m * torch.tensor(list(cfg.moment_amplitude), dtype=dtype, device=device)
        self.has_disturbance = any(v != 0 for v in cfg.moment_amplitude)
        self.device = device

    @property
    def any(self) -> bool:
        """Whether this run has any fault or disturbance."""
        return self.has_surface_faults or self.has_sensor_faults or self.has_disturbance or self.stuck_index is not None

    def inputs(self, t: float, surfaces: Sequence[Tensor], previous: FaultInputs | None = None) -> FaultInputs:
        """The faults at ``t`` (s): the actuator faults from ``onset_time`` on, a stuck surface held where it was at
        the first period from then (``surfaces``: the current positions (rad) of the left and right elevons and the
        rudder, as columns [B] or a tensor [B, 3]; ``previous``: the inputs of the period before, which hold the
        stuck positions once taken), the moment disturbance at ``t``."""
        one, zero, not_stuck, nowhere, no_moment = self._healthy
        on = t >= self.cfg.onset_time
        effectiveness, bias = (self._effectiveness, self._bias) if on else (one, zero)
        stuck, position = not_stuck, nowhere
        if previous is not None and previous.stuck is not not_stuck:  # stuck at an earlier period: held there
            stuck, position = previous.stuck, previous.stuck_position
        elif on and self.stuck_index is not None:
            i = self.stuck_index
            at = columns(surfaces)[i]
            if self.cfg.stuck_at_deg is not None:
                at = torch.full_like(at, math.radians(self.cfg.stuck_at_deg))
            stuck, position = not_stuck.clone(), nowhere.clone()
            stuck[:, i] = self.mask
            position[:, i] = at
        moment = self.disturbance(t)
        return FaultInputs(torch.full((), t, dtype=torch.float64, device=self.device), effectiveness, bias, stuck,
                           position, no_moment if moment is None else moment)

    def effective_surfaces(self, surfaces: Tensor, faults: FaultInputs) -> Tensor:
        """Deflections [B, 3] (left, right, rudder) the airframe feels: effectiveness x position + bias."""
        return surfaces * faults.effectiveness + faults.bias if self.has_surface_faults else surfaces

    def measure(self, x: VehicleState | Tensor, time: Tensor | float = 0.0) -> VehicleState | Tensor:
        """The controller's measurement of the state x (named, or [B, 12]; returned in the same form) at ``time`` (s,
        a float64 tensor [] such as :attr:`FaultInputs.time`): bias plus white noise, a draw of (seed, environment,
        time to the microsecond, channel)."""
        if not self.has_sensor_faults:
            return x
        xt = x if isinstance(x, Tensor) else stacked(x)
        time_us = (torch.as_tensor(time, dtype=torch.float64, device=xt.device) * 1e6).round().to(torch.int64)
        noise = normal(time_us, self.noise_channels, start=self.noise_start, dtype=xt.dtype)
        measured = xt + self.sensor_bias + self.noise_std * noise
        return measured if isinstance(x, Tensor) else named(VehicleState, measured)

    def disturbance(self, t: float) -> Tensor | None:
        """Body moments [B, 3] (N m) at time t, or None."""
        if not self.has_disturbance:
            return None
        c, t0, T = self.cfg, self.cfg.moment_start, self.cfg.moment_length
        if c.moment_shape == "gust":
            w = 0.5 * (1.0 - math.cos(2 * math.pi * (t - t0) / T)) if t0 <= t <= t0 + T else 0.0
        else:
            w = math.sin(2 * math.pi * (t - t0) / T) if t >= t0 else 0.0
        return self.moment * w
