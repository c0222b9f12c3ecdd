"""The paper's multilayer neural network: both layers tuned by the sigma-modified laws (eqs. 15-16, 22-24).

Its hidden units start at distinct points of their sigmoid, on hyperplanes with random directions
(:func:`hyperplane_init`), so that their regressors differ and each unit learns a different share of the error."""

from __future__ import annotations

import torch
from torch import Tensor

from .. import _checks
from .._checks import Parameter
from ..errors import ConfigError
from .._lowering import batch_last, small_sum, with_ones_column
from .base import Approximator

__all__ = ["MLP", "ACTIVATIONS", "INITS", "hyperplane_init"]

ACTIVATIONS = ("sigmoid", "tanh")
INITS = ("hyperplanes", "uniform")


def hyperplane_init(n_in: int, hidden: int, gain: float, bias: float, generator: torch.Generator) -> Tensor:
    """Initial hidden-layer weights V(0) [n_in + 1, hidden] (float64): units at distinct points of their sigmoid.

    Unit j gets a direction d_j uniform on the unit sphere of R^n_in (a normalised Gaussian draw from ``generator``),
    the slope ``gain`` along it and the bias b_j = bias (2 j + 1 - hidden) / hidden, evenly spread over
    (-bias, bias), so that its pre-activation is

        a_j = V_j^T [X; 1] = gain d_j^T X + b_j,    i.e. column j of V is [gain d_j; b_j]:

    a hyperplane d_j^T X = -b_j / gain, and a_j = b_j at the trim (X = 0): with the defaults (gain 1, bias 4,
    8 units) -3.5, -2.5, ..., +3.5.

    Parameters
    ----------
    n_in, hidden : int, inputs and hidden units.
    gain : float > 0, 1/unit of X: the slope of every a_j along its direction d_j.
    bias : float >= 0, the half-range of the pre-activations at X = 0 (0: every unit at a = 0 there).
    generator : torch.Generator, seeded by the caller (one draw of n_in x hidden normals).
    """
    d = torch.randn(n_in, hidden, generator=generator, dtype=torch.float64)
    d = d / d.norm(dim=0, keepdim=True)
    b = bias * (2.0 * torch.arange(hidden, dtype=torch.float64) + 1.0 - hidden) / hidden
    return torch.cat((gain * d, b.unsqueeze(0)), dim=0)


class MLP(Approximator):
    """N(X) = W^T S(V^T Xb), Xb = [X; 1], W [B, n_h, n_out], V [B, n_in + 1, n_h].

    Laws as corrected in docs/controller.md#adaptive-laws, with S' = diag(dS/d.) at V^T Xb::

        W_dot = Gamma_w [(S - S' V^T Xb) z^T - sigma_w W]
        V_dot = Gamma_v [Xb z^T W^T S' - sigma_v V]
        v     = z (|Xb|^2 |S' W|_F^2 + |S' V^T Xb|^2 + c0) / eta          (eq. 24 form)

    Initialisation (``init``; W starts at zero, so N = 0 at t = 0, whatever V)
    ------------------------------------------------------------------------
    The W-law's regressor of unit j is g(a_j) = S(a_j) - S'(a_j) a_j, a smooth step from 0 to 1 in the unit's
    pre-activation a_j, flat about a = 0 (g = 1/2 + a^3/24 + O(a^5) for the sigmoid). ``init="hyperplanes"`` (the
    default) puts the units at distinct points of that step, like the centres of an RBF: a_j = init_gain d_j^T X +
    b_j, with a random unit direction d_j and biases b_j spread evenly over (-init_bias, init_bias)
    (:func:`hyperplane_init`; with the defaults a = -3.5, -2.5, ..., +3.5 at the trim, regressors 0.13, ..., 0.87),
    so that each unit learns a different share of z. A small uniform or fan-in scaled draw keeps every |a_j| below 1
    where a flight goes: all units then share one regressor (~1/2) and the MLP acts as one adaptive bias.
    init_gain stays at 1 because step 3's inputs include the measured elevon deflection, and a regressor steep in it
    closes a loop deflection -> N3 -> command -> deflection that can oscillate. The evidence for both is in
    docs/controller.md, "Initial hidden weights of the MLP". The draw is seeded (``seed``; the same for every
    environment of a seed).

    Parameters
    ----------
    hidden : int, hidden units n_h.
    activation : ``"sigmoid"`` (S = 1/(1 + e^-x), S' = S (1 - S)) or ``"tanh"``.
    gamma_v, sigma_v : gain and leakage of V (float or Tensor [B]). sigma_v leaks V toward zero (the paper's law),
        so where z W is small the units drift back toward a = 0 (the common regressor 1/2) at the rate
        gamma_v sigma_v (0.01 1/s in steps 2 and 3).
    init : ``"hyperplanes"`` (default) or ``"uniform"`` (V uniform in [-init_scale, init_scale]).
    init_scale : float >= 0, the uniform draw's bound (``init="uniform"`` only).
    init_gain : float > 0, 1/unit of X, the slope of each unit's pre-activation along its direction
        (``init="hyperplanes"``).
    init_bias : float >= 0, the half-range of the units' pre-activations at the trim point X = 0
        (``init="hyperplanes"``).
    seed : int, or B ints (one per environment, e.g. a grid over seeds; ``V_init`` is then [B, n_in + 1, n_h]).
    Others as :class:`Approximator`.
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, hidden: int = 8, activation: str = "sigmoid",
                 gamma_v: Parameter = 1.0, sigma_v: Parameter = 0.01, init_scale: float = 0.5,
                 init: str = "hyperplanes", init_gain: float = 1.0, init_bias: float = 4.0,
                 seed: _checks.Seed = 0,
                 dtype: torch.dtype = torch.float64, device: torch.device | str | None = None, **kw) -> None:
        super().__init__(n_in, n_out, batch_size, dtype=dtype, device=device, **kw)
        if activation not in ACTIVATIONS:
            raise ConfigError("approximator.activation", activation, f"one of {list(ACTIVATIONS)}")
        if not _checks.is_integer(hidden, 1):
            raise ConfigError("approximator.hidden", hidden, "an integer >= 1")
        if not _checks.is_real(init_scale, lambda g: g >= 0):
            raise ConfigError("approximator.init_scale", init_scale, "a finite number >= 0")
        if init not in INITS:
            raise ConfigError("approximator.init", init, f"one of {list(INITS)}")
        if not _checks.is_real(init_gain, lambda g: g > 0):
            raise ConfigError("approximator.init_gain", init_gain, "a finite number > 0 (1/unit of X)")
        if not _checks.is_real(init_bias, lambda g: g >= 0):
            raise ConfigError("approximator.init_bias", init_bias, "a finite number >= 0 (pre-activation)")
        seed = _checks.seeds("approximator.seed", seed, batch_size, 2**64)
        self.activation, self.init = activation, init
        self._parameters_as_buffers(gamma_v=gamma_v, sigma_v=sigma_v)

        def draw(s: int) -> Tensor:
            g = torch.Generator().manual_seed(s)
            if init == "uniform":
                return (2.0 * torch.rand(n_in + 1, hidden, generator=g, dtype=torch.float64) - 1.0) * init_scale
            return hyperplane_init(n_in, hidden, float(init_gain), float(init_bias), g)

        if isinstance(seed, int):
            v0 = draw(seed)
        else:
            per_seed = {s: draw(s) for s in dict.fromkeys(seed)}
            v0 = torch.stack([per_seed[s] for s in seed])
        self.register_buffer("V_init", v0.to(device=device, dtype=dtype))
        # Large batches: stored batch-last ([n_in + 1, n_h, B] and [n_h, n_out, B] in memory) behind the [B, ...]
        # shapes, so that a compiled period's loops run along B, the contiguous dimension (_lowering.batch_last).
        self.register_buffer("V", batch_last(self.V_init.expand(batch_size, -1, -1)))
        self.register_buffer("W", batch_last(torch.zeros(batch_size, hidden, n_out, dtype=dtype, device=device)))

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, hidden: int = 8, **hyper: object) -> int:
        return (n_in + 1) * hidden + hidden * n_out  # V, W

    def _gains(self) -> dict[str, Tensor]:
        return {"W": self.gamma_w, "V": self.gamma_v}

    def _deviation(self, name: str, value: Tensor) -> Tensor:
        return value - self.V_init if name == "V" else value

    def _hidden(self, X: Tensor, V: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(Xb = [X; 1] [B, n_in + 1], a = V^T Xb, S(a), S'(a) [B, n_h]) at the hidden weights V."""
        xb = with_ones_column(X)  # [B, n_in + 1]
        a = small_sum(xb.unsqueeze(-1) * V, 1)  # V^T Xb (elementwise products: fusable, no batched GEMM)
        return (xb, a, *self._activation(a))

    def _activation(self, a: Tensor) -> tuple[Tensor, Tensor]:
        """(S(a), S'(a)), elementwise."""
        if self.activation == "sigmoid":
            S = torch.sigmoid(a)
            return S, S * (1.0 - S)
        S = torch.tanh(a)
        return S, 1.0 - S * S

    def output(self, weights: dict[str, Tensor], X: Tensor) -> Tensor:
        _, _, S, _ = self._hidden(X, weights["V"])
        return small_sum(S.unsqueeze(-1) * weights["W"], 1)

    def law(self, weights: dict[str, Tensor], X: Tensor, z: Tensor, dt: float, active: Tensor | None = None
            ) -> dict[str, Tensor]:
        W, V = weights["W"], weights["V"]
        xb, a, S, dS = self._hidden(X, V)
        kw = self._rate_scale(S, dt, self.gamma_w, active)
        kv = self._rate_scale(S, dt, self.gamma_v, active)
        wz = small_sum(W * z.unsqueeze(1), -1)  # W z
        return {"W": W + kw * ((S - dS * a).unsqueeze(-1) * z.unsqueeze(1) - self._leak(z, self.sigma_w) * W),
                "V": V + kv * (xb.unsqueeze(-1) * (dS * wz).unsqueeze(1) - self._leak(z, self.sigma_v) * V)}

    def robust(self, weights: dict[str, Tensor], X: Tensor, z: Tensor) -> Tensor:
        if not self.use_robust:
            return torch.zeros_like(z)
        xb, a, _, dS = self._hidden(X, weights["V"])
        sw = small_sum(small_sum((dS.unsqueeze(-1) * weights["W"]).pow(2), -1), 1)  # |S' W|_F^2
        gain = (small_sum(xb.pow(2), 1) * sw + small_sum((dS * a).pow(2), 1) + self.c0) / self.eta
        return z * gain.unsqueeze(-1)
