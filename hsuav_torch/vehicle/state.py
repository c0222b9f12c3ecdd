"""Named states and inputs: each a NamedTuple of [B] tensors, one per component (a pytree).

The plant, the actuators and the controller compute with these: every component by its name (``x.alpha``, not
``x[6]``), every operation elementwise over the batch. A tensor [B, n] is formed only at a boundary (the public
methods that take and return tensors, the telemetry, an approximator's input): :func:`named` and :func:`stacked`
convert.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence, TypeVar

import torch
from torch import Tensor

__all__ = ["VehicleState", "ControlInput", "ActuatorState", "named", "stacked", "in_form_of", "STATE_NAMES",
           "INPUT_NAMES"]


class VehicleState(NamedTuple):
    """The winged-cone's 12 states, each [B]: altitude, north and east position (m), airspeed (m/s), flight-path angle,
    heading, angle of attack, sideslip, velocity bank (rad), body roll, pitch and yaw rates (rad/s). A derivative has
    the same fields (m/s, m/s^2, rad/s, rad/s^2)."""

    h: Tensor
    x_north: Tensor
    x_east: Tensor
    V: Tensor
    gamma: Tensor
    chi: Tensor
    alpha: Tensor
    beta: Tensor
    mu: Tensor
    p: Tensor
    q: Tensor
    r: Tensor


class ControlInput(NamedTuple):
    """The plant's inputs (or the actuators' commands), each [B]: symmetric and differential elevon, rudder (rad;
    left elevon = delta_e + delta_a, right = delta_e - delta_a, positive trailing edge up; rudder positive trailing
    edge left) and the fuel equivalence ratio (throttle, -)."""

    delta_e: Tensor
    delta_a: Tensor
    delta_r: Tensor
    throttle: Tensor


class ActuatorState(NamedTuple):
    """The actuators' states, each [B]: left elevon, right elevon, rudder deflections (rad), throttle (-) and its rate
    (1/s)."""

    delta_left: Tensor
    delta_right: Tensor
    delta_rudder: Tensor
    throttle: Tensor
    throttle_rate: Tensor


STATE_NAMES = VehicleState._fields
INPUT_NAMES = ControlInput._fields

N = TypeVar("N", VehicleState, ControlInput, ActuatorState)


def named(cls: type[N], value: Tensor | Sequence[Tensor]) -> N:
    """``value`` as a ``cls``: a tensor [B, n] is split into its columns (views), a sequence of n tensors [B] is named,
    a ``cls`` is returned as it is."""
    if isinstance(value, cls):
        return value
    return cls(*(value.unbind(-1) if isinstance(value, Tensor) else value))


def stacked(state: Sequence[Tensor]) -> Tensor:
    """The tensor [B, n] of a named state (its fields as the columns, in order)."""
    return torch.stack(tuple(state), -1)


def in_form_of(result: N, like: object) -> N | Tensor:
    """``result`` (a named state) stacked into a tensor [B, n] when ``like`` (the argument it was computed from) is a
    tensor, else as it is: the methods that take either form return the form they were given."""
    return stacked(result) if isinstance(like, Tensor) else result
