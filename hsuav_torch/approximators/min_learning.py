"""Minimal learning parameter (MLP technique): one scalar estimate of |W*|^2 per step instead of the RBF's weights.

Named ``min_learning`` so that it is not mistaken for the multilayer perceptron (``mlp``)."""

from __future__ import annotations

import torch
from torch import Tensor

from .. import _checks
from ..errors import ConfigError
from .base import Approximator
from .rbf import grid_centres

__all__ = ["MinLearning"]


class MinLearning(Approximator):
    """Minimal-learning-parameter term over a Gaussian RBF regressor: theta [B, 1, 1] estimates theta* = |W*|_F^2.

    Description
    -----------
    Delta(X) = W*^T S(X) + eps with the RBF regressor S_i = exp(-|X - c_i|^2 / w^2) (fixed grid of centres, as
    :class:`~hsuav_torch.approximators.rbf.RBF`) and unknown W* [n_c, n_out]. Young's inequality bounds the unknown
    term of the Lyapunov derivative by a scalar times known signals,

        z^T W*^T S <= |z| |W*|_F |S| <= theta* |z|^2 S^T S / (2 a^2) + a^2 / 2,     theta* = |W*|_F^2,

    so only theta* is estimated, one number per step and environment whatever the network's size. This is the
    minimal-learning-parameter technique of Yang, Ge and co-authors, which B. Xu and co-authors use in the
    adaptive neural (dynamic surface) control of hypersonic flight vehicles: step i's virtual control carries
    -(theta_i / (2 a_i^2)) z_i S_i^T S_i and theta_i_dot = lambda_i / (2 a_i^2) z_i^2 S_i^T S_i - k_i theta_i.
    Those papers were not at hand when this was written, so no equation numbers are given; the form is derived
    in full here. In this package's sign convention (``z_dot = -k z + Delta - N - v``)::

        v         = z (theta S^T S / (2 a^2) + c0 / eta)
        theta_dot = gamma_w (|z|^2 S^T S / (2 a^2) - sigma_w theta)          (e-modification: sigma_w |z|)

    With V = |z|^2 / 2 + (theta* - theta)^2 / (2 gamma_w) the terms in theta* - theta cancel, as in those papers.

    Conventions
    -----------
    The term depends on z, not on X alone, so it is this approximator's robust term ``robust(weights, X, z)``;
    ``output`` (N) is zero: the scheme dominates Delta rather than approximating it pointwise, so the closed loop's
    approximation error ratios read 1 for it. ``robust=false`` removes both parts of v.

    Departures: z is the step's vector error (three channels share one theta, bounding z^T W*^T S through
    |W*|_F as above; the papers treat scalar subsystems, one theta each); the sigma-modification is the package's
    (gamma_w sigma_w theta, where the papers write a separate k_i theta_i); the constant c0 / eta part of v is the
    package's robust term for eps (the papers' 1/2 z from z eps <= z^2/2 + eps^2/2).

    Parameters
    ----------
    centres_per_dim, width : the RBF regressor's grid and width, as :class:`~hsuav_torch.approximators.rbf.RBF`.
    gamma_w, sigma_w : gain and leakage of theta (float or Tensor [B]).
    a : float > 0, Young's constant a of the bound above (the papers' a_i): the term's gain is 1 / (2 a^2). a^2
        has the units of z Delta, and the default 0.01 is of the order of sqrt(|z| |Delta|) in step 3 (errors
        ~1e-3 rad/s, Delta ~0.1 rad/s^2): with a = 1 theta grows at ~1e-7 of gamma_w per second and the term does
        nothing; with a = 0.001 in steps 2 and 3 it grows so fast that the manoeuvre's vehicles depart
        (``uncertainty=moderate``, 8 environments, 3 s).
    Others as :class:`Approximator`. theta starts at zero.
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, centres_per_dim: int = 3, width: float = 1.0,
                 a: float = 0.01, dtype: torch.dtype = torch.float64, device: torch.device | str | None = None,
                 **kw) -> None:
        super().__init__(n_in, n_out, batch_size, dtype=dtype, device=device, **kw)
        for key, v in (("width", width), ("a", a)):
            if not _checks.is_real(v, lambda g: g > 0):
                raise ConfigError(f"approximator.{key}", v, "a positive finite number")
        self.a = float(a)
        c = grid_centres(n_in, centres_per_dim).to(device=self.device, dtype=dtype)
        self.register_buffer("centres", c)  # [n_c, n_in], shared
        self.register_buffer("widths", torch.full((c.shape[0],), float(width), dtype=dtype, device=self.device))
        self.register_buffer("theta", torch.zeros(batch_size, 1, 1, dtype=dtype, device=self.device))

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, **hyper: object) -> int:
        return 1  # theta

    def _gains(self) -> dict[str, Tensor]:
        return {"theta": self.gamma_w}

    def basis(self, X: Tensor) -> Tensor:
        """S(X) [B, n_c]."""
        d2 = (X.unsqueeze(1) - self.centres).pow(2).sum(-1)
        return torch.exp(-d2 / self.widths.pow(2))

    def output(self, weights: dict[str, Tensor], X: Tensor) -> Tensor:
        return X.new_zeros(X.shape[0], self.n_out)

    def law(self, weights: dict[str, Tensor], X: Tensor, z: Tensor, dt: float, active: Tensor | None = None
            ) -> dict[str, Tensor]:
        theta, S = weights["theta"], self.basis(X)
        k = self._rate_scale(S, dt, self.gamma_w, active)
        drive = (z.pow(2).sum(-1) * S.pow(2).sum(-1) / (2.0 * self.a**2)).reshape(-1, 1, 1)
        return {"theta": theta + k * (drive - self._leak(z, self.sigma_w) * theta)}

    def robust(self, weights: dict[str, Tensor], X: Tensor, z: Tensor) -> Tensor:
        if not self.use_robust:
            return torch.zeros_like(z)
        S = self.basis(X)
        gain = weights["theta"].reshape(-1, 1) * S.pow(2).sum(-1, keepdim=True) / (2.0 * self.a**2)
        return z * (gain + self._robust_gain())
