"""Fixed-step integrators with zero-order-hold inputs, for a whole batch at once.

Every block uses the callback contract ``f(x, u) -> dx/dt`` with ``u`` held constant over the step (python-control's
``updfcn`` habit), so the integrator is written once. A state is a tensor [B, n] or a named state (a NamedTuple of
[B] tensors, possibly nested: :mod:`hsuav_torch.vehicle.state`, :class:`~hsuav_torch.sim.plant.PlantState`); ``f``
returns a derivative of the same structure. The updates run over the state's leaves at once: ``torch._foreach_*``
(Euler), or the leaves stacked into one tensor (RK4).
"""

from __future__ import annotations

from typing import Callable, TypeVar

import torch
from torch import Tensor
from torch.utils import _pytree as pytree

from ._lowering import pick, repeat
from .errors import ConfigError

__all__ = ["rk4_step", "euler_step", "INTEGRATORS", "get_integrator"]

S = TypeVar("S")
Derivative = Callable[[S, object], S]


def rk4_step(f: Derivative, x: S, u: object, dt: float) -> S:
    """Classical fourth-order Runge-Kutta step. x: a state [B, n] (or named: leaves of one shape); u: the inputs,
    held; dt: s. Returns x(t + dt) = x + dt/6 (k1 + 2 k2 + 2 k3 + k4), with x's structure.

    Written as a loop over the four stages on the state's leaves stacked [n_leaves, ...] (:func:`repeat`): a
    compiled period then holds one derivative evaluation instead of four."""
    xl, spec = pytree.tree_flatten(x)
    if len({(t.shape, t.dtype) for t in xl}) != 1:
        raise ValueError(f"rk4_step: the state's leaves must share one shape and dtype, got "
                         f"{sorted({(tuple(t.shape), str(t.dtype)) for t in xl})}")
    x0 = torch.stack(xl)

    def stage(i, carry: tuple[Tensor, Tensor], u: object) -> tuple[Tensor, Tensor]:
        """k_i = f(x_i, u) from (x_i, the weighted sum of k_1 .. k_(i-1)); returns (x_(i+1), the sum with k_i)."""
        xi, incr = carry
        k = torch.stack(pytree.tree_leaves(f(pytree.tree_unflatten(list(xi.unbind(0)), spec), u)))
        return x0 + pick(i, _RK4_NEXT) * dt * k, incr + pick(i, _RK4_WEIGHT) * k

    _, incr = repeat(stage, (x0, torch.zeros_like(x0)), 4, u)
    return pytree.tree_unflatten(list((x0 + (dt / 6.0) * incr).unbind(0)), spec)


# The classical RK4 tableau: stage i + 1 is evaluated at x + _RK4_NEXT[i] dt k_i; k_i weighs _RK4_WEIGHT[i] / 6.
_RK4_NEXT = (0.5, 0.5, 1.0, 0.0)
_RK4_WEIGHT = (1.0, 2.0, 2.0, 1.0)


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
