"""Fuzzy logic system: Gaussian memberships, product inference, normalised fuzzy basis functions, linear in W."""

from __future__ import annotations

import torch
from torch import Tensor

from .. import _checks
from ..errors import ConfigError
from .linear import LinearInWeights
from .rbf import grid_centres

__all__ = ["Fuzzy"]


class Fuzzy(LinearInWeights):
    """N(X) = W^T xi(X), xi_l = prod_i mu_il(X_i) / sum_l' prod_i mu_il'(X_i), W [B, n_r, n_out].

    Description
    -----------
    A Takagi-Sugeno fuzzy system of zero order (singleton consequents W_l, centre-average defuzzification):
    ``centres_per_dim`` Gaussian fuzzy sets mu(x) = exp(-(x - c)^2 / w^2) per input, evenly spaced over
    [-1, 1], one rule per combination (n_r = centres_per_dim^n_in rules), product inference and the normalised
    fuzzy basis functions xi_l of Wang & Mendel, "Fuzzy basis functions, universal approximation, and orthogonal
    least-squares learning", IEEE Trans. Neural Networks 3(5), 1992; the adaptive law of Wang, "Stable adaptive
    fuzzy control of nonlinear systems", IEEE Trans. Fuzzy Systems 1(2), 1993 (the consequents' law from the
    Lyapunov function |z|^2 / 2 + tr(W~^T Gamma^-1 W~) / 2), with the package's sigma-modification in place of
    Wang's projection::

        W_dot = Gamma_w (xi z^T - sigma_w W)          (e-modification: sigma_w |z|)
        v     = z c0 / eta

    Conventions
    -----------
    With Gaussian sets the product of the memberships of rule l is exp(-|X - c_l|^2 / w^2), the RBF's basis
    function at centre c_l, so xi is the RBF regressor normalised to sum 1 (a partition of unity: every xi_l in
    [0, 1] and sum_l xi_l = 1, so |xi| <= 1). It is computed as a softmax of -|X - c_l|^2 / w^2, which stays
    defined far from every centre, where each product underflows to zero. Departures: sigma-modification instead
    of projection; the premise sets are fixed (only the consequents adapt).

    Parameters
    ----------
    centres_per_dim : int, fuzzy sets per input (their centres on a grid over [-1, 1]).
    width : float > 0, the Gaussian sets' width w (scaled input units).
    Others as :class:`Approximator`. Initial consequents are zero.
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, centres_per_dim: int = 3, width: float = 1.0,
                 dtype: torch.dtype = torch.float64, device: torch.device | str | None = None, **kw) -> None:
        super().__init__(n_in, n_out, batch_size, dtype=dtype, device=device, **kw)
        if not _checks.is_real(width, lambda w: w > 0):
            raise ConfigError("approximator.width", width, "a positive finite number")
        c = grid_centres(n_in, centres_per_dim).to(device=self.device, dtype=dtype)
        self.width = float(width)
        self.register_buffer("centres", c)  # [n_r, n_in], the rules' premise centres, shared
        self.register_buffer("W", torch.zeros(batch_size, c.shape[0], n_out, dtype=dtype, device=self.device))

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, centres_per_dim: int = 3, **hyper: object) -> int:
        return centres_per_dim**n_in * n_out  # W

    def basis(self, X: Tensor) -> Tensor:
        """The normalised fuzzy basis functions xi(X) [B, n_r] (each row sums to 1)."""
        d2 = (X.unsqueeze(1) - self.centres).pow(2).sum(-1)
        return torch.softmax(-d2 / self.width**2, dim=-1)
