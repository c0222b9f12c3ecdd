"""Fixed-step integrators with zero-order-hold inputs, for a whole batch at once.

Every block uses the callback contract ``f(x, u) -> dx/dt`` with ``u`` held constant over the step (python-control's
``updfcn`` habit), so the integrator is written once. A state is a tensor [B, n] or a named state (a NamedTuple of
[B] tensors, possibly nested: :mod:`hsuav_torch.vehicle.state`, :class:`~hsuav_torch.sim.plant.PlantState`); ``f``
returns a derivative of the same structure. The stage updates run over the state's leaves with ``torch._foreach_*``:
one call per update eagerly, elementwise ops a compiled period fuses.
"""

from __future__ import annotations

from typing import Callable, TypeVar

import torch
from torch.utils import _pytree as pytree

from .errors import ConfigError

__all__ = ["rk4_step", "euler_step", "INTEGRATORS", "get_integrator"]

S = TypeVar("S")
Derivative = Callable[[S, object], S]


def rk4_step(f: Derivative, x: S, u: object, dt: float) -> S:
    """Classical fourth-order Runge-Kutta step. x: a state [B, n] (or named); u: the inputs, held; dt: s.
    Returns x(t + dt), with x's structure."""
    xl, spec = pytree.tree_flatten(x)

    def stage(k: list, a: float) -> list:  # the leaves of f(x + a k, u)
        return pytree.tree_leaves(f(pytree.tree_unflatten(torch._foreach_add(xl, k, alpha=a), spec), u))

    k1 = pytree.tree_leaves(f(x, u))
    k2 = stage(k1, 0.5 * dt)
    k3 = stage(k2, 0.5 * dt)
    k4 = stage(k3, dt)
    incr = torch._foreach_add(torch._foreach_add(k1, torch._foreach_add(k2, k3), alpha=2.0), k4)
    return pytree.tree_unflatten(torch._foreach_add(xl, incr, alpha=dt / 6.0), spec)  # x + dt/6 (k1 + 2 (k2 + k3) + k4)


def euler_step(f: Derivative, x: S, u: object, dt: float) -> S:
    """Explicit Euler step (for integrator ablations). x: a state [B, n] (or named); u: held; dt: s."""
    xl, spec = pytree.tree_flatten(x)
    return pytree.tree_unflatten(torch._foreach_add(xl, pytree.tree_leaves(f(x, u)), alpha=dt), spec)


INTEGRATORS: dict[str, Callable[[Derivative, S, object, float], S]] = {
    "rk4": rk4_step,
    "euler": euler_step,
}


def get_integrator(name: str) -> Callable[[Derivative, S, object, float], S]:
    """The integrator registered as ``name`` ("rk4", "euler")."""
    try:
        return INTEGRATORS[name]
    except KeyError:
        raise ConfigError("sim.integrator", name, f"one of {sorted(INTEGRATORS)}") from None
