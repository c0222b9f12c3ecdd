"""An approximator defined outside the package: a linear-in-the-features regressor, N(X) = W^T [X; 1].

Select it for any loop without editing hsuav_torch, with this directory on the Python path::

    PYTHONPATH=examples/approximators python -m hsuav_torch.run \\
        approximator.loop3._target_=linear_in_features.LinearInFeatures

The contract (hsuav_torch.approximators.base.Approximator): per-environment weights as buffers with a leading
batch dimension and three pure functions of the adapted weights (name -> tensor): ``output(weights, X) -> N``,
``robust(weights, X, z) -> v`` and ``law(weights, X, z, dt, active) -> new weights`` (the adaptive law; the closed
loop carries the weights and passes them in and out), and ``_gains()`` naming the adapted buffers with their gains
(what the logs and the Lyapunov value read). The constructor takes (n_in, n_out, batch_size) and any config key of the loop it names in its
signature (gamma_w, sigma_w, eta, c0, ..., and keys of its own through ``approximator.<loop>.params``).
"""

from __future__ import annotations

import torch
from torch import Tensor

from hsuav_torch.approximators import Approximator


class LinearInFeatures(Approximator):
    """N(X) = W^T [X; 1] with W [B, n_in + 1, n_out], zero at start.

    Law (the RBF's with the regressor S = [X; 1]): ``W_dot = Gamma_w ([X; 1] z^T - sigma_w W)``; robust term
    ``v = z c0 / eta``. ``bias`` (bool, default True) keeps the constant regressor entry.
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, bias: bool = True,
                 dtype: torch.dtype = torch.float64, device: torch.device | str | None = None, **kw) -> None:
        super().__init__(n_in, n_out, batch_size, dtype=dtype, device=device, **kw)
        self.bias = bool(bias)
        self.register_buffer("W", torch.zeros(batch_size, n_in + int(self.bias), n_out, dtype=dtype,
                                              device=self.device))

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, bias: bool = True, **hyper: object) -> int:
        return (n_in + int(bias)) * n_out

    def _gains(self) -> dict[str, Tensor]:
        return {"W": self.gamma_w}

    def regressor(self, X: Tensor) -> Tensor:
        """S(X) = [X; 1] [B, n_in + 1] (or X without the bias entry)."""
        return torch.cat((X, torch.ones_like(X[:, :1])), -1) if self.bias else X

    def output(self, weights: dict[str, Tensor], X: Tensor) -> Tensor:
        return (self.regressor(X).unsqueeze(-1) * weights["W"]).sum(1)

    def law(self, weights: dict[str, Tensor], X: Tensor, z: Tensor, dt: float, active: Tensor | None = None
            ) -> dict[str, Tensor]:
        W, S = weights["W"], self.regressor(X)
        k = self._rate_scale(S, dt, self.gamma_w, active)
        return {"W": W + k * (S.unsqueeze(-1) * z.unsqueeze(1) - self._leak(z, self.sigma_w) * W)}

    def robust(self, weights: dict[str, Tensor], X: Tensor, z: Tensor) -> Tensor:
        if not self.use_robust:
            return torch.zeros_like(z)
        return z * self._robust_gain()
