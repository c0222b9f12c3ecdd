"""Fixed-step integrators with zero-order-hold inputs, for a whole batch at once.

Every block uses the callback contract ``f(x, u) -> dx/dt`` with ``x`` [B, n] and ``u`` held
constant over the step (python-control's ``updfcn`` habit), so the integrator is written once.
"""

from __future__ import annotations

from typing import Callable

from torch import Tensor

from ..errors import ConfigError

__all__ = ["rk4_step", "euler_step", "INTEGRATORS", "get_integrator"]

Derivative = Callable[[Tensor, Tensor], Tensor]


def rk4_step(f: Derivative, x: Tensor, u: Tensor, dt: float) -> Tensor:
    """Classical fourth-order Runge-Kutta step. x: [B, n]; u: [B, m] held; dt: s. Returns x(t + dt)."""
    k1 = f(x, u)
    k2 = f(x + (0.5 * dt) * k1, u)
    k3 = f(x + (0.5 * dt) * k2, u)
    k4 = f(x + dt * k3, u)
    return x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def euler_step(f: Derivative, x: Tensor, u: Tensor, dt: float) -> Tensor:
    """Explicit Euler step (for integrator ablations). x: [B, n]; u: [B, m] held; dt: s."""
    return x + dt * f(x, u)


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
