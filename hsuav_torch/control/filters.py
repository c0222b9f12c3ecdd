"""Linear filters advanced exactly (zero-order hold) at the controller rate, as pure functions of their state.

A filter object holds its parameters and their discretisation for one period ``dt``; its state is passed in and
returned (the controller carries it in :class:`~hsuav_torch.control.dsc.ControllerState`). A signal is a tensor
[B, n] or the tuple of its n columns [B] (:func:`hsuav_torch.columns.columns`); the state then has the same form,
and each column is filtered on its own (the filters are diagonal). The controller passes columns, so that a
compiled period keeps every filter state as [B] vectors.

Time constants and frequencies are numbers (every environment) or tensors [B] (one per environment, e.g. the
points of a parameter grid); as tensors a compiled period reads them (and their discretisation) as inputs, so a
new value needs no new graph.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .._checks import Parameter
from ..columns import State, map_columns

__all__ = ["FirstOrderFilter", "SecondOrderPrefilter"]


def _per_env(p: Parameter, like: Tensor) -> Parameter:
    """A parameter [B] (or a number) shaped to broadcast against ``like`` ([B] or [B, n])."""
    return p.view(-1, *([1] * (like.dim() - 1))) if isinstance(p, Tensor) else p


def _float64(p: Parameter) -> Tensor:
    """``p`` as a float64 tensor ([B] or []), on its device: a discretisation is computed in float64."""
    return p.to(torch.float64) if isinstance(p, Tensor) else torch.tensor(float(p), dtype=torch.float64)


class FirstOrderFilter:
    """tau x_dot + x = u, the dynamic-surface filter, over periods of ``dt`` (s); tau (s): a number or a tensor [B].

    ``rate(x, u)`` is x_dot at the state x for input u; ``step(x, u)`` is the state after ``dt`` with u held (exact:
    x + (1 - e^(-dt/tau)) (u - x), the gain computed in float64 and kept in the dtype of tau, float64 for a
    number). The controller starts x at the first input (x_d(0) = x_bar_d(0)), as the paper's eqs. 11 and 18.
    """

    def __init__(self, tau: Parameter, dt: float) -> None:
        self.tau, self.dt = tau, float(dt)
        dtype = tau.dtype if isinstance(tau, Tensor) else torch.float64
        self.gain = (-torch.expm1(-self.dt / _float64(tau))).to(dtype)  # [B] or []

    def rate(self, x: State, u: State) -> State:
        """x_dot = (u - x) / tau, in the form of x."""
        return map_columns(lambda u, x: (u - x) / _per_env(self.tau, x), u, x)

    def step(self, x: State, u: State) -> State:
        """The state after one period ``dt`` with ``u`` held, in the form of x."""
        return map_columns(lambda x, u: x + _per_env(self.gain, x) * (u - x), x, u)


class SecondOrderPrefilter:
    """Command prefilter x_r'' = omega^2 (c - x_r) - 2 zeta omega x_r', per channel, over periods of ``dt`` (s);
    smooth references. omega (rad/s) and zeta: numbers or tensors [B].

    State (x_r, v_r) [B, n] each (or their columns). ``step(x, v, c)`` is the exact ZOH discretisation: the first two
    rows of exp(A dt) for the state augmented with the held command, computed in float64 per environment when the
    filter is made, kept as entries [B] (or [1]) in the dtype of omega (float64 for a number). The reference and its
    derivative are known, so the controller never differentiates a command.
    """

    def __init__(self, omega: Parameter, zeta: Parameter, dt: float) -> None:
        self.omega, self.zeta, self.dt = omega, zeta, float(dt)
        like = omega if isinstance(omega, Tensor) else torch.zeros((), dtype=torch.float64)
        w, z = torch.broadcast_tensors(_float64(omega).reshape(-1).cpu(), _float64(zeta).reshape(-1).cpu())
        a = torch.zeros(w.shape[0], 3, 3, dtype=torch.float64)
        a[:, 0, 1] = 1.0
        a[:, 1, 0], a[:, 1, 1], a[:, 1, 2] = -w * w, -2.0 * z * w, w * w
        m = torch.linalg.matrix_exp(a * self.dt).to(device=like.device, dtype=like.dtype)
        self.entries = tuple(tuple(m[:, i, j].contiguous() for j in range(3)) for i in range(2))

    def step(self, x: State, v: State, c: State) -> tuple[State, State]:
        """(x_r, v_r) after one period with the command ``c`` held, in the form of x."""
        e = lambda i, j, t: _per_env(self.entries[i][j], t)  # noqa: E731 - entry (i, j) of exp(A dt), broadcast
        return (map_columns(lambda x, v, c: e(0, 0, x) * x + e(0, 1, x) * v + e(0, 2, x) * c, x, v, c),
                map_columns(lambda x, v, c: e(1, 0, x) * x + e(1, 1, x) * v + e(1, 2, x) * c, x, v, c))
