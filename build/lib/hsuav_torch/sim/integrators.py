"""Fixed-step integrators with zero-order-hold inputs, for a whole batch at once.

Every block uses the callback contract ``f(x, u) -> dx/dt`` with ``x`` [B, n] and ``u`` held
constant over the step (python-control's ``updfcn`` habit), so the integrator is written once. A state
may also be a tuple of tensors (the columns [B] of a state, :func:`hsuav_torch.fast_path.columns`); the
update is then applied to each, and ``f`` returns a tuple of the same structure.
"""

from __future__ import annotations

from typing import Callable

from torch import Tensor

from ..errors import ConfigError
from ..fast_path import State, map_columns

__all__ = ["rk4_step", "euler_step", "INTEGRATORS", "get_integrator"]

Derivative = Callable[[State, State], State]


def rk4_step(f: Derivative, x: State, u: State, dt: float) -> State:
    """Classical fourth-order Runge-Kutta step. x: [B, n] (or its columns); u: [B, m] held; dt: s. Returns x(t + dt)."""
    k1 = f(x, u)
    k2 = f(map_columns(lambda x, k: x + (0.5 * dt) * k, x, k1), u)
    k3 = f(map_columns(lambda x, k: x + (0.5 * dt) * k, x, k2), u)
    k4 = f(map_columns(lambda x, k: x + dt * k, x, k3), u)
    return map_columns(lambda x, k1, k2, k3, k4: x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4), x, k1, k2, k3, k4)


def euler_step(f: Derivative, x: State, u: State, dt: float) -> State:
    """Explicit Euler step (for integrator ablations). x: [B, n] (or its columns); u: [B, m] held; dt: s."""
    return map_columns(lambda x, k: x + dt * k, x, f(x, u))


INTEGRATORS: dict[str, Callable[[Derivative, Tensor, Tensor, float], Tensor]] = {
    "rk4": rk4_step,
    "euler": euler_step,
}


def get_integrator(name: str) -> Callable[[Derivative, Tensor, Tensor, float], Tensor]:
    """The integrator registered as ``name`` ("rk4", "euler")."""
    try:
        return INTEGRATORS[name]
    except KeyError:
        raise ConfigError("sim.integrator", name, f"one of {sorted(INTEGRATORS)}") from None
