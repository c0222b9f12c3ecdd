"""Dynamic surface backstepping controller with adaptive neural approximators, batched (docs/controller.md).

Step 1 (flight-path mode): [gamma, chi] errors -> desired path rates -> nominal nonaffine inversion
(mu_d from the lift direction, alpha_d by Newton on the nominal lift) + N1 + r1 -> x_bar_2d, filtered
by tau2. Step 2: x_bar_3d = b1^-1 (-k2 z2 - f2,nom + x2d_dot - N2 - r2), filtered by tau3.
Step 3: u = u0 + b2,nom^-1 (-k3 z3 - f3,nom + x3d_dot - b1^T z2 - N3 - v3). A PI speed loop sets the
throttle through the nominal thrust and drag. The nominal model is the plant with nominal
parameters and every approximator adapts per environment.

The state and the inputs are named (:mod:`hsuav_torch.vehicle.state`), other vectors are computed as their columns
[B] and small matrices as their entries row by row (:func:`hsuav_torch.columns.rows`): every operation of the step
is then elementwise over the batch, which a compiled period fuses into few loops over B. Tensors [B, n] are formed
only where an approximator reads them and for the telemetry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, ClassVar, Mapping, NamedTuple, Protocol, Sequence

import torch
from torch import Tensor, nn

from .. import _checks
from .._checks import describe
from ..approximators import Approximator
from ..errors import ConfigError
from .._lowering import add_all, stack_columns
from ..columns import stack_rows
from ..vehicle.dynamics import WingedCone
from ..vehicle.actuators import surfaces_beyond
from ..vehicle.state import ControlInput, VehicleState, named
from ..vehicle.trim import TrimResult
from .filters import FirstOrderFilter, SecondOrderPrefilter

__all__ = ["DynamicSurfaceController", "ControllerState", "ControllerTelemetry", "ControllerParams", "LoopSettings", "LoopOptions", "FEATURES",
           "CONTROLLER_PARAMETERS", "LOOP_OUTPUTS", "b1_rows", "b1_inverse_rows", "matvec", "transpose", "solve3",
           "throttle_for_thrust_coefficient"]

Columns = tuple[Tensor, ...]  # a vector [B, n] as its n columns [B]
Rows = tuple[Columns, ...]  # a matrix [B, n, k] as its entries [B], row by row


def b1_rows(alpha: Tensor, beta: Tensor) -> Rows:
    """b1 with [alpha, beta, mu]_dot = f2 + b1 [p, q, r] (docs/controller.md#block-form; det = -1/cos beta), as its entries [B];
    alpha, beta: [B] (rad)."""
    sa, ca, sb, cb = torch.sin(alpha), torch.cos(alpha), torch.sin(beta), torch.cos(beta)
    tb, z, o = sb / cb, torch.zeros_like(alpha), torch.ones_like(alpha)
    return (-ca * tb, o, -sa * tb), (sa, z, -ca), (ca / cb, z, sa / cb)


def b1_inverse_rows(alpha: Tensor, beta: Tensor) -> Rows:
    """Closed-form inverse of b1 (:func:`b1_rows`), as its entries [B]."""
    sa, ca, sb, cb = torch.sin(alpha), torch.cos(alpha), torch.sin(beta), torch.cos(beta)
    z, o = torch.zeros_like(alpha), torch.ones_like(alpha)
    return (z, sa, ca * cb), (o, z, sb), (z, -ca, sa * cb)


def matvec(m: Rows, v: Sequence[Tensor]) -> Columns:
    """m v from the entries of m [B, n, k] and the columns of v [B, k]: the n columns [B] of the product."""
    return tuple(add_all(a * b for a, b in zip(row, v)) for row in m)


def transpose(m: Rows) -> Rows:
    """The entries of m^T, row by row."""
    return tuple(zip(*m))


def _cross(a: Columns, b: Columns) -> Columns:
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


def solve3(a: Rows, b: Sequence[Tensor]) -> Columns:
    """x with a x = b from the entries of a [B, 3, 3] and the columns of b [B, 3], in closed form (adjugate over
    determinant), and 0 where a is singular or not finite. Elementwise, so it fuses with the rest of the step (no
    batched LAPACK call)."""
    r0, r1, r2 = a
    c0, c1, c2 = _cross(r1, r2), _cross(r2, r0), _cross(r0, r1)  # the columns of adj(a)
    det = add_all(p * q for p, q in zip(r0, c0))
    safe = torch.where(det == 0, torch.ones_like(det), det)
    x = tuple((c0[i] * b[0] + c1[i] * b[1] + c2[i] * b[2]) / safe for i in range(3))
    ok = (det != 0) & torch.isfinite(add_all(x))
    zero = torch.zeros_like(det)
    return tuple(torch.where(ok, xi, zero) for xi in x)


def throttle_for_thrust_coefficient(ct: Tensor) -> Tensor:
    """Inverse of the Wang-Stengel C_T(phi) (:func:`~hsuav_torch.vehicle.propulsion.thrust_coefficient`)."""
    return torch.where(ct < 0.02576, ct / 0.02576, (ct - 0.0224) / 0.00336)


# Approximator input features: name -> f(context) [B]. Deviations from the nominal trim, in SI units. The context
# holds the measured state "x" (VehicleState), the deflections "u0" (ControlInput) and the errors "z1", "z2" as
# their columns [B].
FEATURES: dict[str, Callable[[dict], Tensor]] = {
    "alpha": lambda c: c["x"].alpha - c["trim_alpha"],
    "beta": lambda c: c["x"].beta,
    "mu": lambda c: c["x"].mu,
    "p": lambda c: c["x"].p,
    "q": lambda c: c["x"].q,
    "r": lambda c: c["x"].r,
    "V": lambda c: c["x"].V - c["trim_V"],
    "delta_e": lambda c: c["u0"].delta_e - c["trim_delta_e"],
    "delta_a": lambda c: c["u0"].delta_a,
    "delta_r": lambda c: c["u0"].delta_r,
    "z_gamma": lambda c: c["z1"][0],
    "z_chi": lambda c: c["z1"][1],
    "z_alpha": lambda c: c["z2"][0],
    "z_beta": lambda c: c["z2"][1],
    "z_mu": lambda c: c["z2"][2],
}


# The numbers of the controller that a run may vary per environment (tensors [B]: one compiled graph serves every
# value; a parameter grid sets them): name -> whether 0 is allowed (else > 0).
CONTROLLER_PARAMETERS = {"k1": False, "k2": False, "k3": False, "tau2": False, "tau3": False, "tau_delta": False,
                         "k_v": False, "k_vi": True, "prefilter_omega": False, "prefilter_zeta": False}


@dataclass
class ControllerParams:
    """Dynamic surface backstepping controller (docs/controller.md).

    Gains in 1/s; time constants in s. The paper's l1 = 11, l2 = 13 are read as k2, k3.
    """

    # The controller reads these from its tensors [B], never from here while it steps (a compiled period's
    # structure does not depend on them: :class:`hsuav_torch._lowering.PrecompiledStep`).
    _untraced: ClassVar[frozenset[str]] = frozenset(CONTROLLER_PARAMETERS)

    dt: float = 0.002  # controller period (s), a multiple of sim.dt
    k1: float = 0.5
    k2: float = 11.0
    k3: float = 13.0
    tau2: float = 0.02
    tau3: float = 0.02
    tau_delta: float = 2.0  # low-pass of the measured deflection in the alpha inversion
    k_v: float = 0.5  # speed loop P gain (1/s)
    k_vi: float = 0.05  # speed loop I gain (1/s^2)
    prefilter_omega: float = 2.0  # rad/s, second-order command prefilter
    prefilter_zeta: float = 1.0
    alpha_min_deg: float = -1.0  # clip of alpha_d: the trimmable range
    alpha_max_deg: float = 2.5
    mu_max_deg: float = 30.0
    newton_iterations: int = 3


class LoopSettings(Protocol):
    """What the controller reads of each backstepping step's approximator settings (e.g. the config's
    ``approximator.loop3``): the input features and their scales, and whether the weights adapt."""

    inputs: Sequence[str]  # names of FEATURES
    scales: Sequence[float]  # each feature is divided by its scale (SI units, rad) so that X is O(1)
    adapt: bool  # False: the weights stay at their initial values
    freeze_on_saturation: bool  # True: no adaptation in an environment while a surface command saturates


@dataclass(frozen=True)
class LoopOptions:
    """What the controller keeps of a loop's :class:`LoopSettings`: the fields it reads while it steps."""

    inputs: tuple[str, ...]
    scales: tuple[float, ...]
    adapt: bool
    freeze_on_saturation: bool

    @classmethod
    def of(cls, settings: LoopSettings) -> "LoopOptions":
        return cls(tuple(settings.inputs), tuple(float(v) for v in settings.scales), bool(settings.adapt),
                   bool(settings.freeze_on_saturation))


# Outputs of each backstepping step's approximator: loop1 -> (alpha_d, mu_d), loop2 -> x2, loop3 -> x3.
LOOP_OUTPUTS = {"loop1": 2, "loop2": 3, "loop3": 3}


class ControllerState(NamedTuple):
    """Everything of the controller that evolves from period to period, each entry [B] (a pytree: the closed loop
    carries it, a compiled period takes and returns it).

    ref, ref_rate : the command prefilter's reference and its rate (rad, rad/s), per commanded channel (alpha, beta,
        mu in attitude mode; gamma, chi in flight-path mode).
    x2d : step 2's filtered reference [alpha, beta, mu] (rad; flight-path mode, else empty: the prefilter's
        reference is x2d).  x3d : step 3's filtered reference [p, q, r] (rad/s).
    delta_bar : ControlInput, the low-passed measured deflections the alpha inversion reads (rad, -).
    alpha_d, mu_d : rad, step 1's inversion of the previous period (its fallback).  v_int : m, the speed error's
        integral.
    started : bool [], whether the DSC filters hold a state (else they start at this period's inputs).
    weights : loop -> the approximator's adapted tensors (name -> tensor [B, ...]), as its ``law`` takes them.
    """

    ref: Columns
    ref_rate: Columns
    x2d: Columns
    x3d: Columns
    delta_bar: ControlInput
    alpha_d: Tensor
    mu_d: Tensor
    v_int: Tensor
    started: Tensor
    weights: dict[str, dict[str, Tensor]]


class ControllerTelemetry(NamedTuple):
    """What one controller period reports, each [B, n] (angles rad, rates rad/s): the loop's signals, the terms of its
    nominal model and the approximators' inputs and outputs. Step 1's entries are None in attitude mode.

    x2d, x2d_dot : step 2's reference [alpha, beta, mu] and its rate.  z2 : step 2's error.
    x3d : step 3's reference [p, q, r].  z3 : step 3's error.
    N2, r2, N3, v3 : the approximators' outputs and robust terms of steps 2 and 3.
    saturated : bool [B], a surface command beyond the position limit.
    b2 : [B, 3, 3], the nominal control effectiveness (rows p, q, r; columns delta_e, delta_a, delta_r).
    f2_nom, f3_nom : the nominal model's f2 = x2_dot - b1 x3 and f3 = x3_dot at the measurement.
    du : [B, 3] rad, the surface increments over the measured deflections.  X2, X3 : the approximators' scaled inputs.
    ref1, ref1_dot, z1 : step 1's prefiltered reference [gamma, chi], its rate and the error.  N1, r1, X1 : its
        approximator's output, robust term and inputs.  x2_bar : step 2's reference before its filter.
    """

    x2d: Tensor
    x2d_dot: Tensor
    z2: Tensor
    x3d: Tensor
    z3: Tensor
    N2: Tensor
    r2: Tensor
    N3: Tensor
    v3: Tensor
    saturated: Tensor
    b2: Tensor
    f2_nom: Tensor
    f3_nom: Tensor
    du: Tensor
    X2: Tensor
    X3: Tensor
    ref1: Tensor | None = None
    ref1_dot: Tensor | None = None
    z1: Tensor | None = None
    N1: Tensor | None = None
    r1: Tensor | None = None
    X1: Tensor | None = None
    x2_bar: Tensor | None = None


class DynamicSurfaceController(nn.Module):
    """The paper's controller for a batch of B environments.

    Parameters
    ----------
    model : WingedCone with nominal parameters (multipliers 1) and batch B: what the controller knows.
    cfg : ControllerParams (gains, time constants, limits).
    loops : dict loop1/loop2/loop3 -> LoopSettings: each loop's input features and scales, and whether its
        approximator adapts (``adapt``, ``freeze_on_saturation``).
    trim : TrimResult of the nominal vehicle (B = 1) at the scenario's flight condition.
    max_deflection : rad, actuator position limit (for the saturation mask).
    approximators : dict loop1/loop2/loop3 -> Approximator with batch B (n_in = the loop's inputs, n_out =
        :data:`LOOP_OUTPUTS`), built by the caller (:func:`hsuav_torch.experiment.instantiate.build_approximators`).
    mode : ``"attitude"`` (commands [alpha, beta, mu]) or ``"flight_path"`` (commands [gamma, chi]).
    parameters : optional per-environment values [B] (or [] tensors) that replace the config's numbers, keyed by
        the names of :data:`CONTROLLER_PARAMETERS`, e.g. the points of a parameter grid. Every one of these numbers
        is a tensor [B] either way (buffers), so a compiled period reads them as inputs and serves every value with
        one graph.

    :meth:`initial_state` gives the controller's state (:class:`ControllerState`) at the initial measurement;
    :meth:`step` maps it over one controller period, a pure function (the approximators' weights are carried in
    the state; :meth:`load_weights` writes them back into the modules).
    """

    def __init__(self, model: WingedCone, cfg: ControllerParams, loops: Mapping[str, LoopSettings],
                 trim: TrimResult, max_deflection: float, approximators: Mapping[str, Approximator],
                 mode: str = "attitude", parameters: Mapping[str, Tensor] | None = None) -> None:
        super().__init__()
        self.model, self.cfg = model, cfg
        B, dt, dev = model.batch_size, model.dtype, model.device
        parameters = dict(parameters or {})
        for key in parameters:
            if key not in CONTROLLER_PARAMETERS:
                raise ConfigError(f"controller.{key}", describe(parameters[key]),
                                  f"a per-environment controller parameter, one of {sorted(CONTROLLER_PARAMETERS)}")
        for name, zero_ok in CONTROLLER_PARAMETERS.items():
            value = parameters.get(name, getattr(cfg, name))
            self.register_buffer(name, _checks.batch_parameter(f"controller.{name}", value, B, dt, dev, zero_ok))
        self.loop_cfg = {k: LoopOptions.of(c) for k, c in loops.items()}
        if set(approximators) != set(LOOP_OUTPUTS):
            raise ValueError(f"approximators for {sorted(approximators)}: expected one per loop {list(LOOP_OUTPUTS)}")
        for loop, a in approximators.items():
            if a.batch_size != B or a.n_in != len(loops[loop].inputs) or a.n_out != LOOP_OUTPUTS[loop]:
                raise ValueError(f"{loop}'s approximator is ({a.n_in} -> {a.n_out}, B = {a.batch_size}); expected "
                                 f"({len(loops[loop].inputs)} -> {LOOP_OUTPUTS[loop]}, B = {B})")
        self.approx = nn.ModuleDict(dict(approximators))
        self._scales = {k: torch.tensor(list(c.scales), dtype=dt, device=dev) for k, c in loops.items()}
        self.max_deflection = float(max_deflection)
        self.ctx = {"trim_alpha": trim.alpha.to(dev, dt), "trim_V": trim.x[:, 3].to(dev, dt),
                    "trim_delta_e": trim.u[:, 0].to(dev, dt)}
        if mode not in ("attitude", "flight_path"):
            raise ValueError(f"controller mode {mode!r}: expected 'attitude' or 'flight_path'")
        self.flight_path = mode == "flight_path"
        self.discretise()

    def discretise(self) -> None:
        """The command prefilter, the DSC filters (tau2, tau3) and the deflection low-pass (tau_delta) discretised for
        the period ``cfg.dt`` from the parameters' current values (their tensors [B])."""
        dt = self.cfg.dt
        self.prefilter = SecondOrderPrefilter(self.prefilter_omega, self.prefilter_zeta, dt)
        self.filter2, self.filter3 = FirstOrderFilter(self.tau2, dt), FirstOrderFilter(self.tau3, dt)
        self.delta_bar = FirstOrderFilter(self.tau_delta, dt)

    def model_terms(self, x: VehicleState, u0: ControlInput) -> tuple[dict[str, Tensor], VehicleState, Rows]:
        """Nominal forces and moments, the state derivative and the entries [B] of b2 (rows p, q, r; columns
        delta_e, delta_a, delta_r) at (x, u0)."""
        fm = self.model.forces_moments(x, u0)
        return fm, self.model.derivatives_from_forces(x, fm), self.model.control_effectiveness_rows(x, u0)

    # --- setup --------------------------------------------------------------------------------------
    def initial_state(self, x: Tensor | VehicleState, u0: Tensor | ControlInput) -> ControllerState:
        """The controller's state at the measured state x ([B, 12] or named) and deflections u0 ([B, 4] or named):
        references at rest there, the DSC filters to start at their first inputs, the speed integral at 0 and the
        approximators' weights as their buffers hold them (copies). Also discretises the filters again
        (:meth:`discretise`), from the parameters' current values (a run that sets them in place, e.g. to
        differentiate with respect to them, does so before)."""
        x, u0 = named(VehicleState, x), named(ControlInput, u0)
        self.discretise()
        ref = (x.gamma, x.chi) if self.flight_path else (x.alpha, x.beta, x.mu)
        zeros = lambda n: tuple(torch.zeros_like(x.h) for _ in range(n))  # noqa: E731 - n fresh [B] tensors
        own = lambda cols: tuple(c.clone() for c in cols)  # noqa: E731 - fresh [B] tensors, not views of x
        return ControllerState(
            ref=own(ref), ref_rate=zeros(len(ref)), x2d=zeros(3) if self.flight_path else (), x3d=zeros(3),
            delta_bar=ControlInput(*own(u0)), alpha_d=x.alpha.clone(), mu_d=x.mu.clone(), v_int=zeros(1)[0],
            started=torch.zeros((), dtype=torch.bool, device=x.h.device),
            weights={loop: {k: w.clone(memory_format=torch.preserve_format) for k, w in a.adapted().items()}
                     for loop, a in self.approx.items()})

    def features(self, loop: str, ctx: dict) -> Tensor:
        """Scaled approximator input X [B, n_in] of ``loop``."""
        cols = [FEATURES[name](ctx) for name in self.loop_cfg[loop].inputs]
        return stack_columns(cols) / self._scales[loop]

    # --- the control law -------------------------------------------------------------------------------
    def _inversion(self, x: VehicleState, a: Columns, fm: dict[str, Tensor], u_bar: ControlInput,
                   previous: ControllerState) -> tuple[Tensor, Tensor]:
        """Nominal nonaffine inversion: desired path rates a (2 columns [B]) -> (alpha_d, mu_d) [B] (docs/controller.md#step-1-flight-path),
        from the previous period's (``previous``) where it is undefined."""
        m, g, V, gam = self.model.mass, self.model.gravity, x.V, x.gamma
        y1 = m * V * a[0] + m * g * torch.cos(gam)
        y2 = m * V * torch.cos(gam) * a[1]
        mu_max = math.radians(self.cfg.mu_max_deg)
        small = y1.abs() < 1e-3 * m * g  # near A -> 0 the bank is undefined: hold it
        mu_d = torch.where(small, previous.mu_d, torch.atan(y2 / torch.where(small, torch.ones_like(y1), y1)))
        mu_d = mu_d.clamp(-mu_max, mu_max)
        lift_needed = y1 / torch.cos(mu_d)  # signed: negative lift is allowed
        qs, thrust, mach = fm["qbar"] * self.model.s_ref, fm["T"], fm["mach"]
        alpha = previous.alpha_d
        for _ in range(self.cfg.newton_iterations):
            cl, dcl = self.model.lift_coefficient(alpha, mach, u_bar)
            f = qs * cl + thrust * torch.sin(alpha) - lift_needed
            df = qs * dcl + thrust * torch.cos(alpha)
            alpha = alpha - f / torch.where(df.abs() > 1e-9, df, torch.ones_like(df))
        cl, _ = self.model.lift_coefficient(alpha, mach, u_bar)
        resid = (qs * cl + thrust * torch.sin(alpha) - lift_needed).abs()
        ok = torch.isfinite(alpha) & (resid < 1e-6 * m * g + 1e-3 * lift_needed.abs())
        alpha = torch.where(ok, alpha, previous.alpha_d)  # fall back to the previous value
        alpha = alpha.clamp(math.radians(self.cfg.alpha_min_deg), math.radians(self.cfg.alpha_max_deg))
        return alpha, mu_d

    def step(self, state: ControllerState, x: Tensor | VehicleState, u0: Tensor | ControlInput,
             cmd: dict[str, Tensor]) -> tuple[ControllerState, ControlInput, ControllerTelemetry]:
        """One controller period of ``cfg.dt``, a pure function of its arguments (and of the parameters).

        Parameters
        ----------
        state : ControllerState, the controller's state at the start of the period (:meth:`initial_state`, or what
            the previous period returned).
        x : measured state ([B, 12] or named).  u0 : measured actuator outputs ([B, 4] or named).
        cmd : dict with ``x2c`` [B, 3] (alpha, beta, mu commands, rad; attitude mode) or ``x1c`` [B, 2]
            (gamma, chi, rad) and ``beta_c`` [B] (flight-path mode), and ``V_c`` [B] (m/s).

        Returns
        -------
        state : ControllerState at the end of the period (filters, references, integral and weights advanced).
        u_cmd : ControlInput, actuator commands [de, da, dr (rad), phi], each [B].
        telemetry : ControllerTelemetry, the loop's signals.
        """
        model, dt, weights = self.model, self.cfg.dt, dict(state.weights)
        xc, uc = named(VehicleState, x), named(ControlInput, u0)
        x2, x3 = (xc.alpha, xc.beta, xc.mu), (xc.p, xc.q, xc.r)
        fm, dx, b2 = self.model_terms(xc, uc)
        b1 = b1_rows(xc.alpha, xc.beta)
        u_bar = state.delta_bar
        ctx = {**self.ctx, "x": xc, "u0": uc, "z1": (torch.zeros_like(xc.h),) * 2}
        tel: dict[str, Tensor] = {}  # step 1's entries of the telemetry
        alpha_d, mu_d, x2d_next = state.alpha_d, state.mu_d, ()
        if self.flight_path:
            ref1, ref1_dot = state.ref, state.ref_rate
            z1 = (xc.gamma - ref1[0], torch.remainder(xc.chi - ref1[1] + math.pi, 2 * math.pi) - math.pi)
            ctx["z1"] = z1
            a = tuple(rd - self.k1 * z for rd, z in zip(ref1_dot, z1))
            alpha_d, mu_d = self._inversion(xc, a, fm, u_bar, state)
            X1, z1_t = self.features("loop1", ctx), stack_columns(z1)
            minus_z1 = -z1_t
            approx1, w1 = self.approx["loop1"], weights["loop1"]
            n1 = approx1.output(w1, X1)
            r1 = approx1.robust(w1, X1, minus_z1)  # eq. 15: r1 = -z1 (...)/eta
            x2_bar = (alpha_d + n1[:, 0] + r1[:, 0], cmd["beta_c"], mu_d + n1[:, 1] + r1[:, 1])
            x2d = _started(state, state.x2d, x2_bar)
            x2d_dot = self.filter2.rate(x2d, x2_bar)
            x2d_next = self.filter2.step(x2d, x2_bar)
            tel.update(ref1=torch.stack(ref1, -1), ref1_dot=torch.stack(ref1_dot, -1), z1=z1_t, N1=n1, r1=r1, X1=X1,
                       x2_bar=torch.stack(x2_bar, -1))
            if self.loop_cfg["loop1"].adapt:
                weights["loop1"] = approx1.law(w1, X1, minus_z1, dt)  # eq. 16: W1_dot = Gamma (-S z1 - sigma W1)
        else:
            x2d, x2d_dot = state.ref, state.ref_rate
        z2 = tuple(a - b for a, b in zip(x2, x2d))
        ctx["z2"] = z2
        f2 = tuple(d - bx for d, bx in zip((dx.alpha, dx.beta, dx.mu), matvec(b1, x3)))
        X2, z2_t = self.features("loop2", ctx), stack_columns(z2)
        approx2, w2 = self.approx["loop2"], weights["loop2"]
        n2, r2 = approx2.output(w2, X2), approx2.robust(w2, X2, z2_t)
        x3_bar = matvec(b1_inverse_rows(xc.alpha, xc.beta), tuple(
            -self.k2 * z - f + xd - n - r for z, f, xd, n, r in zip(z2, f2, x2d_dot, n2.unbind(-1), r2.unbind(-1))))
        x3d = _started(state, state.x3d, x3_bar)
        x3d_dot = self.filter3.rate(x3d, x3_bar)
        z3 = tuple(a - b for a, b in zip(x3, x3d))
        X3, z3_t = self.features("loop3", ctx), stack_columns(z3)
        approx3, w3 = self.approx["loop3"], weights["loop3"]
        n3, v3 = approx3.output(w3, X3), approx3.robust(w3, X3, z3_t)
        rhs = tuple(-self.k3 * z - d + xd - bz - n - v for z, d, xd, bz, n, v in zip(
            z3, (dx.p, dx.q, dx.r), x3d_dot, matvec(transpose(b1), z2), n3.unbind(-1), v3.unbind(-1)))
        du = solve3(b2, rhs)  # the surface increments over the measured deflections u0
        surfaces = tuple(u + d for u, d in zip(uc[:3], du))
        # Speed: PI through the nominal thrust and drag, V_dot = (T cos a cos b - D)/m - g sin gamma.
        zv = xc.V - cmd["V_c"]
        v_dot_d = -self.k_v * zv - self.k_vi * state.v_int
        thrust_d = (fm["D"] + model.mass * (v_dot_d + model.gravity * torch.sin(xc.gamma))) / (
            torch.cos(xc.alpha) * torch.cos(xc.beta))
        phi_c = throttle_for_thrust_coefficient(thrust_d / (fm["qbar"] * model.s_ref))
        u_cmd = ControlInput(*surfaces, phi_c)
        # Adaptation, frozen per environment while a surface saturates if so configured.
        sat = self._saturated(surfaces)
        for loop, X, z in (("loop2", X2, z2_t), ("loop3", X3, z3_t)):
            if not self.loop_cfg[loop].adapt:
                continue  # adaptation off: the approximator stays at its initial weights
            active = ~sat if self.loop_cfg[loop].freeze_on_saturation else None
            weights[loop] = self.approx[loop].law(weights[loop], X, z, dt, active)
        # The filters and the integrator over the period.
        c = cmd["x1c"] if self.flight_path else cmd["x2c"]
        ref, ref_rate = self.prefilter.step(state.ref, state.ref_rate, c.unbind(-1))
        nxt = ControllerState(ref=ref, ref_rate=ref_rate, x2d=x2d_next, x3d=self.filter3.step(x3d, x3_bar),
                              delta_bar=self.delta_bar.step(state.delta_bar, uc), alpha_d=alpha_d, mu_d=mu_d,
                              v_int=state.v_int + zv * dt, started=torch.ones_like(state.started), weights=weights)
        return nxt, u_cmd, ControllerTelemetry(
            x2d=torch.stack(x2d, -1), x2d_dot=torch.stack(x2d_dot, -1), z2=z2_t, x3d=torch.stack(x3d, -1), z3=z3_t,
            N2=n2, r2=r2, N3=n3, v3=v3, saturated=sat, b2=stack_rows(b2), f2_nom=torch.stack(f2, -1),
            f3_nom=torch.stack((dx.p, dx.q, dx.r), -1), du=torch.stack(du, -1), X2=X2, X3=X3, **tel)

    def _saturated(self, surfaces: Sequence[Tensor]) -> Tensor:
        """Bool [B]: any physical surface command beyond the position limit (commands as columns [B])."""
        left, right, rudder = surfaces_beyond(surfaces, self.max_deflection).unbind(-1)
        return left | right | rudder

    def lyapunov(self, tel: ControllerTelemetry, state: ControllerState) -> Tensor:
        """Composite Lyapunov value [B]: 1/2 (|z1|^2 + |z2|^2 + |z3|^2) + sum 1/2 tr(W^T Gamma^-1 W), from a period's
        telemetry and the weights of ``state``."""
        v = 0.5 * (tel.z2.pow(2).sum(-1) + tel.z3.pow(2).sum(-1))
        if tel.z1 is not None:
            v = v + 0.5 * tel.z1.pow(2).sum(-1)
        for loop, a in self.approx.items():
            v = v + a.lyapunov_weights(state.weights[loop])
        return v

    @staticmethod
    def attitude_drift(x: VehicleState, dx: VehicleState) -> Tensor:
        """f2 = [alpha, beta, mu]_dot - b1 [p, q, r] [B, 3] (rad/s) of the state derivative ``dx`` at the state ``x``:
        what step 2's error dynamics see besides the rates (the controller's ``f2_nom`` for the nominal model)."""
        rates = matvec(b1_rows(x.alpha, x.beta), (x.p, x.q, x.r))
        return torch.stack([d - bx for d, bx in zip((dx.alpha, dx.beta, dx.mu), rates)], -1)

    def load_weights(self, state: ControllerState) -> None:
        """Copy the weights of ``state`` into the approximators' buffers (a run's weights, for ``state_dict`` and
        what reads the modules after it)."""
        for loop, a in self.approx.items():
            a.load_adapted(state.weights[loop])


def _started(state: ControllerState, x: Columns, u: Columns) -> Columns:
    """A DSC filter's state for this period: ``x``, or its first input ``u`` in the first period (x_d(0) = x_bar_d(0),
    the paper's eqs. 11 and 18; ``state.started`` is a tensor, so that the first period is the same graph)."""
    return tuple(torch.where(state.started, a, b) for a, b in zip(x, u))
