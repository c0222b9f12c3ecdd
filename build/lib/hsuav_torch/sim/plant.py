"""The actuated vehicle: rigid-body plant and actuators integrated together over one step."""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from ..fast_path import columns, compiling_columns
from ..vehicle.actuators import ActuatorParams, Actuators
from ..vehicle.dynamics import WingedCone, unmix_elevons
from .faults import Faults
from .integrators import get_integrator

__all__ = ["ActuatedPlant"]


class ActuatedPlant:
    """WingedCone plus actuators, integrated as one state ``s`` [B, 17] = [x (12), xa (5)].

    Parameters
    ----------
    vehicle : WingedCone, the "true" plant (carries the per-environment uncertainty)
    actuator : ActuatorParams
    integrator : str, ``"rk4"`` (default) or ``"euler"``; inputs are held over a step (ZOH)
    faults : Faults or None; the airframe then feels the faulty surfaces, and stuck surfaces stop moving
    """

    def __init__(self, vehicle: WingedCone, actuator: ActuatorParams | None = None,
                 integrator: str = "rk4", faults: Faults | None = None) -> None:
        self.vehicle = vehicle
        self.faults = faults
        self.actuators = Actuators(actuator or ActuatorParams(), vehicle.vehicle)
        self._integrate = get_integrator(integrator)
        self.n_state = vehicle.n_state + Actuators.n_state

    def initial_state(self, x: Tensor, u: Tensor) -> Tensor:
        """Joint state [B, 17] with the actuators at rest at ``u`` [B, 4]; x: [B, 12]."""
        return torch.cat((x, self.actuators.state_from_output(u)), dim=-1)

    def split(self, s: Tensor) -> tuple[Tensor, Tensor]:
        """(x [B, 12], plant input u [B, 4]) from the joint state [B, 17]."""
        return s[:, :12], self.actuators.output(s[:, 12:])

    def derivatives(self, s: Tensor, uc: Tensor) -> Tensor:
        """ds/dt [B, 17] for actuator commands ``uc`` [B, 4] = [de, da, dr (rad), phi] held."""
        return torch.stack(self.derivative_columns(s, uc), dim=-1)

    def derivative_columns(self, s: Tensor | Sequence[Tensor], uc: Tensor | Sequence[Tensor]) -> tuple[Tensor, ...]:
        """:meth:`derivatives` as its 17 columns [B]; s [B, 17] and uc [B, 4] as tensors or as their columns."""
        s = columns(s)
        x, xa = s[:12], s[12:]
        u = self.actuators.output_columns(xa)
        dxa = self.actuators.derivative_columns(xa, uc)
        f = self.faults
        if f is not None and f.any:
            surf = f.effective_surfaces(torch.stack(xa[:3], -1)).unbind(-1)
            u = (*unmix_elevons(surf[0], surf[1]), surf[2], u[3])
            if f.stuck_index is not None:
                dxa = (*torch.stack(dxa[:3], -1).masked_fill(f.stuck, 0.0).unbind(-1), *dxa[3:])
        return (*self.vehicle.derivative_columns(x, u), *dxa)

    def hold_stuck(self, s: Tensor) -> Tensor:
        """The joint state with stuck surfaces at their stuck positions (after ``Faults.update``)."""
        f = self.faults
        if f is None or f.stuck_index is None or not bool(f.stuck.any()):
            return s
        return torch.cat((s[:, :12], torch.where(f.stuck, f.stuck_position, s[:, 12:15]), s[:, 15:]), -1)

    def advance(self, s: Tensor, uc: Tensor, dt: float) -> tuple[Tensor, Tensor]:
        """(joint state after ``dt`` (s) with commands ``uc`` held, bool [B] of environments whose state or input
        at the start was outside the fits' validity range). No side effects: what the fast path compiles.

        Compiled at ``SMALL_BATCH`` environments or more (:func:`~hsuav_torch.fast_path.compiling_columns`) the
        integrator runs over the 17 state columns [B], so that the stages never stack the state: each stage is
        then elementwise over B, with no [B, 17] buffer read back with stride 17."""
        cols = s.unbind(-1)
        outside = self.vehicle.outside_fit_range(cols[:12], self.actuators.output_columns(cols[12:]))
        if compiling_columns(s.shape[0]):
            return torch.stack(self._integrate(self.derivative_columns, cols, uc.unbind(-1), dt), dim=-1), outside
        return self._integrate(self.derivatives, s, uc, dt), outside

    def step(self, s: Tensor, uc: Tensor, dt: float, warn: bool = True) -> Tensor:
        """Advance the joint state by ``dt`` (s) with commands ``uc`` held; counts fit-range exits."""
        s_next, outside = self.advance(s, uc, dt)
        self.vehicle.count_exits(outside, warn)
        return s_next
