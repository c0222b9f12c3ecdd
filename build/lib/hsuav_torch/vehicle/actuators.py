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
from ..fast_path import columns
from .dynamics import mix_elevons, unmix_elevons
from .presets import VehicleParams

__all__ = ["ActuatorParams", "Actuators", "surfaces_beyond"]


def surfaces_beyond(uc: Tensor | Sequence[Tensor], limit: float, tol: float = 0.0) -> Tensor:
    """Bool [B, 3]: physical surfaces (left, right elevon, rudder) that commands [de, da, dr, ...] [B, >= 3] (or their
    columns) put beyond ``limit`` + ``tol`` (rad)."""
    uc = columns(uc)
    d_left, d_right = mix_elevons(uc[0], uc[1])
    return torch.stack((d_left, d_right, uc[2]), dim=-1).abs() > limit + tol


@dataclass(frozen=True)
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
    xa : Tensor [B, 5] = [delta_left, delta_right, delta_rudder (rad), phi, phi_dot (1/s)]

    Inputs
    ------
    uc : Tensor [B, 4] = [delta_e_cmd, delta_a_cmd, delta_r_cmd (rad), phi_cmd]

    Output
    ------
    u : Tensor [B, 4] = [delta_e, delta_a, delta_r, phi], the plant's input (see WingedCone).
    The throttle obeys phi'' = omega^2 (phi_cmd - phi) - 2 zeta omega phi' with the command clipped to
    [throttle_min, throttle_max] (VehicleParams); the output phi is clipped to the same range.
    """

    n_state = 5

    def __init__(self, params: ActuatorParams, vehicle: VehicleParams) -> None:
        self.params, self.vehicle = params, vehicle
        self.max_deflection = math.radians(params.max_deflection_deg)
        self.max_rate = math.radians(params.max_rate_deg_s)

    def state_from_output(self, u: Tensor) -> Tensor:
        """Steady actuator state [B, 5] that outputs ``u`` [B, 4] (e.g. a trim)."""
        d_left, d_right = mix_elevons(u[:, 0], u[:, 1])
        return torch.stack((d_left, d_right, u[:, 2], u[:, 3], torch.zeros_like(u[:, 3])), dim=-1)

    def output(self, xa: Tensor) -> Tensor:
        """Plant input [B, 4] from the actuator state [B, 5]."""
        return torch.stack(self.output_columns(xa), dim=-1)

    def output_columns(self, xa: Tensor | Sequence[Tensor]) -> tuple[Tensor, ...]:
        """:meth:`output` as its 4 columns [B]; ``xa`` as a tensor [B, 5] or its columns."""
        xa = columns(xa)
        de, da = unmix_elevons(xa[0], xa[1])
        return de, da, xa[2], xa[3].clamp(self.vehicle.throttle_min, self.vehicle.throttle_max)

    def derivatives(self, xa: Tensor, uc: Tensor) -> Tensor:
        """d xa/dt [B, 5] for commands ``uc`` [B, 4] held over the step."""
        return torch.stack(self.derivative_columns(xa, uc), dim=-1)

    def derivative_columns(self, xa: Tensor | Sequence[Tensor], uc: Tensor | Sequence[Tensor]) -> tuple[Tensor, ...]:
        """:meth:`derivatives` as its 5 columns [B]; xa [B, 5] and uc [B, 4] as tensors or as their columns."""
        xa, uc = columns(xa), columns(uc)
        dmax, tau, rmax = self.max_deflection, self.params.tau, self.max_rate
        cmd = (*mix_elevons(uc[0], uc[1]), uc[2])
        rates = tuple(((c.clamp(-dmax, dmax) - d) / tau).clamp(-rmax, rmax) for c, d in zip(cmd, xa[:3]))
        v = self.vehicle
        phi_cmd = uc[3].clamp(v.throttle_min, v.throttle_max)
        w = v.engine_omega
        phi_ddot = w * w * (phi_cmd - xa[3]) - 2.0 * v.engine_zeta * w * xa[4]
        return (*rates, xa[4], phi_ddot)

    def saturated(self, uc: Tensor, tol: float = 1e-9) -> Tensor:
        """Bool [B, 3]: surface commands ``uc`` [B, >= 3] beyond the position limit (left, right elevon, rudder)."""
        return surfaces_beyond(uc, self.max_deflection, tol)
