"""Adaptive bias: N = W^T 1, a constant per environment tuned by the same sigma-modified law - the baseline an
approximator must beat to show that it approximates a function of X and not only a constant."""

from __future__ import annotations

import torch
from torch import Tensor

from .base import Approximator

__all__ = ["AdaptiveBias"]


class AdaptiveBias(Approximator):
    """N(X) = W^T S with the constant regressor S = [1]: W [B, 1, n_out] does not depend on X.

    Law (docs/controller.md#adaptive-laws with S = 1): ``W_dot = Gamma_w (z - sigma_w W)`` (e-modification: ``sigma_w |z|``);
    robust term ``v = z c0 / eta``, as the RBF's. Parameters as :class:`Approximator`; initial weights are zero.
    An RBF network with one centre of infinite width is the same approximator.
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, dtype: torch.dtype = torch.float64,
                 device: torch.device | str | None = None, **kw) -> None:
        super().__init__(n_in, n_out, batch_size, dtype=dtype, device=device, **kw)
        self.register_buffer("W", torch.zeros(batch_size, 1, n_out, dtype=dtype, device=self.device))

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, **hyper: object) -> int:
        return n_out  # W

    def _gains(self) -> dict[str, Tensor]:
        return {"W": self.gamma_w}

    def output(self, weights: dict[str, Tensor], X: Tensor) -> Tensor:
        return weights["W"][:, 0, :].expand(X.shape[0], self.n_out)

    def law(self, weights: dict[str, Tensor], X: Tensor, z: Tensor, dt: float, active: Tensor | None = None
            ) -> dict[str, Tensor]:
        W, S = weights["W"], X.new_ones(X.shape[0], 1)
        k = self._rate_scale(S, dt, self.gamma_w, active)
        return {"W": W + k * (z.unsqueeze(1) - self._leak(z, self.sigma_w) * W)}

    def robust(self, weights: dict[str, Tensor], X: Tensor, z: Tensor) -> Tensor:
        if not self.use_robust:
            return torch.zeros_like(z)
        return z * self._robust_gain()
