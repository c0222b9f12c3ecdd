"""Linear filters advanced exactly (zero-order hold) at the controller rate."""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["FirstOrderFilter", "SecondOrderPrefilter"]


class FirstOrderFilter:
    """tau x_dot + x = u, the dynamic-surface filter; x [B, n].

    ``output(u)`` gives (x, x_dot) at the current instant for input u; ``advance(u, dt)`` moves x over
    dt with u held (exact: x += (1 - e^(-dt/tau)) (u - x)). ``x`` starts at the first input
    (x_d(0) = x_bar_d(0)), as the paper's eqs. 11 and 18.
    """

    def __init__(self, tau: float) -> None:
        self.tau = float(tau)
        self.x: Tensor | None = None

    def output(self, u: Tensor) -> tuple[Tensor, Tensor]:
        if self.x is None:
            self.x = u.clone()
        return self.x, (u - self.x) / self.tau

    def advance(self, u: Tensor, dt: float) -> None:
        self.x = self.x + (1.0 - math.exp(-dt / self.tau)) * (u - self.x)


class SecondOrderPrefilter:
    """Command prefilter x_r'' = omega^2 (c - x_r) - 2 zeta omega x_r', per channel; smooth references.

    State (x_r, v_r) [B, n] each. ``advance(c, dt)`` is the exact ZOH discretisation (matrix exponential,
    computed once per dt). The reference and its derivative are known, so the controller never
    differentiates a command.
    """

    def __init__(self, omega: float, zeta: float) -> None:
        self.omega, self.zeta = float(omega), float(zeta)
        self.x: Tensor | None = None
        self.v: Tensor | None = None
        self._disc: dict[tuple[float, torch.dtype, torch.device], Tensor] = {}

    def reset(self, x0: Tensor) -> None:
        """Start at rest at ``x0`` [B, n]."""
        self.x, self.v = x0.clone(), torch.zeros_like(x0)

    def _matrices(self, dt: float, like: Tensor) -> Tensor:
        key = (dt, like.dtype, like.device)
        if key not in self._disc:
            w, z = self.omega, self.zeta
            a = torch.tensor([[0.0, 1.0, 0.0], [-w * w, -2 * z * w, w * w], [0.0, 0.0, 0.0]], dtype=torch.float64)
            self._disc[key] = torch.linalg.matrix_exp(a * dt).to(like)  # augmented with the held command
        return self._disc[key]

    def advance(self, c: Tensor, dt: float) -> None:
        m = self._matrices(dt, c)
        x, v = self.x, self.v
        self.x = m[0, 0] * x + m[0, 1] * v + m[0, 2] * c
        self.v = m[1, 0] * x + m[1, 1] * v + m[1, 2] * c
