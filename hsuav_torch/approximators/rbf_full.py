"""Fully tuned Gaussian RBF network: centres and widths adapted as well (the paper's conclusion)."""

from __future__ import annotations

import torch
from torch import Tensor

from .. import _checks
from .._checks import Parameter
from ..errors import ConfigError
from .base import Approximator
from .rbf import grid_centres

__all__ = ["FullyTunedRBF"]


class FullyTunedRBF(Approximator):
    """N(X) = W^T S(X; c, w) with per-environment W [B, n_c, n_out], centres c [B, n_c, n_in], widths w [B, n_c].

    Laws from the first-order Taylor expansion of S in (c, w) about the estimates, the RBF analogue of
    the multilayer laws of docs/controller.md#adaptive-laws (S'_c c = sum_j dS_i/dc_ij c_ij, likewise for w)::

        W_dot = Gamma_w [(S - S'_c c - S'_w w) z^T - sigma_w W]
        c_dot = Gamma_c [a_i dS_i/dc_i - sigma_c (c - c0)],   a = W z
        w_dot = Gamma_s [a_i dS_i/dw_i - sigma_s (w - w0)]

    with dS_i/dc_i = 2 S_i (X - c_i)/w_i^2 and dS_i/dw_i = 2 S_i |X - c_i|^2 / w_i^3. Centres and widths
    leak toward their initial grid (c0, w0) rather than toward zero, so an idle network returns to its
    design; widths are kept >= ``min_width``. Robust term, the analogue of eq. 24:
    ``v = z (|W^T S'_c|_F^2 + |W^T S'_w|_F^2 + |S'_c c + S'_w w|^2 + c0) / eta``.

    Parameters
    ----------
    gamma_c, sigma_c : gain and leakage of the centres.  gamma_s, sigma_s : of the widths (floats or Tensors [B]).
    min_width : float, lower bound of the widths (projection).
    Others as :class:`~hsuav_torch.approximators.rbf.RBF`.
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, centres_per_dim: int = 3, width: float = 1.0,
                 gamma_c: Parameter = 0.5, sigma_c: Parameter = 0.01, gamma_s: Parameter = 0.1,
                 sigma_s: Parameter = 0.01,
                 min_width: float = 0.2, dtype: torch.dtype = torch.float64,
                 device: torch.device | str | None = None, **kw) -> None:
        super().__init__(n_in, n_out, batch_size, dtype=dtype, device=device, **kw)
        for key, v in (("width", width), ("min_width", min_width)):
            if not _checks.is_real(v, lambda g: g > 0):
                raise ConfigError(f"approximator.{key}", v, "a positive finite number")
        self._parameters_as_buffers(gamma_c=gamma_c, gamma_s=gamma_s, sigma_c=sigma_c, sigma_s=sigma_s)
        self.min_width = float(min_width)
        c = grid_centres(n_in, centres_per_dim).to(device=device, dtype=dtype)
        n_c = c.shape[0]
        self.register_buffer("c_init", c)
        self.register_buffer("w_init", torch.full((n_c,), float(width), dtype=dtype, device=device))
        self.register_buffer("W", torch.zeros(batch_size, n_c, n_out, dtype=dtype, device=device))
        self.register_buffer("C", c.expand(batch_size, n_c, n_in).clone())
        self.register_buffer("Wd", self.w_init.expand(batch_size, n_c).clone())

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, centres_per_dim: int = 3, **hyper: object) -> int:
        return centres_per_dim**n_in * (n_out + n_in + 1)  # W, C, Wd

    def _gains(self) -> dict[str, Tensor]:
        return {"W": self.gamma_w, "C": self.gamma_c, "Wd": self.gamma_s}

    def _deviation(self, name: str, value: Tensor) -> Tensor:
        ref = {"C": self.c_init, "Wd": self.w_init}.get(name)
        return value if ref is None else value - ref

    def _terms(self, X: Tensor, C: Tensor, Wd: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(S [B, n_c], dS/dc [B, n_c, n_in], dS/dw [B, n_c], S'_c c + S'_w w [B, n_c]) at centres C, widths Wd."""
        diff = X.unsqueeze(1) - C  # [B, n_c, n_in]
        d2 = diff.pow(2).sum(-1)  # [B, n_c]
        inv_w2 = Wd.pow(-2)
        S = torch.exp(-d2 * inv_w2)
        dS_dc = 2.0 * (S * inv_w2).unsqueeze(-1) * diff  # [B, n_c, n_in]
        dS_dw = 2.0 * S * d2 * inv_w2 / Wd  # [B, n_c]
        return S, dS_dc, dS_dw, (dS_dc * C).sum(-1) + dS_dw * Wd

    def basis(self, X: Tensor) -> Tensor:
        """S(X) [B, n_c] at the current centres and widths."""
        return self._terms(X, self.C, self.Wd)[0]

    def output(self, weights: dict[str, Tensor], X: Tensor) -> Tensor:
        return torch.einsum("bc,bco->bo", self._terms(X, weights["C"], weights["Wd"])[0], weights["W"])

    def law(self, weights: dict[str, Tensor], X: Tensor, z: Tensor, dt: float, active: Tensor | None = None
            ) -> dict[str, Tensor]:
        W, C, Wd = weights["W"], weights["C"], weights["Wd"]
        S, dS_dc, dS_dw, lin = self._terms(X, C, Wd)
        a = torch.einsum("bco,bo->bc", W, z)  # W z [B, n_c]
        kw = self._rate_scale(S, dt, self.gamma_w, active)
        kc = self._rate_scale(S, dt, self.gamma_c, active)
        ks = self._rate_scale(S, dt, self.gamma_s, active).view(-1, 1)
        leak_w = self._leak(z, self.sigma_w)
        leak_c = self._leak(z, self.sigma_c)
        leak_s = self._leak(z, self.sigma_s).view(-1, 1)
        return {"W": W + kw * ((S - lin).unsqueeze(-1) * z.unsqueeze(1) - leak_w * W),
                "C": C + kc * (a.unsqueeze(-1) * dS_dc - leak_c * (C - self.c_init)),
                "Wd": (Wd + ks * (a * dS_dw - leak_s * (Wd - self.w_init))).clamp(min=self.min_width)}

    def robust(self, weights: dict[str, Tensor], X: Tensor, z: Tensor) -> Tensor:
        if not self.use_robust:
            return torch.zeros_like(z)
        S, dS_dc, dS_dw, lin = self._terms(X, weights["C"], weights["Wd"])
        # W^T S'_c and W^T S'_w with S' block-diagonal (each centre's own derivative): entries W_co dS_c/d.
        w2 = weights["W"].pow(2).sum(-1)  # [B, n_c]
        jc = (w2 * dS_dc.pow(2).sum(-1)).sum(1)
        jw = (w2 * dS_dw.pow(2)).sum(1)
        gain = (jc + jw + lin.pow(2).sum(1) + self.c0) / self.eta
        return z * gain.unsqueeze(-1)
