"""Linear filters advanced exactly (zero-order hold) at the controller rate.

A filter's signal is a tensor [B, n] or the tuple of its n columns [B] (:func:`hsuav_torch.fast_path.columns`);
the state then has the same form, and each column is filtered on its own (the filters are diagonal). The
controller passes columns, so that a compiled period keeps every filter state as [B] vectors.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ..fast_path import State, map_columns

__all__ = ["FirstOrderFilter", "SecondOrderPrefilter"]


class FirstOrderFilter:
    """tau x_dot + x = u, the dynamic-surface filter; x [B, n] (or its columns).

    ``output(u)`` gives (x, x_dot) at the current instant for input u; ``advance(u, dt)`` moves x over
    dt with u held (exact: x += (1 - e^(-dt/tau)) (u - x)). ``x`` starts at the first input
    (x_d(0) = x_bar_d(0)), as the paper's eqs. 11 and 18.
    """

    def __init__(self, tau: float) -> None:
        self.tau = float(tau)
        self.x: Tensor | tuple[Tensor, ...] | None = None

    def output(self, u: State) -> tuple[State, State]:
        if self.x is None:
            self.x = map_columns(torch.clone, u)
        return self.x, map_columns(lambda u, x: (u - x) / self.tau, u, self.x)

    def advance(self, u: State, dt: float) -> None:
        gain = 1.0 - math.exp(-dt / self.tau)
        self.x = map_columns(lambda x, u: x + gain * (u - x), self.x, u)


class SecondOrderPrefilter:
    """Command prefilter x_r'' = omega^2 (c - x_r) - 2 zeta omega x_r', per channel; smooth references.

    State (x_r, v_r) [B, n] each (or their columns). ``advance(c, dt)`` is the exact ZOH discretisation (matrix
    exponential, computed once per dt, in float64). The reference and its derivative are known, so the controller
    never differentiates a command.
    """

    def __init__(self, omega: float, zeta: float) -> None:
        self.omega, self.zeta = float(omega), float(zeta)
        self.x: Tensor | tuple[Tensor, ...] | None = None
        self.v: Tensor | tuple[Tensor, ...] | None = None

    def reset(self, x0: State) -> None:
        """Start at rest at ``x0`` [B, n] (or its columns)."""
        self.x, self.v = map_columns(torch.clone, x0), map_columns(torch.zeros_like, x0)

    def advance(self, c: State, dt: float) -> None:
        m = _discretisation(self.omega, self.zeta, dt)
        x, v = self.x, self.v
        self.x = map_columns(lambda x, v, c: m[0][0] * x + m[0][1] * v + m[0][2] * c, x, v, c)
        self.v = map_columns(lambda x, v, c: m[1][0] * x + m[1][1] * v + m[1][2] * c, x, v, c)


_DISCRETISATIONS: dict[tuple[float, float, float], tuple[tuple[float, ...], ...]] = {}


@torch.compiler.assume_constant_result
def _discretisation(omega: float, zeta: float, dt: float) -> tuple[tuple[float, ...], ...]:
    """exp(A dt) for the prefilter state (x_r, v_r) augmented with the held command, as floats (float64 matrix
    exponential). Cached; ``torch.compile`` takes the result as a constant (its entries become literals)."""
    key = (omega, zeta, dt)
    if key not in _DISCRETISATIONS:
        w, z = omega, zeta
        a = torch.tensor([[0.0, 1.0, 0.0], [-w * w, -2 * z * w, w * w], [0.0, 0.0, 0.0]], dtype=torch.float64)
        _DISCRETISATIONS[key] = tuple(tuple(r) for r in torch.linalg.matrix_exp(a * dt).tolist())
    return _DISCRETISATIONS[key]
