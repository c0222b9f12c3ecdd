"""The paper's multilayer neural network: both layers tuned by the sigma-modified laws (eqs. 15-16, 22-24)."""

from __future__ import annotations

import torch
from torch import Tensor

from .. import _checks
from .._checks import Parameter
from ..errors import ConfigError
from .._lowering import add_all, batch_last, compiling_columns, small_sum
from .base import Approximator

__all__ = ["MLP", "ACTIVATIONS"]

ACTIVATIONS = ("sigmoid", "tanh")


class MLP(Approximator):
    """N(X) = W^T S(V^T Xb), Xb = [X; 1], W [B, n_h, n_out], V [B, n_in + 1, n_h].

    Laws as corrected in DESIGN.md s. 4, with S' = diag(dS/d.) at V^T Xb::

        W_dot = Gamma_w [(S - S' V^T Xb) z^T - sigma_w W]
        V_dot = Gamma_v [Xb z^T W^T S' - sigma_v V]
        v     = z (|Xb|^2 |S' W|_F^2 + |S' V^T Xb|^2 + c0) / eta          (eq. 24 form)

    Parameters
    ----------
    hidden : int, hidden units n_h.
    activation : ``"sigmoid"`` (S = 1/(1 + e^-x), S' = S (1 - S)) or ``"tanh"``.
    gamma_v, sigma_v : gain and leakage of V (float or Tensor [B]).
    init_scale : float, V starts uniform in [-init_scale, init_scale] (drawn from ``seed``, the same
        for every environment of a seed); W starts at zero, so N = 0 at t = 0.
    seed : int, or B ints (one per environment, e.g. a grid over seeds; ``V_init`` is then [B, n_in + 1, n_h]).
    Others as :class:`Approximator`.
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, hidden: int = 8, activation: str = "sigmoid",
                 gamma_v: Parameter = 1.0, sigma_v: Parameter = 0.01, init_scale: float = 0.5,
                 seed: _checks.Seed = 0,
                 dtype: torch.dtype = torch.float64, device: torch.device | str | None = None, **kw) -> None:
        super().__init__(n_in, n_out, batch_size, dtype=dtype, device=device, **kw)
        if activation not in ACTIVATIONS:
            raise ConfigError("approximator.activation", activation, f"one of {list(ACTIVATIONS)}")
        if not _checks.is_integer(hidden, 1):
            raise ConfigError("approximator.hidden", hidden, "an integer >= 1")
        if not _checks.is_real(init_scale, lambda g: g >= 0):
            raise ConfigError("approximator.init_scale", init_scale, "a finite number >= 0")
        seed = _checks.seeds("approximator.seed", seed, batch_size, 2**64)
        self.activation = activation
        self._parameters_as_buffers(gamma_v=gamma_v, sigma_v=sigma_v)

        def draw(s: int) -> Tensor:
            g = torch.Generator().manual_seed(s)
            return (2.0 * torch.rand(n_in + 1, hidden, generator=g, dtype=torch.float64) - 1.0) * init_scale

        if isinstance(seed, int):
            v0 = draw(seed)
        else:
            per_seed = {s: draw(s) for s in dict.fromkeys(seed)}
            v0 = torch.stack([per_seed[s] for s in seed])
        self.register_buffer("V_init", v0.to(device=device, dtype=dtype))
        # Large batches: stored batch-last ([n_in + 1, n_h, B] and [n_h, n_out, B] in memory) behind the [B, ...]
        # shapes, each weight entry a contiguous [B] column for the compiled laws below.
        self.register_buffer("V", batch_last(self.V_init.expand(batch_size, -1, -1)))
        self.register_buffer("W", batch_last(torch.zeros(batch_size, hidden, n_out, dtype=dtype, device=device)))

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, hidden: int = 8, **hyper: object) -> int:
        return (n_in + 1) * hidden + hidden * n_out  # V, W

    def _gains(self) -> dict[str, Tensor]:
        return {"W": self.gamma_w, "V": self.gamma_v}

    def _deviation(self, name: str) -> Tensor:
        return self.V - self.V_init if name == "V" else self.W

    def _hidden(self, X: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        xb = torch.cat((X, torch.ones_like(X[:, :1])), dim=-1)  # [B, n_in + 1]
        a = small_sum(xb.unsqueeze(-1) * self.V, 1)  # V^T Xb (elementwise products: fusable, no batched GEMM)
        return (xb, a, *self._activation(a))

    def _activation(self, a: Tensor) -> tuple[Tensor, Tensor]:
        """(S(a), S'(a)), elementwise."""
        if self.activation == "sigmoid":
            S = torch.sigmoid(a)
            return S, S * (1.0 - S)
        S = torch.tanh(a)
        return S, 1.0 - S * S

    def forward(self, X: Tensor) -> Tensor:
        if compiling_columns(X.shape[0]):
            return self._forward_columns(X)
        _, _, S, _ = self._hidden(X)
        return small_sum(S.unsqueeze(-1) * self.W, 1)

    @torch.no_grad()
    def adapt(self, X: Tensor, z: Tensor, dt: float, active: Tensor | None = None) -> None:
        if compiling_columns(X.shape[0]):
            return self._adapt_columns(X, z, dt, active)
        xb, a, S, dS = self._hidden(X)
        kw = self._rate_scale(S, dt, self.gamma_w, active)
        kv = self._rate_scale(S, dt, self.gamma_v, active)
        wz = small_sum(self.W * z.unsqueeze(1), -1)  # W z
        dW = kw * ((S - dS * a).unsqueeze(-1) * z.unsqueeze(1) - self._leak(z, self.sigma_w) * self.W)
        dV = kv * (xb.unsqueeze(-1) * (dS * wz).unsqueeze(1) - self._leak(z, self.sigma_v) * self.V)
        self.W += dW
        self.V += dV

    def robust(self, X: Tensor, z: Tensor) -> Tensor:
        if not self.use_robust:
            return torch.zeros_like(z)
        if compiling_columns(X.shape[0]):
            return self._robust_columns(X, z)
        xb, a, _, dS = self._hidden(X)
        sw = small_sum((dS.unsqueeze(-1) * self.W).flatten(1).pow(2), 1)  # |S' W|_F^2
        gain = (small_sum(xb.pow(2), 1) * sw + small_sum((dS * a).pow(2), 1) + self.c0) / self.eta
        return z * gain.unsqueeze(-1)

    # --- the compiled formulation: every vector and weight entry a [B] column -----------------------------
    # Under torch.compile at B >= SMALL_BATCH the laws above are written out entry by entry (the weights' batch-last
    # storage makes each entry a contiguous [B] column), so that every operation is elementwise along B: inductor
    # then fuses them into a few loops vectorised along B, instead of loops over [B, 8, 3] vectorised along their
    # 3 or 8 entries.

    def _hidden_columns(self, X: Tensor) -> tuple[list[Tensor], list[Tensor], tuple[Tensor, ...], tuple[Tensor, ...]]:
        """Columns [B] of Xb (n_in + 1), a = V^T Xb, S and S' (n_h each)."""
        xb = [*X.unbind(-1), torch.ones_like(X[:, 0])]
        V = self.V.permute(1, 2, 0)  # [n_in + 1, n_h, B], contiguous (batch_last)
        a = [add_all(xb[i] * V[i, h] for i in range(len(xb))) for h in range(V.shape[1])]
        S, dS = zip(*(self._activation(y) for y in a))
        return xb, a, S, dS

    def _forward_columns(self, X: Tensor) -> Tensor:
        _, _, S, _ = self._hidden_columns(X)
        W = self.W.permute(1, 2, 0)
        return torch.stack([add_all(S[h] * W[h, o] for h in range(len(S))) for o in range(self.n_out)], -1)

    def _robust_columns(self, X: Tensor, z: Tensor) -> Tensor:
        xb, a, _, dS = self._hidden_columns(X)
        W = self.W.permute(1, 2, 0)
        sw = add_all((dS[h] * W[h, o]).pow(2) for h in range(len(dS)) for o in range(self.n_out))  # |S' W|_F^2
        xb2, sa2 = add_all(x.pow(2) for x in xb), add_all((d * y).pow(2) for d, y in zip(dS, a))  # |Xb|^2, |S' a|^2
        gain = (xb2 * sw + sa2 + self.c0) / self.eta
        return z * gain.unsqueeze(-1)

    def _adapt_columns(self, X: Tensor, z: Tensor, dt: float, active: Tensor | None) -> None:
        xb, a, S, dS = self._hidden_columns(X)
        W, V, zc = self.W.permute(1, 2, 0), self.V.permute(1, 2, 0), z.unbind(-1)
        n_h, n_out = len(S), len(zc)
        S_all = torch.stack(S, -1)  # [B, n_h], for the normalisation
        kw = self._rate_scale(S_all, dt, self.gamma_w, active).view(-1)
        kv = self._rate_scale(S_all, dt, self.gamma_v, active).view(-1)
        lw, lv = self._leak(z, self.sigma_w).view(-1), self._leak(z, self.sigma_v).view(-1)
        wz = [add_all(W[h, o] * zc[o] for o in range(n_out)) for h in range(n_h)]  # W z
        W_new = [[W[h, o] + kw * ((S[h] - dS[h] * a[h]) * zc[o] - lw * W[h, o]) for o in range(n_out)]
                 for h in range(n_h)]
        V_new = [[V[i, h] + kv * (xb[i] * dS[h] * wz[h] - lv * V[i, h]) for h in range(n_h)] for i in range(len(xb))]
        # New batch-last tensors (the stack is the graph's output buffer: no copy back into the old weights).
        self.W = torch.stack([w for row in W_new for w in row]).view(W.shape).permute(2, 0, 1)
        self.V = torch.stack([v for row in V_new for v in row]).view(V.shape).permute(2, 0, 1)
