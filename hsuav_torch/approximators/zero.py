"""No approximator: N = 0, no adaptation, no robust term (the nominal dynamic surface controller)."""

from __future__ import annotations

import torch
from torch import Tensor

from .base import Approximator

__all__ = ["Zero"]


class Zero(Approximator):
    """N(X) = 0: the baseline every ablation is compared with. ``robust`` is zero as well."""

    def __init__(self, n_in: int, n_out: int, batch_size: int, dtype: torch.dtype = torch.float64,
                 device: torch.device | str | None = None, **kw) -> None:
        kw = {k: v for k, v in kw.items() if k in ("gamma_w", "sigma_w", "modification", "normalize", "eta", "c0", "robust")}
        super().__init__(n_in, n_out, batch_size, dtype=dtype, device=device, **kw)

    def output(self, weights: dict[str, Tensor], X: Tensor) -> Tensor:
        return X.new_zeros(X.shape[0], self.n_out)

    def law(self, weights: dict[str, Tensor], X: Tensor, z: Tensor, dt: float, active: Tensor | None = None
            ) -> dict[str, Tensor]:
        return {}  # nothing adapts

    def robust(self, weights: dict[str, Tensor], X: Tensor, z: Tensor) -> Tensor:
        return torch.zeros_like(z)
