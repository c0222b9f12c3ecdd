"""Approximators linear in their output weights over a fixed regressor: N = W^T S(X), one law and robust term."""

from __future__ import annotations

import torch
from torch import Tensor

from .base import Approximator

__all__ = ["LinearInWeights"]


class LinearInWeights(Approximator):
    """N(X) = W^T S(X) with a fixed regressor S(X) [B, n_b] (:meth:`basis`) and output weights W [B, n_b, n_out].

    Law (docs/controller.md#adaptive-laws): ``W_dot = Gamma_w (S z^T - sigma_w W)`` (e-modification: ``sigma_w
    |z|``), from the Lyapunov function |z|^2 / 2 + tr(W~^T Gamma^-1 W~) / 2; robust term ``v = z c0 / eta``. A
    subclass defines :meth:`basis` and registers the buffer ``W`` [B, n_b, n_out] (zero at the start). The RBF
    network, the fuzzy logic system and the Chebyshev network are such approximators. Parameters as
    :class:`Approximator`.
    """

    def basis(self, X: Tensor) -> Tensor:  # pragma: no cover - abstract
        """S(X) [B, n_b] for inputs X [B, n_in]."""
        raise NotImplementedError

    def _gains(self) -> dict[str, Tensor]:
        return {"W": self.gamma_w}

    def output(self, weights: dict[str, Tensor], X: Tensor) -> Tensor:
        return torch.einsum("bc,bco->bo", self.basis(X), weights["W"])

    def law(self, weights: dict[str, Tensor], X: Tensor, z: Tensor, dt: float, active: Tensor | None = None
            ) -> dict[str, Tensor]:
        W, S = weights["W"], self.basis(X)
        k = self._rate_scale(S, dt, self.gamma_w, active)
        return {"W": W + k * (S.unsqueeze(-1) * z.unsqueeze(1) - self._leak(z, self.sigma_w) * W)}

    def robust(self, weights: dict[str, Tensor], X: Tensor, z: Tensor) -> Tensor:
        if not self.use_robust:
            return torch.zeros_like(z)
        return z * self._robust_gain()
