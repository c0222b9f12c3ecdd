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


def _leaves(state: object) -> list:
    return pytree.tree_leaves(state)


def _like(state: S, leaves: list) -> S:
    return pytree.tree_unflatten(leaves, pytree.tree_structure(state))


def rk4_step(f: Derivative, x: S, u: object, dt: float) -> S:
    """Classical fourth-order Runge-Kutta step. x: a state [B, n] (or named); u: the inputs, held; dt: s.
    Returns x(t + dt), with x's structure."""
    xl = _leaves(x)
    k1 = _leaves(f(x, u))
    k2 = _leaves(f(_like(x, torch._foreach_add(xl, k1, alpha=0.5 * dt)), u))
    k3 = _leaves(f(_like(x, torch._foreach_add(xl, k2, alpha=0.5 * dt)), u))
    k4 = _leaves(f(_like(x, torch._foreach_add(xl, k3, alpha=dt)), u))
    incr = torch._foreach_add(torch._foreach_add(k1, torch._foreach_add(k2, k3), alpha=2.0), k4)
    return _like(x, torch._foreach_add(xl, incr, alpha=dt / 6.0))  # x + dt/6 (k1 + 2 (k2 + k3) + k4)


def euler_step(f: Derivative, x: S, u: object, dt: float) -> S:
    """Explicit Euler step (for integrator ablations). x: a state [B, n] (or named); u: held; dt: s."""
    return _like(x, torch._foreach_add(_leaves(x), _leaves(f(x, u)), alpha=dt))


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
