"""Concurrent learning: an RBF network whose law also fits a per-environment history stack of recorded pairs."""

from __future__ import annotations

import torch
from torch import Tensor

from .. import _checks
from ..errors import ConfigError
from .rbf import RBF

__all__ = ["ConcurrentRBF"]


class ConcurrentRBF(RBF):
    """N(X) = W^T S(X) (the RBF's), W tuned by the tracking error and by a stack of recorded (S_j, Delta_j) pairs.

    Description
    -----------
    Chowdhary & Johnson, "Concurrent learning for convergence in adaptive control without persistent excitation",
    IEEE CDC 2010, and "Theory and flight-test validation of a concurrent-learning adaptive controller", J.
    Guidance, Control, and Dynamics 34(2), 2011: the law adds to the instantaneous term the fit errors of a stack
    of p recorded regressor and uncertainty pairs, eps_j = W^T S_j - Delta_j, which makes the weights converge when
    the stack spans the regressor space, without persistent excitation. In this package's convention
    (``z_dot = -k z + Delta - N - v``; Chowdhary's ``- Gamma sigma e^T P B`` is ``+ Gamma_w S z^T`` here)::

        W_dot = Gamma_w (S z^T - sigma_w W - sum_j m_j S_j eps_j^T),   eps_j = W^T S_j - Delta_j
        v     = z c0 / eta

    with m_j = 1 for the filled slots of the stack (0 before the first p recordings).

    What Delta_j is: the controller cannot measure Delta, so each recorded pair holds the estimate the error
    dynamics give over one controller period dt, from what the law sees period by period,

        Delta_hat(k-1) = (z(k) - z(k-1)) / dt + k_e z(k-1) + N(k-1) + v(k-1),

    paired with S(X(k-1)): the z_dot = -k z + Delta - N - v of the contract solved for Delta, with the measured
    (finite-difference) error rate and N + v as the approximator gave them over that period (output and robust
    term at the weights of period k-1). ``error_gain`` k_e must be the step's controller gain (k2 in step 2, k3 in
    step 3; in step 1, where the law sees -z1, k1): the controller does not pass it. Delta_hat holds whatever else
    the step's error dynamics contain (the coupling b1 z3 in step 2 and -b1^T z2 in step 3, the DSC filters'
    errors, the actuators' lag behind the command), so it is Delta plus those terms, not Delta alone.

    Recording: a pair is recorded when its regressor is new enough, |S - S_last|^2 >= ``novelty`` |S|^2 (S_last
    the last recorded one; the criterion of Chowdhary & Johnson 2011 in a squared, scale-free form), into the
    oldest slot (a cyclic stack).

    State beyond the weights (the contract's extension, :meth:`~hsuav_torch.approximators.base.Approximator.
    _carried_state`), per environment: ``Hs`` [B, p, n_c] and ``Hd`` [B, p, n_out] the stack, ``Hn`` [B, 1, 1] the
    number of recordings made, and the previous period's ``S_prev`` [B, 1, n_c], ``z_prev``, ``u_prev`` (N + v)
    [B, 1, n_out] and ``started`` [B, 1, 1] (1 once a period has been seen). The closed loop carries, logs and
    writes them back as it does W; ``_gains()`` names W alone, so the weight norms and the Lyapunov value are the
    RBF's.

    Conventions
    -----------
    Departures: the stack is cyclic (the oldest pair is replaced) instead of Chowdhary & Johnson's
    singular-value-maximising replacement; Delta_hat is the one-period finite difference above instead of their
    fixed-point smoother of x_dot; the sigma-modification and robust term are the package's. ``active`` (freeze
    on saturation) keeps W and the stack of the frozen environments; the previous period's signals are still
    updated, so that no pair spans a frozen interval. The explicit update is stable while
    dt Gamma_w lambda_max(sum_j S_j S_j^T) < 2 (with the default grid |S|^2 < 3, so p = 10 at Gamma_w = 10 and
    dt = 2 ms gives at most 0.6).

    Parameters
    ----------
    stack_size : int >= 1, slots p of the history stack.
    error_gain : float > 0, 1/s, the step's controller gain k_e of Delta_hat (see above).
    novelty : float >= 0, the recording threshold (0: every period's pair is recorded).
    Others as :class:`~hsuav_torch.approximators.rbf.RBF`. W and the stack start at zero.
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, stack_size: int = 10, error_gain: float = 11.0,
                 novelty: float = 0.1, dtype: torch.dtype = torch.float64, device: torch.device | str | None = None,
                 **kw) -> None:
        super().__init__(n_in, n_out, batch_size, dtype=dtype, device=device, **kw)
        if not _checks.is_integer(stack_size, 1):
            raise ConfigError("approximator.stack_size", stack_size, "an integer >= 1")
        if not _checks.is_real(error_gain, lambda g: g > 0):
            raise ConfigError("approximator.error_gain", error_gain, "a positive finite number (1/s)")
        if not _checks.is_real(novelty, lambda g: g >= 0):
            raise ConfigError("approximator.novelty", novelty, "a finite number >= 0")
        self.stack_size, self.error_gain, self.novelty = int(stack_size), float(error_gain), float(novelty)
        n_c, dev = self.centres.shape[0], self.device
        zeros = lambda *shape: torch.zeros(batch_size, *shape, dtype=dtype, device=dev)  # noqa: E731
        for name, shape in (("Hs", (stack_size, n_c)), ("Hd", (stack_size, n_out)), ("Hn", (1, 1)),
                            ("S_prev", (1, n_c)), ("z_prev", (1, n_out)), ("u_prev", (1, n_out)),
                            ("started", (1, 1))):
            self.register_buffer(name, zeros(*shape))

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, centres_per_dim: int = 3, stack_size: int = 10,
                       **hyper: object) -> int:
        n_c = centres_per_dim**n_in
        return n_c * n_out + stack_size * (n_c + n_out) + 1 + n_c + 2 * n_out + 1

    def _carried_state(self) -> tuple[str, ...]:
        return ("Hs", "Hd", "Hn", "S_prev", "z_prev", "u_prev", "started")

    def law(self, weights: dict[str, Tensor], X: Tensor, z: Tensor, dt: float, active: Tensor | None = None
            ) -> dict[str, Tensor]:
        W, Hs, Hd, Hn = weights["W"], weights["Hs"], weights["Hd"], weights["Hn"]
        S, zr = self.basis(X), z.unsqueeze(1)  # [B, n_c], [B, 1, n_out]
        u = (torch.einsum("bc,bco->bo", S, W) + self.robust(weights, X, z)).unsqueeze(1)  # N + v of this period
        # The previous period's pair: its regressor and Delta_hat from the error's change over the period.
        delta_hat = (zr - weights["z_prev"]) / dt + self.error_gain * weights["z_prev"] + weights["u_prev"]
        s_new = weights["S_prev"]
        on = weights["started"] > 0.5
        if active is not None:
            on = on & active.reshape(-1, 1, 1)
        slots = torch.arange(self.stack_size, device=X.device, dtype=X.dtype).reshape(1, -1, 1)
        last = (slots == torch.remainder(Hn - 1.0, self.stack_size)).to(X.dtype)  # one-hot [B, p, 1]
        s_last = (last * Hs).sum(1, keepdim=True)
        fresh = (s_new - s_last).pow(2).sum(-1, keepdim=True) >= self.novelty * s_new.pow(2).sum(-1, keepdim=True)
        record = on & (fresh | (Hn < 0.5))  # [B, 1, 1]
        into = (slots == torch.remainder(Hn, self.stack_size)) & record  # [B, p, 1]
        Hs_new, Hd_new = torch.where(into, s_new, Hs), torch.where(into, delta_hat, Hd)
        Hn_new = Hn + record.to(X.dtype)
        filled = (slots < Hn_new).to(X.dtype)  # [B, p, 1]
        fit = (Hs_new.unsqueeze(-1) * W.unsqueeze(1)).sum(2) - Hd_new  # eps_j = W^T S_j - Delta_j [B, p, n_out]
        history = ((filled * Hs_new).unsqueeze(-1) * fit.unsqueeze(2)).sum(1)  # sum_j S_j eps_j^T [B, n_c, n_out]
        k = self._rate_scale(S, dt, self.gamma_w, active)
        W_new = W + k * (S.unsqueeze(-1) * zr - self._leak(z, self.sigma_w) * W - history)
        # z_prev in the buffer's layout (z is stored batch-innermost from SMALL_BATCH on): the carry keeps its strides
        return {"W": W_new, "Hs": Hs_new, "Hd": Hd_new, "Hn": Hn_new, "S_prev": S.unsqueeze(1),
                "z_prev": zr.contiguous(), "u_prev": u, "started": torch.ones_like(weights["started"])}
