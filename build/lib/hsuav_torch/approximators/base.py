"""The approximator contract: per-environment weights tuned by closed-form adaptive laws, never by SGD."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .. import _checks
from ..errors import ConfigError
from ..fast_path import small_sum

__all__ = ["Approximator", "MODIFICATIONS"]

MODIFICATIONS = ("sigma", "e", "none")


class Approximator(nn.Module):
    """Base class of the neural approximators N(X) of the backstepping steps.

    Every weight is a buffer with a leading batch dimension (one set per environment, so each
    Monte-Carlo sample adapts on its own). ``forward`` evaluates N(X); ``adapt`` advances the
    weights by one controller period with the closed-form adaptive law under ``torch.no_grad()``;
    ``robust`` gives the matching robust term. The laws are written for error dynamics
    ``z_dot = -k z + Delta(X) - N(X) - v + ...`` (``shared/DESIGN.md`` s. 4): N approximates Delta.

    Parameters
    ----------
    n_in, n_out : int, input and output sizes (X: [B, n_in], N and z: [B, n_out]).
    batch_size : int, B.
    gamma_w : float, adaptation gain of the output weights W (Gamma_w = gamma_w I).
    sigma_w : float, leakage of W (sigma- or e-modification).
    modification : ``"sigma"`` (W_dot += -Gamma sigma W), ``"e"`` (-Gamma sigma |z| W) or ``"none"``.
    normalize : bool, divide the gains by 1 + |S|^2 (normalised adaptation).
    eta : float, robust-term gain divisor (v = z (...)/eta).
    c0 : float, the constant of the robust term (1/2 in steps 1-2, 2 in step 3, DESIGN.md s. 4).
    robust : bool, include the robust term (an ablation switch).
    dtype : torch.float32 or torch.float64.  device : torch.device, str or None (CPU).
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, gamma_w: float = 10.0, sigma_w: float = 0.01,
                 modification: str = "sigma", normalize: bool = False, eta: float = 1.0, c0: float = 0.5,
                 robust: bool = True, dtype: torch.dtype = torch.float64,
                 device: torch.device | str | None = None) -> None:
        super().__init__()
        for key, v in (("n_in", n_in), ("n_out", n_out), ("batch_size", batch_size)):
            if not _checks.is_integer(v, 1):
                raise ConfigError(f"approximator.{key}", v, "an integer >= 1")
        self.dtype = _checks.float_dtype("approximator.dtype", dtype)
        self.device = _checks.device("approximator.device", device)
        if modification not in MODIFICATIONS:
            raise ConfigError("approximator.modification", modification, f"one of {list(MODIFICATIONS)}")
        for key, v in (("gamma_w", gamma_w), ("eta", eta)):
            if not _checks.is_real(v, lambda g: g > 0):
                raise ConfigError(f"approximator.{key}", v, "a positive finite number")
        for key, v in (("sigma_w", sigma_w), ("c0", c0)):
            if not _checks.is_real(v, lambda g: g >= 0):
                raise ConfigError(f"approximator.{key}", v, "a finite number >= 0")
        self.n_in, self.n_out, self.batch_size = n_in, n_out, batch_size
        self.gamma_w, self.sigma_w, self.modification = float(gamma_w), float(sigma_w), modification
        self.normalize, self.eta, self.c0, self.use_robust = bool(normalize), float(eta), float(c0), bool(robust)

    # --- the contract -----------------------------------------------------------------------------
    def forward(self, X: Tensor) -> Tensor:  # pragma: no cover - abstract
        """N(X): [B, n_in] -> [B, n_out]."""
        raise NotImplementedError

    def adapt(self, X: Tensor, z: Tensor, dt: float, active: Tensor | None = None) -> None:  # pragma: no cover
        """Advance the weights by ``dt`` (s) with the adaptive law; ``active`` [B] bool freezes the others."""
        raise NotImplementedError

    def robust(self, X: Tensor, z: Tensor) -> Tensor:  # pragma: no cover - abstract
        """Robust term v [B, n_out] for inputs X [B, n_in] and error z [B, n_out]."""
        raise NotImplementedError

    def weight_norms(self) -> dict[str, Tensor]:
        """Frobenius norm [B] of each adapted weight tensor (centres and widths: of their change)."""
        return {name: self._deviation(name).flatten(1).norm(dim=1) for name in self._gains()}

    def lyapunov_weights(self) -> Tensor:
        """1/2 sum tr(W^T Gamma^-1 W) [B] over the adapted tensors, with W* = 0 (centres, widths: their
        initial values) as the reference, since the ideal weights are unknown."""
        total = torch.zeros(self.batch_size, device=self.device, dtype=self.dtype)
        for name, gain in self._gains().items():
            total = total + 0.5 * self._deviation(name).flatten(1).pow(2).sum(1) / gain
        return total

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, **hyper: object) -> int:
        """Numbers of adapted state per environment that ``cls(n_in, n_out, B, **hyper)`` would hold, computed without
        building it (the run's memory estimate, :mod:`hsuav_torch.sim.budget`)."""
        return 0

    # --- helpers for subclasses -------------------------------------------------------------------
    def _gains(self) -> dict[str, float]:
        """Adapted buffer name -> its adaptation gain."""
        return {}

    def _deviation(self, name: str) -> Tensor:
        return getattr(self, name)

    def _leak(self, z: Tensor, sigma: float) -> Tensor:
        """Leakage factor [B, 1, 1] of the modification: sigma, sigma |z| or 0."""
        if self.modification == "sigma":
            return torch.full((z.shape[0], 1, 1), sigma, dtype=z.dtype, device=z.device)
        if self.modification == "e":
            return sigma * z.norm(dim=-1).view(-1, 1, 1)
        return torch.zeros((z.shape[0], 1, 1), dtype=z.dtype, device=z.device)

    def _rate_scale(self, s: Tensor, dt: float, gain: float, active: Tensor | None) -> Tensor:
        """gain * dt per environment [B, 1, 1], normalised by 1 + |s|^2 and zeroed where not ``active``."""
        k = torch.full((s.shape[0], 1, 1), gain * dt, dtype=s.dtype, device=s.device)
        if self.normalize:
            k = k / (1.0 + small_sum(s.flatten(1).pow(2), 1)).view(-1, 1, 1)
        if active is not None:
            k = k * active.to(s.dtype).view(-1, 1, 1)
        return k
