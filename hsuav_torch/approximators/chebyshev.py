"""Chebyshev polynomial functional-link network: a truncated tensor basis of Chebyshev polynomials, linear in W."""

from __future__ import annotations

import itertools

import torch
from torch import Tensor

from .. import _checks
from ..errors import ConfigError
from .linear import LinearInWeights

__all__ = ["Chebyshev", "total_degree_indices"]


def total_degree_indices(n_in: int, degree: int) -> Tensor:
    """Multi-indices m [n_b, n_in] (int64) with m_i >= 0 and sum_i m_i <= ``degree``, in lexicographic order: the
    truncated tensor basis (n_b = C(n_in + degree, n_in) terms)."""
    if not _checks.is_integer(degree, 0):
        raise ConfigError("approximator.degree", degree, "an integer >= 0")
    rows = [m for m in itertools.product(range(degree + 1), repeat=n_in) if sum(m) <= degree]
    return torch.tensor(rows, dtype=torch.int64).reshape(len(rows), n_in)


class Chebyshev(LinearInWeights):
    """N(X) = W^T S(X), S_m(X) = prod_i T_{m_i}(clip(X_i, -1, 1)), W [B, n_b, n_out].

    Description
    -----------
    A functional-link network (Pao's flat net with a Chebyshev expansion of each input): the Chebyshev
    polynomials of the first kind, T_0 = 1, T_1 = x, T_{n+1} = 2 x T_n - T_{n-1}, of each scaled input, and their
    products of total degree <= ``degree`` (a truncated tensor basis: 20 terms for 3 inputs at degree 3, 35 for
    4). Sources: Patra & Kot, "Nonlinear dynamic system identification using Chebyshev functional link artificial
    neural networks", IEEE Trans. SMC-B 32(4), 2002 (the network); Nguyen, Burken & Ishihara, "Least-squares
    adaptive control using Chebyshev orthogonal polynomials" (AIAA, NASA Ames), for Chebyshev bases in adaptive
    flight control. Being linear in W, the law and robust term are the RBF's (Lyapunov function
    |z|^2 / 2 + tr(W~^T Gamma^-1 W~) / 2, as :class:`~hsuav_torch.approximators.rbf.RBF`)::

        W_dot = Gamma_w (S z^T - sigma_w W)          (e-modification: sigma_w |z|)
        v     = z c0 / eta

    Conventions
    -----------
    The controller's inputs are scaled to O(1) about the trim; each is clipped to [-1, 1], the polynomials'
    interval, so that the regressor stays bounded (|S_m| <= 1) wherever the flight goes: outside the box the
    basis is that of the nearest face. Departures: the sources train the weights by gradient or least squares on
    an identification error; here the tracking error z drives them, as every approximator of this package.

    Parameters
    ----------
    degree : int >= 0, highest total degree of the tensor basis (0: one constant term, the adaptive bias).
    Others as :class:`Approximator`. Initial weights are zero.
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, degree: int = 3, dtype: torch.dtype = torch.float64,
                 device: torch.device | str | None = None, **kw) -> None:
        super().__init__(n_in, n_out, batch_size, dtype=dtype, device=device, **kw)
        m = total_degree_indices(n_in, degree)
        self.degree = int(degree)
        self.register_buffer("indices", m.to(self.device))  # [n_b, n_in]
        self.register_buffer("W", torch.zeros(batch_size, m.shape[0], n_out, dtype=dtype, device=self.device))

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, degree: int = 3, **hyper: object) -> int:
        return len(total_degree_indices(n_in, degree)) * n_out  # W

    def basis(self, X: Tensor) -> Tensor:
        """S(X) [B, n_b]: the products of the inputs' Chebyshev polynomials."""
        x = X.clamp(-1.0, 1.0)
        T = [torch.ones_like(x), x]
        for _ in range(2, self.degree + 1):
            T.append(2.0 * x * T[-1] - T[-2])
        T = torch.stack(T[:self.degree + 1], -1)  # [B, n_in, degree + 1]
        per_input = T[:, torch.arange(self.n_in, device=X.device), self.indices]  # [B, n_b, n_in]
        return per_input.prod(-1)
