"""Control-surface and throttle actuators: first-order lag with position and rate saturation.

The three surfaces are actuated physically (left elevon, right elevon, rudder), so each elevon
saturates on its own even though the controller commands symmetric/differential deflections.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import torch
from torch import Tensor

from ..errors import ConfigError
from .dynamics import mix_elevons, unmix_elevons
from .presets import VehicleParams
from .state import ActuatorState, ControlInput, in_form_of, named

__all__ = ["ActuatorParams", "Actuators", "surfaces_beyond"]


def surfaces_beyond(uc: Tensor | Sequence[Tensor], limit: float, tol: float = 0.0) -> Tensor:
    """Bool [B, 3]: physical surfaces (left, right elevon, rudder) that commands [de, da, dr, ...] [B, >= 3] (or the
    sequence of their columns [B], e.g. a ControlInput) put beyond ``limit`` + ``tol`` (rad)."""
    de, da, dr = (uc.unbind(-1) if isinstance(uc, Tensor) else uc)[:3]
    d_left, d_right = mix_elevons(de, da)
    return torch.stack((d_left, d_right, dr), dim=-1).abs() > limit + tol


@dataclass
class ActuatorParams:
    """Surface actuator data.

    Attributes
    ----------
    tau : s, first-order time constant. 0.018 s is the dominant pole of the servo
        1/(3e-5 s^2 + 0.02 s + 1) in S3's ``Servor_sys.m`` [C] (winged_cone_data.md s. 8).
    max_deflection_deg : deg, position limit: the +-20 deg span of the aerodynamic database
        (S1 p. 8; S3 Table 2.1).
    max_rate_deg_s : deg/s, rate limit: S3 codes 10 rad/s = 573 deg/s [C]; no HSV attitude paper
        gives one (winged_cone_data.md s. 8, s. 11).
    """

    tau: float = 0.018
    max_deflection_deg: float = 20.0
    max_rate_deg_s: float = 573.0

    def __post_init__(self) -> None:
        for name in ("tau", "max_deflection_deg", "max_rate_deg_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"actuator.{name}", v, "a positive finite number")


class Actuators:
    """Surfaces and throttle of the winged-cone, batched.

    State
    -----
    xa : ActuatorState, or Tensor [B, 5] = [delta_left, delta_right, delta_rudder (rad), phi, phi_dot (1/s)]

    Inputs
    ------
    uc : ControlInput of commands, or Tensor [B, 4] = [delta_e_cmd, delta_a_cmd, delta_r_cmd (rad), phi_cmd]

    Output
    ------
    u : ControlInput [delta_e, delta_a, delta_r, phi], the plant's input (see WingedCone); a tensor [B, 4] for a
    tensor state.
    The throttle obeys phi'' = omega^2 (phi_cmd - phi) - 2 zeta omega phi' with the command clipped to
    [throttle_min, throttle_max] (VehicleParams); the output phi is clipped to the same range.
    """

    n_state = 5

    def __init__(self, params: ActuatorParams, vehicle: VehicleParams) -> None:
        self.params, self.vehicle = params, vehicle
        self.max_deflection = math.radians(params.max_deflection_deg)
        self.max_rate = math.radians(params.max_rate_deg_s)

    def state_from_output(self, u: Tensor | ControlInput) -> Tensor | ActuatorState:
        """Steady actuator state that outputs ``u`` (e.g. a trim): an ActuatorState, or [B, 5] for u [B, 4]."""
        c = named(ControlInput, u)
        d_left, d_right = mix_elevons(c.delta_e, c.delta_a)
        return in_form_of(ActuatorState(d_left, d_right, c.delta_r, c.throttle, torch.zeros_like(c.throttle)), u)

    def output(self, xa: Tensor | ActuatorState) -> Tensor | ControlInput:
        """The plant's input from the actuator state: a ControlInput for an ActuatorState, a tensor [B, 4] for a
        tensor [B, 5]."""
        a = named(ActuatorState, xa)
        de, da = unmix_elevons(a.delta_left, a.delta_right)
        u = ControlInput(de, da, a.delta_rudder, a.throttle.clamp(self.vehicle.throttle_min, self.vehicle.throttle_max))
        return in_form_of(u, xa)

    def derivatives(self, xa: Tensor | ActuatorState, uc: Tensor | ControlInput) -> Tensor | ActuatorState:
        """d xa/dt for commands ``uc`` held over the step, in the form of ``xa`` (an ActuatorState of rates, or a
        tensor [B, 5])."""
        a, c = named(ActuatorState, xa), named(ControlInput, uc)
        dmax, tau, rmax = self.max_deflection, self.params.tau, self.max_rate
        cmd = (*mix_elevons(c.delta_e, c.delta_a), c.delta_r)
        rates = tuple(((u.clamp(-dmax, dmax) - d) / tau).clamp(-rmax, rmax) for u, d in zip(cmd, a[:3]))
        v = self.vehicle
        phi_cmd = c.throttle.clamp(v.throttle_min, v.throttle_max)
        w = v.engine_omega
        phi_ddot = w * w * (phi_cmd - a.throttle) - 2.0 * v.engine_zeta * w * a.throttle_rate
        d = ActuatorState(*rates, a.throttle_rate, phi_ddot)
        return in_form_of(d, xa)

    def saturated(self, uc: Tensor, tol: float = 1e-9) -> Tensor:
        """Bool [B, 3]: surface commands ``uc`` [B, >= 3] beyond the position limit (left, right elevon, rudder)."""
        return surfaces_beyond(uc, self.max_deflection, tol)
