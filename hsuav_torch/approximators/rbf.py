"""Gaussian RBF network with fixed centres and widths; output weights tuned by the sigma-modified law."""

from __future__ import annotations


import torch
from torch import Tensor

from .. import _checks
from ..errors import ConfigError
from .linear import LinearInWeights

__all__ = ["RBF", "grid_centres"]


def grid_centres(n_in: int, per_dim: int, span: float = 1.0) -> Tensor:
    """Centres [per_dim^n_in, n_in] on a uniform grid over [-span, span]^n_in (scaled input units)."""
    if not _checks.is_integer(per_dim, 1):
        raise ConfigError("approximator.centres_per_dim", per_dim, "an integer >= 1")
    axis = torch.linspace(-span, span, per_dim, dtype=torch.float64) if per_dim > 1 else torch.zeros(1, dtype=torch.float64)
    # itertools.product order (the last input varies fastest), without a Python tuple per centre
    return torch.stack(torch.meshgrid(*[axis] * n_in, indexing="ij"), -1).reshape(-1, n_in)


class RBF(LinearInWeights):
    """N(X) = W^T S(X), S_i = exp(-|X - c_i|^2 / w_i^2), W [B, n_c, n_out].

    Law (docs/controller.md#adaptive-laws): ``W_dot = Gamma_w (S z^T - sigma_w W)``; robust term ``v = z c0 / eta``.

    Parameters
    ----------
    centres_per_dim : int, grid points per input dimension over [-1, 1] (inputs are scaled to O(1)).
    width : float, Gaussian width w_i of every centre (scaled input units); the default 1.0 is the
        grid spacing of 3 centres per dimension, so neighbouring Gaussians overlap at exp(-1).
    Other parameters as :class:`Approximator`. Initial weights are zero.
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, centres_per_dim: int = 3, width: float = 1.0,
                 dtype: torch.dtype = torch.float64, device: torch.device | str | None = None, **kw) -> None:
        super().__init__(n_in, n_out, batch_size, dtype=dtype, device=device, **kw)
        if not _checks.is_real(width, lambda w: w > 0):
            raise ConfigError("approximator.width", width, "a positive finite number")
        c = grid_centres(n_in, centres_per_dim).to(device=device, dtype=dtype)
        self.register_buffer("centres", c)  # [n_c, n_in], shared
        self.register_buffer("widths", torch.full((c.shape[0],), float(width), dtype=dtype, device=device))
        self.register_buffer("W", torch.zeros(batch_size, c.shape[0], n_out, dtype=dtype, device=device))

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, centres_per_dim: int = 3, **hyper: object) -> int:
        return centres_per_dim**n_in * n_out  # W

    def basis(self, X: Tensor) -> Tensor:
        """S(X) [B, n_c] (the centres and widths are fixed)."""
        d2 = (X.unsqueeze(1) - self.centres).pow(2).sum(-1)
        return torch.exp(-d2 / self.widths.pow(2))
