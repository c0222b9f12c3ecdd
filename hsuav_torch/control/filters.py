"""Linear filters advanced exactly (zero-order hold) at the controller rate.

A filter's signal is a tensor [B, n] or the tuple of its n columns [B] (:func:`hsuav_torch.columns.columns`);
the state then has the same form, and each column is filtered on its own (the filters are diagonal). The
controller passes columns, so that a compiled period keeps every filter state as [B] vectors.

Time constants and frequencies are numbers (every environment) or tensors [B] (one per environment, e.g. the
points of a parameter grid); as tensors a compiled period reads them as inputs, so a new value needs no new graph.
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


class FirstOrderFilter:
    """tau x_dot + x = u, the dynamic-surface filter; x [B, n] (or its columns); tau (s): a number or a tensor [B].

    ``output(u)`` gives (x, x_dot) at the current instant for input u; ``advance(u, dt)`` moves x over
    dt with u held (exact: x += (1 - e^(-dt/tau)) (u - x)). ``x`` starts at the first input
    (x_d(0) = x_bar_d(0)), as the paper's eqs. 11 and 18.
    """

    def __init__(self, tau: Parameter) -> None:
        self.tau = tau if isinstance(tau, Tensor) else float(tau)
        self.x: Tensor | tuple[Tensor, ...] | None = None
        self._gain: tuple[float, Tensor] | None = None

    def output(self, u: State) -> tuple[State, State]:
        if self.x is None:
            self.x = map_columns(torch.clone, u)
        return self.x, map_columns(lambda u, x: (u - x) / _per_env(self.tau, x), u, self.x)

    def advance(self, u: State, dt: float) -> None:
        like = u if isinstance(u, Tensor) else u[0]
        if self._gain is None or self._gain[0] != dt:  # 1 - e^(-dt/tau), [B] or [], in float64, once per dt
            tau = torch.as_tensor(self.tau, dtype=torch.float64, device=like.device)
            self._gain = (dt, (-torch.expm1(-dt / tau)).to(like.dtype))
        gain = self._gain[1]
        self.x = map_columns(lambda x, u: x + _per_env(gain, x) * (u - x), self.x, u)


class SecondOrderPrefilter:
    """Command prefilter x_r'' = omega^2 (c - x_r) - 2 zeta omega x_r', per channel; smooth references.

    State (x_r, v_r) [B, n] each (or their columns); omega (rad/s) and zeta: numbers or tensors [B].
    ``advance(c, dt)`` is the exact ZOH discretisation (matrix exponential per environment, computed in float64 at
    the first advance by ``dt`` and kept). The reference and its derivative are known, so the controller never
    differentiates a command.
    """

    def __init__(self, omega: Parameter, zeta: Parameter) -> None:
        self.omega, self.zeta = omega, zeta
        self.x: Tensor | tuple[Tensor, ...] | None = None
        self.v: Tensor | tuple[Tensor, ...] | None = None
        self._discretised: tuple[float, tuple[tuple[Tensor, ...], ...]] | None = None

    def reset(self, x0: State) -> None:
        """Start at rest at ``x0`` [B, n] (or its columns)."""
        self.x, self.v = map_columns(torch.clone, x0), map_columns(torch.zeros_like, x0)

    def advance(self, c: State, dt: float) -> None:
        like = c if isinstance(c, Tensor) else c[0]
        m = self._discretisation(dt, like)
        x, v = self.x, self.v
        e = lambda i, j, t: _per_env(m[i][j], t)  # noqa: E731 - entry (i, j) of exp(A dt), broadcast to t
        self.x = map_columns(lambda x, v, c: e(0, 0, x) * x + e(0, 1, x) * v + e(0, 2, x) * c, x, v, c)
        self.v = map_columns(lambda x, v, c: e(1, 0, x) * x + e(1, 1, x) * v + e(1, 2, x) * c, x, v, c)

    def _discretisation(self, dt: float, like: Tensor) -> tuple[tuple[Tensor, ...], ...]:
        """The first two rows of exp(A dt) for the state (x_r, v_r) augmented with the held command, as entries [B]
        (or [1]) in ``like``'s dtype and device; computed once per dt."""
        if self._discretised is None or self._discretised[0] != dt:
            w = torch.as_tensor(self.omega, dtype=torch.float64).reshape(-1).cpu()
            z = torch.as_tensor(self.zeta, dtype=torch.float64).reshape(-1).cpu()
            w, z = torch.broadcast_tensors(w, z)
            a = torch.zeros(w.shape[0], 3, 3, dtype=torch.float64)
            a[:, 0, 1] = 1.0
            a[:, 1, 0], a[:, 1, 1], a[:, 1, 2] = -w * w, -2.0 * z * w, w * w
            m = torch.linalg.matrix_exp(a * dt).to(device=like.device, dtype=like.dtype)
            self._discretised = (dt, tuple(tuple(m[:, i, j].contiguous() for j in range(3)) for i in range(2)))
        return self._discretised[1]
