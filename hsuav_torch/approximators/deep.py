"""A deep network (two hidden tanh layers) with Lyapunov-derived adaptation of every layer's weights."""

from __future__ import annotations

import torch
from torch import Tensor

from .. import _checks
from .._checks import Parameter
from ..errors import ConfigError
from .._lowering import with_ones_column
from .base import Approximator
from .mlp import hyperplane_init

__all__ = ["Deep"]


class Deep(Approximator):
    """N(X) = W^T [h2; 1], h2 = tanh(V2^T [h1; 1]), h1 = tanh(V1^T [X; 1]).

    Weights per environment: V1 [B, n_in + 1, n_h], V2 [B, n_h + 1, n_h], W [B, n_h + 1, n_out] (the last row of
    each: the next layer's bias).

    Description
    -----------
    Patil, Le, Greene & Dixon, "Lyapunov-derived control and adaptive update laws for inner and outer layer
    weights of a deep neural network", IEEE Control Systems Letters 6, 2022: with the Lyapunov function
    |z|^2 / 2 + sum_j tr(V~_j^T Gamma_j^-1 V~_j) / 2 and a first-order Taylor expansion of the network in its
    weights about their estimates, the output layer's law is driven by its regressor and every inner layer's by
    the transpose of the network's Jacobian with respect to that layer's weights, times the error. In this
    package's convention (``z_dot = -k z + Delta - N - v``, so N approximates Delta) and with the
    sigma-modification::

        W_dot  = Gamma_w (h2b z^T - sigma_w W)
        V2_dot = Gamma_v ((dN/dV2)^T z - sigma_v V2) = Gamma_v (h1b d2^T - sigma_v V2)
        V1_dot = Gamma_v ((dN/dV1)^T z - sigma_v V1) = Gamma_v (Xb d1^T - sigma_v V1)
        v      = z c0 / eta

    with Xb = [X; 1], h1b = [h1; 1], h2b = [h2; 1] and the back-propagated errors, in closed form (runs are under
    ``torch.inference_mode``: no autograd)::

        d2 = (1 - h2^2) * (W_{1:n_h} z)        [n_h]     (the row of W that multiplies the bias 1 left out)
        d1 = (1 - h1^2) * (V2_{1:n_h} d2)      [n_h]

    so that (dN/dV_j)^T z, the contraction of the Jacobian of N with z, is the outer product of the layer's input
    with its d_j.

    Conventions
    -----------
    Departures: the sigma-modification stands for the paper's projection operator; both inner layers share one
    gain and leakage (gamma_v, sigma_v; the paper has one gain matrix per layer); the robust term is the package's
    c0 / eta one, not the paper's; the architecture is fixed (two hidden tanh layers of ``hidden`` units). W
    starts at zero (N = 0 at t = 0), so the inner layers start to adapt once W has grown; the inner weights start
    at distinct points of their tanh (:func:`~hsuav_torch.approximators.mlp.hyperplane_init`, slope ``init_gain``,
    biases spread over +-``init_bias``), so that the units' outputs differ, and leak toward zero as the MLP's V
    does. The paper was not at hand when this was written, so no equation numbers are given; the laws are derived
    in full above.

    Parameters
    ----------
    hidden : int, units per hidden layer n_h.
    gamma_v, sigma_v : gain and leakage of both inner layers (float or Tensor [B]).
    init_gain : float > 0, init_bias : float >= 0, the inner layers' initial slope and bias spread.
    seed : int, or B ints (one per environment), the draw of the inner layers' directions.
    Others as :class:`Approximator`.
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, hidden: int = 8, gamma_v: Parameter = 1.0,
                 sigma_v: Parameter = 0.01, init_gain: float = 1.0, init_bias: float = 1.5, seed: _checks.Seed = 0,
                 dtype: torch.dtype = torch.float64, device: torch.device | str | None = None, **kw) -> None:
        super().__init__(n_in, n_out, batch_size, dtype=dtype, device=device, **kw)
        if not _checks.is_integer(hidden, 1):
            raise ConfigError("approximator.hidden", hidden, "an integer >= 1")
        if not _checks.is_real(init_gain, lambda g: g > 0):
            raise ConfigError("approximator.init_gain", init_gain, "a finite number > 0 (1/unit of X)")
        if not _checks.is_real(init_bias, lambda g: g >= 0):
            raise ConfigError("approximator.init_bias", init_bias, "a finite number >= 0 (pre-activation)")
        seed = _checks.seeds("approximator.seed", seed, batch_size, 2**64)
        self.hidden = int(hidden)
        self._parameters_as_buffers(gamma_v=gamma_v, sigma_v=sigma_v)

        def draw(s: int) -> tuple[Tensor, Tensor]:
            g = torch.Generator().manual_seed(s)
            return (hyperplane_init(n_in, hidden, float(init_gain), float(init_bias), g),
                    hyperplane_init(hidden, hidden, float(init_gain), float(init_bias), g))

        if isinstance(seed, int):
            v1, v2 = draw(seed)
        else:
            per_seed = {s: draw(s) for s in dict.fromkeys(seed)}
            v1, v2 = (torch.stack([per_seed[s][i] for s in seed]) for i in (0, 1))
        self.register_buffer("V1_init", v1.to(device=self.device, dtype=dtype))
        self.register_buffer("V2_init", v2.to(device=self.device, dtype=dtype))
        self.register_buffer("V1", self.V1_init.expand(batch_size, -1, -1).clone())
        self.register_buffer("V2", self.V2_init.expand(batch_size, -1, -1).clone())
        self.register_buffer("W", torch.zeros(batch_size, hidden + 1, n_out, dtype=dtype, device=self.device))

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, hidden: int = 8, **hyper: object) -> int:
        return (n_in + 1) * hidden + (hidden + 1) * hidden + (hidden + 1) * n_out  # V1, V2, W

    def _gains(self) -> dict[str, Tensor]:
        return {"W": self.gamma_w, "V1": self.gamma_v, "V2": self.gamma_v}

    def _deviation(self, name: str, value: Tensor) -> Tensor:
        ref = {"V1": self.V1_init, "V2": self.V2_init}.get(name)
        return value if ref is None else value - ref

    def _forward(self, X: Tensor, V1: Tensor, V2: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        """(Xb [B, n_in + 1], h1 [B, n_h], h1b [B, n_h + 1], h2 [B, n_h], h2b [B, n_h + 1]) at V1, V2."""
        xb = with_ones_column(X)
        h1 = torch.tanh((xb.unsqueeze(-1) * V1).sum(1))
        h1b = torch.cat((h1, torch.ones_like(h1[:, :1])), -1)
        h2 = torch.tanh((h1b.unsqueeze(-1) * V2).sum(1))
        h2b = torch.cat((h2, torch.ones_like(h2[:, :1])), -1)
        return xb, h1, h1b, h2, h2b

    def output(self, weights: dict[str, Tensor], X: Tensor) -> Tensor:
        h2b = self._forward(X, weights["V1"], weights["V2"])[-1]
        return (h2b.unsqueeze(-1) * weights["W"]).sum(1)

    def law(self, weights: dict[str, Tensor], X: Tensor, z: Tensor, dt: float, active: Tensor | None = None
            ) -> dict[str, Tensor]:
        W, V1, V2 = weights["W"], weights["V1"], weights["V2"]
        xb, h1, h1b, h2, h2b = self._forward(X, V1, V2)
        n = self.hidden
        d2 = (1.0 - h2 * h2) * (W[:, :n, :] * z.unsqueeze(1)).sum(-1)  # [B, n_h]
        d1 = (1.0 - h1 * h1) * (V2[:, :n, :] * d2.unsqueeze(1)).sum(-1)  # [B, n_h]
        kw = self._rate_scale(h2b, dt, self.gamma_w, active)
        kv = self._rate_scale(h2b, dt, self.gamma_v, active)
        leak_v = self._leak(z, self.sigma_v)
        return {"W": W + kw * (h2b.unsqueeze(-1) * z.unsqueeze(1) - self._leak(z, self.sigma_w) * W),
                "V1": V1 + kv * (xb.unsqueeze(-1) * d1.unsqueeze(1) - leak_v * V1),
                "V2": V2 + kv * (h1b.unsqueeze(-1) * d2.unsqueeze(1) - leak_v * V2)}

    def robust(self, weights: dict[str, Tensor], X: Tensor, z: Tensor) -> Tensor:
        if not self.use_robust:
            return torch.zeros_like(z)
        return z * self._robust_gain()
