"""The actuated vehicle: rigid-body plant and actuators integrated together over one step."""

from __future__ import annotations

from typing import NamedTuple, Sequence

import torch
from torch import Tensor

from ..vehicle.actuators import ActuatorParams, Actuators
from ..vehicle.dynamics import WingedCone, unmix_elevons
from ..vehicle.state import ActuatorState, ControlInput, VehicleState, named
from .faults import FaultInputs, Faults
from ..integrators import get_integrator

__all__ = ["ActuatedPlant", "PlantState"]


class PlantState(NamedTuple):
    """The actuated plant's state: the vehicle's 12 and the actuators' 5 components, each [B]."""

    vehicle: VehicleState
    actuators: ActuatorState


class ActuatedPlant:
    """WingedCone plus actuators, integrated as one named state :class:`PlantState`.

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

    def initial_state(self, x: Tensor | VehicleState, u: Tensor | ControlInput) -> PlantState:
        """The joint state with the vehicle at ``x`` ([B, 12] or named) and the actuators at rest at ``u``."""
        return PlantState(named(VehicleState, x), self.actuators.state_from_output(named(ControlInput, u)))

    def split(self, s: PlantState) -> tuple[VehicleState, ControlInput]:
        """(vehicle state, the plant's input: the actuators' output) of the joint state."""
        return s.vehicle, self.actuators.output(s.actuators)

    def airframe_input(self, surfaces: Sequence[Tensor], throttle: Tensor, faults: FaultInputs | None = None
                       ) -> ControlInput:
        """The input the airframe feels with the physical surfaces at ``surfaces`` (left, right elevon, rudder;
        rad, each [B]) and the throttle at ``throttle``: with actuator faults (loss of effectiveness, bias, as
        ``faults`` has them at this step; None: none active), the effective deflections."""
        f = self.faults
        if f is not None and f.has_surface_faults and faults is not None:
            surfaces = f.effective_surfaces(torch.stack(tuple(surfaces), -1), faults).unbind(-1)
        return ControlInput(*unmix_elevons(surfaces[0], surfaces[1]), surfaces[2], throttle)

    def vehicle_derivatives(self, x: VehicleState, u: ControlInput, faults: FaultInputs | None = None
                            ) -> VehicleState:
        """dx/dt of the vehicle at the airframe input ``u``, with the moment disturbance of ``faults`` (N m) added to
        the body moments."""
        fm = self.vehicle.forces_moments(x, u)
        if faults is not None and self.faults is not None and self.faults.has_disturbance:
            d = faults.moment
            fm = {**fm, "l": fm["l"] + d[:, 0], "m": fm["m"] + d[:, 1], "n": fm["n"] + d[:, 2]}
        return self.vehicle.derivatives_from_forces(x, fm)

    def derivatives(self, s: PlantState, uc: ControlInput, faults: FaultInputs | None = None) -> PlantState:
        """ds/dt for actuator commands ``uc`` = [de, da, dr (rad), phi] held, with the faults ``faults`` (None: none
        active)."""
        xa = s.actuators
        u = self.actuators.output(xa)
        dxa = self.actuators.derivatives(xa, uc)
        f = self.faults
        if f is not None and f.has_surface_faults:
            u = self.airframe_input(xa[:3], u.throttle, faults)
        if f is not None and f.stuck_index is not None and faults is not None:
            dxa = ActuatorState(*torch.stack(dxa[:3], -1).masked_fill(faults.stuck, 0.0).unbind(-1), *dxa[3:])
        return PlantState(self.vehicle_derivatives(s.vehicle, u, faults), dxa)

    def hold_stuck(self, s: PlantState, faults: FaultInputs) -> PlantState:
        """The joint state with stuck surfaces at their stuck positions (``faults``); ``s`` itself without a stuck
        surface in the run."""
        if self.faults is None or self.faults.stuck_index is None:
            return s
        surfaces = (torch.where(faults.stuck[:, j], faults.stuck_position[:, j], s.actuators[j]) for j in range(3))
        return PlantState(s.vehicle, ActuatorState(*surfaces, *s.actuators[3:]))

    def advance(self, s: PlantState, uc: ControlInput, dt: float, faults: FaultInputs | None = None
                ) -> tuple[PlantState, Tensor]:
        """(joint state after ``dt`` (s) with commands ``uc`` and the faults ``faults`` held, bool [B] of environments
        whose state or input at the start was outside the fits' validity range). No side effects: what the fast path
        compiles."""
        outside = self.vehicle.outside_fit_range(s.vehicle, self.actuators.output(s.actuators))
        return self._integrate(_held_faults(self.derivatives), s, (uc, faults), dt), outside

    def step(self, s: PlantState, uc: ControlInput, dt: float, warn: bool = True, faults: FaultInputs | None = None
             ) -> PlantState:
        """Advance the joint state by ``dt`` (s) with commands ``uc`` held; counts fit-range exits."""
        s_next, outside = self.advance(s, uc, dt, faults)
        self.vehicle.count_exits(outside, warn)
        return s_next


def _held_faults(derivatives):
    """``derivatives(s, uc, faults)`` as the integrators' ``f(s, u)`` with u = (uc, faults): the faults enter the
    integrator as held inputs, as the commands do."""
    return lambda s, u: derivatives(s, *u)
