"""The approximator contract: per-environment weights tuned by closed-form adaptive laws, never by SGD."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .. import _checks
from .._checks import Parameter
from ..errors import ConfigError
from .._lowering import small_sum

__all__ = ["Approximator", "MODIFICATIONS", "APPROXIMATOR_PARAMETERS"]

MODIFICATIONS = ("sigma", "e", "none")
# The numbers of an approximator that a run may vary per environment (buffers [B]: one compiled graph serves every
# value; a parameter grid sets them): name -> whether 0 is allowed (else > 0). Each class takes those it names.
APPROXIMATOR_PARAMETERS = {"gamma_w": False, "gamma_v": False, "gamma_c": False, "gamma_s": False, "eta": False,
                           "sigma_w": True, "sigma_v": True, "sigma_c": True, "sigma_s": True, "c0": True}


class Approximator(nn.Module):
    """Base class of the neural approximators N(X) of the backstepping steps.

    Every weight is a buffer with a leading batch dimension (one set per environment, so each
    Monte-Carlo sample adapts on its own). A subclass writes three pure functions of the adapted weights
    (name -> tensor, :meth:`adapted`): ``output`` evaluates N(X), ``robust`` the matching robust term, and ``law``
    is the closed-form adaptive law over one controller period, from the weights to their new values. The closed
    loop carries the weights from period to period and passes them in and out explicitly
    (:class:`~hsuav_torch.control.dsc.ControllerState`); ``forward(X)`` is ``output`` at the buffers (so
    ``torch.func.functional_call(net, weights, (X,))`` evaluates N(X) at any weights), ``adapt`` applies ``law`` to
    the buffers in place and :meth:`load_adapted` writes a run's weights back. No optimizer ever touches the weights: a run is simulated without autograd
    (``torch.inference_mode``), and where a gradient of a closed-loop cost with respect to the gains is
    taken (an analysis, with autograd on) it flows through the laws as the closed loop runs them. The laws are written for error dynamics
    ``z_dot = -k z + Delta(X) - N(X) - v + ...`` (docs/controller.md#adaptive-laws): N approximates Delta.

    State beyond the weights: a scheme that carries per-environment state other than its weights from period to
    period (the history stack of concurrent learning, :class:`~hsuav_torch.approximators.concurrent.ConcurrentRBF`)
    names those buffers in :meth:`_carried_state`. :meth:`adapted` then lists the weights and that state, ``law``
    returns the new values of all of them, and the closed loop carries, logs and writes back (``state_dict``) the
    lot as it does the weights, eager and compiled alike; ``_gains()`` still lists only the weights that have a
    gain, so :meth:`weight_norms` and :meth:`lyapunov_weights` read the weights alone.

    Parameters
    ----------
    n_in, n_out : int, input and output sizes (X: [B, n_in], N and z: [B, n_out]). From 256 environments on, the
        controller passes X and z stored with B innermost in memory (``X.stride() == (1, B)``, like the MLP's
        weights: ``hsuav_torch._lowering.stack_columns``): a subclass reshapes rather than views them.
    batch_size : int, B.
    gamma_w : float or Tensor [B], adaptation gain of the output weights W (Gamma_w = gamma_w I).
    sigma_w : float or Tensor [B], leakage of W (sigma- or e-modification).
    modification : ``"sigma"`` (W_dot += -Gamma sigma W), ``"e"`` (-Gamma sigma |z| W) or ``"none"``.
    normalize : bool, divide the gains by 1 + |S|^2 (normalised adaptation).
    eta : float or Tensor [B], robust-term gain divisor (v = z (...)/eta).
    c0 : float or Tensor [B], the constant of the robust term (1/2 in steps 1-2, 2 in step 3, docs/controller.md#robust-terms).
    The gains, leakages, eta and c0 are stored as buffers [B] (one value per environment, e.g. the points of a
    parameter grid), so that a compiled period reads them as inputs: a new value needs no new graph.
    robust : bool, include the robust term (an ablation switch).
    dtype : torch.float32 or torch.float64.  device : torch.device, str or None (CPU).
    """

    def __init__(self, n_in: int, n_out: int, batch_size: int, gamma_w: Parameter = 10.0, sigma_w: Parameter = 0.01,
                 modification: str = "sigma", normalize: bool = False, eta: Parameter = 1.0, c0: Parameter = 0.5,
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
        self.n_in, self.n_out, self.batch_size = n_in, n_out, batch_size
        self.modification, self.normalize, self.use_robust = modification, bool(normalize), bool(robust)
        self._parameters_as_buffers(gamma_w=gamma_w, eta=eta, sigma_w=sigma_w, c0=c0)

    def _parameters_as_buffers(self, **values: Parameter) -> None:
        """Register gains and leakages (names of :data:`APPROXIMATOR_PARAMETERS`) as buffers [B] (a number: every
        environment; a tensor [B]: one per environment), checked as the table says (> 0, or >= 0). As tensors, a
        compiled period reads them as inputs, so one graph serves every value."""
        for key, v in values.items():
            self.register_buffer(key, _checks.batch_parameter(f"approximator.{key}", v, self.batch_size, self.dtype,
                                                              self.device, APPROXIMATOR_PARAMETERS[key]))

    # --- the contract -----------------------------------------------------------------------------
    def output(self, weights: dict[str, Tensor], X: Tensor) -> Tensor:  # pragma: no cover - abstract
        """N(X) [B, n_out] for inputs X [B, n_in] at the adapted ``weights`` (:meth:`adapted`). Pure."""
        raise NotImplementedError

    def forward(self, X: Tensor) -> Tensor:
        """N(X): [B, n_in] -> [B, n_out], at the weights in the buffers."""
        return self.output(self.adapted(), X)

    def law(self, weights: dict[str, Tensor], X: Tensor, z: Tensor, dt: float, active: Tensor | None = None
            ) -> dict[str, Tensor]:  # pragma: no cover - abstract
        """The adaptive law: the weights after ``dt`` (s) from ``weights`` (every adapted buffer, :meth:`adapted`),
        inputs X [B, n_in] and error z [B, n_out]; ``active`` [B] bool keeps the others' weights. Pure: no input
        and no buffer is changed."""
        raise NotImplementedError

    def adapted(self) -> dict[str, Tensor]:
        """The adapted weights and carried state, name -> buffer (the names of ``_gains()``, then those of
        :meth:`_carried_state`), as :meth:`law` takes and returns them."""
        return {name: getattr(self, name) for name in (*self._gains(), *self._carried_state())}

    def adapt(self, X: Tensor, z: Tensor, dt: float, active: Tensor | None = None) -> None:
        """Advance the weights by ``dt`` (s) with :meth:`law`, in place (the buffers keep their storage)."""
        self.load_adapted(self.law(self.adapted(), X, z, dt, active))

    def load_adapted(self, weights: dict[str, Tensor]) -> None:
        """Copy ``weights`` (adapted tensors by name, as :meth:`law` returns them) into the buffers, in place."""
        for name, w in weights.items():
            getattr(self, name).copy_(w)

    def robust(self, weights: dict[str, Tensor], X: Tensor, z: Tensor) -> Tensor:  # pragma: no cover - abstract
        """Robust term v [B, n_out] for inputs X [B, n_in] and error z [B, n_out] at the adapted ``weights``. Pure."""
        raise NotImplementedError

    def weight_norms(self, weights: dict[str, Tensor] | None = None) -> dict[str, Tensor]:
        """Frobenius norm [B] of each adapted weight tensor (centres and widths: of their change), of ``weights``
        (default: the buffers)."""
        weights = self.adapted() if weights is None else weights
        return {name: self._deviation(name, weights[name]).flatten(1).norm(dim=1) for name in self._gains()}

    def lyapunov_weights(self, weights: dict[str, Tensor] | None = None) -> Tensor:
        """1/2 sum tr(W^T Gamma^-1 W) [B] over the adapted tensors ``weights`` (default: the buffers), with W* = 0
        (centres, widths: their initial values) as the reference, since the ideal weights are unknown."""
        weights = self.adapted() if weights is None else weights
        total = torch.zeros(self.batch_size, device=self.device, dtype=self.dtype)
        for name, gain in self._gains().items():
            total = total + 0.5 * self._deviation(name, weights[name]).flatten(1).pow(2).sum(1) / gain
        return total

    def adaptation_gains(self) -> dict[str, Tensor]:
        """Adapted weight name -> its adaptation gain [B] (a subclass says which in ``_gains``)."""
        return self._gains()

    def deviation(self, name: str, value: Tensor) -> Tensor:
        """``value`` of the adapted tensor ``name`` from its reference: itself for weights (W* = 0), the change from
        the initial values for centres and widths (a subclass says how in ``_deviation``)."""
        return self._deviation(name, value)

    @classmethod
    def state_elements(cls, n_in: int, n_out: int, **hyper: object) -> int:
        """Numbers of adapted state per environment that ``cls(n_in, n_out, B, **hyper)`` would hold, computed without
        building it (the run's memory estimate, :mod:`hsuav_torch.experiment.budget`)."""
        return 0

    # --- helpers for subclasses -------------------------------------------------------------------
    def _gains(self) -> dict[str, Tensor]:
        """Adapted buffer name -> its adaptation gain [B]."""
        return {}

    def _carried_state(self) -> tuple[str, ...]:
        """Names of the buffers [B, rows, cols] other than the weights that :meth:`law` advances and the closed loop
        carries from period to period (none by default)."""
        return ()

    def _deviation(self, name: str, value: Tensor) -> Tensor:
        """``value`` of the adapted tensor ``name`` from its reference (W* = 0; centres and widths: their initial
        values)."""
        return value

    def _leak(self, z: Tensor, sigma: Tensor) -> Tensor:
        """Leakage factor [B, 1, 1] of the modification for the leakage ``sigma`` [B]: sigma, sigma |z| or 0."""
        if self.modification == "sigma":
            return sigma.view(-1, 1, 1)
        if self.modification == "e":
            return (sigma * z.norm(dim=-1)).view(-1, 1, 1)
        return torch.zeros((z.shape[0], 1, 1), dtype=z.dtype, device=z.device)

    def _rate_scale(self, s: Tensor, dt: float, gain: Tensor, active: Tensor | None) -> Tensor:
        """gain [B] * dt per environment [B, 1, 1], normalised by 1 + |s|^2 and zeroed where not ``active``."""
        k = (gain * dt).view(-1, 1, 1)
        if self.normalize:
            k = k / (1.0 + small_sum(s.flatten(1).pow(2), 1)).view(-1, 1, 1)
        if active is not None:
            k = k * active.to(s.dtype).view(-1, 1, 1)
        return k

    def _robust_gain(self) -> Tensor:
        """c0 / eta [B, 1]: the robust term of the approximators whose v = z c0 / eta."""
        return (self.c0 / self.eta).unsqueeze(-1)
