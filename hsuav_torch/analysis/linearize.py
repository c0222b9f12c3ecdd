"""Linearisation of the winged-cone plant about a trim point, per environment, by forward-mode autodiff.

``dx/dt = f(x, u)`` and the outputs ``y = g(x, u)`` are differentiated with :func:`torch.func.jacfwd` at an
operating point (x0, u0) of every environment at once:

    A = df/dx [B, 12, 12],  B = df/du [B, 12, 4],  C = dg/dx [B, p, 12],  D = dg/du [B, p, 4]

so that ``d(dx)/dt = A dx + B du`` and ``dy = C dx + D du`` to first order. No finite differences are taken
anywhere (tests/test_linearize.py checks the result against central differences of the plant and of an
independent body-axis formulation).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import torch
from torch import Tensor

from .. import _checks
from ..errors import ArgumentError, ConfigError, LinearizationError, MissingDependencyError, TrimError
from ..vehicle import aero as _aero
from ..vehicle.atmosphere import atmosphere
from ..vehicle.dynamics import WingedCone, mix_elevons
from ..vehicle.state import INPUT_NAMES, STATE_NAMES, ControlInput, VehicleState, named, stacked
from ..vehicle.trim import TrimResult, trim

__all__ = ["linearize", "LinearModel", "OUTPUTS", "NEUTRAL_STATES", "LinearizationError",
           "MissingDependencyError", "import_control"]

OutputFn = Callable[[WingedCone, VehicleState, ControlInput], Tensor]

# States that nothing else depends on (flat Earth, heading-independent aerodynamics): their columns of A are zero
# outside their own rows, so they add eigenvalues 0 (a Jordan block: xN, xE integrate chi) and no dynamics.
NEUTRAL_STATES = ("x_north", "x_east", "chi")


def import_control(needed_by: str):
    """The ``control`` module (python-control), or :class:`MissingDependencyError` saying how to install it."""
    try:
        import control
    except ImportError as err:
        raise MissingDependencyError("control", needed_by, "analysis") from err
    return control


def _mach(plant: WingedCone, x: VehicleState, u: ControlInput) -> Tensor:
    return x.V / atmosphere(x.h, check=False)["speed_of_sound"]


def _qbar(plant: WingedCone, x: VehicleState, u: ControlInput) -> Tensor:
    return 0.5 * atmosphere(x.h, check=False)["density"] * x.V * x.V


def _n_z(plant: WingedCone, x: VehicleState, u: ControlInput) -> Tensor:
    fm = plant.forces_moments(x, u)
    return (fm["L"] + fm["T"] * torch.sin(x.alpha)) / (plant.mass * plant.gravity)


def _n_y(plant: WingedCone, x: VehicleState, u: ControlInput) -> Tensor:
    fm = plant.forces_moments(x, u)
    return (fm["C"] - fm["T"] * torch.cos(x.alpha) * torch.sin(x.beta)) / (plant.mass * plant.gravity)


# Derived outputs by name (each state name is an output too: its row of C is a unit vector, D = 0).
OUTPUTS: dict[str, OutputFn] = {
    "mach": _mach,  # Mach number (-)
    "qbar": _qbar,  # dynamic pressure (Pa)
    "n_z": _n_z,  # load factor along the wind-axis lift direction, (L + T sin alpha)/(m g) (-); 1 in level flight
    "n_y": _n_y,  # side load factor, (C - T cos alpha sin beta)/(m g) (-)
}


@dataclass(frozen=True)
class LinearModel:
    """The plant linearised about an operating point, one model per environment (float64).

    Attributes
    ----------
    A : Tensor [B, n, n], s^-1 (in the units of the states: m, m/s, rad, rad/s)
    B : Tensor [B, n, m]        C : Tensor [B, p, n]        D : Tensor [B, p, m]
    x0 : Tensor [B, n], the operating state.  u0 : Tensor [B, m], the operating input.
    y0 : Tensor [B, p], the outputs there.
    xdot0 : Tensor [B, n], dx/dt at the point: zero at a trim except the positions (xN, xE move at V cos gamma),
        the heading in a turn (chi_dot = turn rate) and h in a climb (V sin gamma).
    state_names, input_names, output_names : the names of the rows and columns.
    condition : dict, how the point was obtained (``mach``, ``altitude`` m, ``gamma``, ``bank`` rad; empty for a
        point given explicitly).
    """

    A: Tensor
    B: Tensor
    C: Tensor
    D: Tensor
    x0: Tensor
    u0: Tensor
    y0: Tensor
    xdot0: Tensor
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    condition: dict = field(default_factory=dict)

    @property
    def batch_size(self) -> int:
        """The number of environments B."""
        return self.A.shape[0]

    def eigenvalues(self) -> Tensor:
        """The eigenvalues of A [B, n] (complex128, s^-1), as LAPACK returns them (conjugate pairs adjacent)."""
        return torch.linalg.eigvals(self.A)

    def reduced(self, states: Sequence[str] | None = None, tol: float = 1e-9) -> "LinearModel":
        """The model on the subset ``states`` of its states (default: all but :data:`NEUTRAL_STATES`).

        The reduction is exact only if no kept state (and no output) depends on a dropped one; it checks that the
        dropped columns of A and C vanish on the kept rows (to ``tol`` relative to the largest entry of each row)
        and raises :class:`LinearizationError` naming the coupling otherwise. An output that is itself a dropped
        state is dropped with it.
        """
        if states is None:
            states = [s for s in self.state_names if s not in NEUTRAL_STATES]
        unknown = [s for s in states if s not in self.state_names]
        if unknown or len(set(states)) != len(states) or not states:
            raise ArgumentError("states", repr(list(states)), f"distinct names among {list(self.state_names)}")
        keep = [self.state_names.index(s) for s in states]
        drop = [i for i in range(len(self.state_names)) if i not in keep]
        # an output that is a dropped state goes with it
        out_keep = [i for i, o in enumerate(self.output_names)
                    if not (o in self.state_names and self.state_names.index(o) in drop)]
        for name, M, rows in (("A", self.A, keep), ("C", self.C, out_keep)):
            if not drop or not rows:
                continue
            sub = M[:, rows][:, :, drop].abs()
            scale = M[:, rows].abs().amax(-1, keepdim=True).clamp(min=1e-300)
            bad = sub > tol * scale
            if bool(bad.any()):
                e, i, j = (int(v) for v in torch.nonzero(bad)[0])
                row = (self.state_names if name == "A" else self.output_names)[rows[i]]
                col = self.state_names[drop[j]]
                raise LinearizationError(
                    f"cannot drop state {col!r}: {'d' + row + '_dot' if name == 'A' else row}/d{col} = "
                    f"{float(M[e, rows[i], drop[j]]):.4g} in environment {e} (entry {name}[{rows[i]}, {drop[j]}]), "
                    f"so the reduced model would not be exact; keep {col!r} in the states")
        names = tuple(self.state_names[i] for i in keep)
        return dataclasses.replace(self, A=self.A[:, keep][:, :, keep], B=self.B[:, keep],
                                   C=self.C[:, out_keep][:, :, keep], D=self.D[:, out_keep], y0=self.y0[:, out_keep],
                                   x0=self.x0[:, keep], xdot0=self.xdot0[:, keep], state_names=names,
                                   output_names=tuple(self.output_names[i] for i in out_keep))

    def to_control(self, env: int | None = 0, reduced: bool = False):
        """The model of environment ``env`` as a python-control ``StateSpace`` (``control.ss``) with named states,
        inputs and outputs; ``env=None``: a list, one per environment. Needs the optional dependency
        (``pip install -e .[analysis]``); raises :class:`MissingDependencyError` otherwise.

        ``reduced=True`` exports the model on the 9 states that carry dynamics, ``h, V, gamma, alpha, beta, mu, p,
        q, r`` (:meth:`reduced`: the neutral ``x_north, x_east, chi`` dropped, with any output that is one of them),
        the model whose eigenvalues the mode tables list. Its A is regular wherever no mode is neutral, so
        python-control's ``dcgain``, ``damp`` and ``bode`` give finite answers; the full model's three neutral
        states give A three zero eigenvalues, and ``dcgain`` of it is nan.
        """
        if reduced:
            return self.reduced().to_control(env)
        control = import_control("LinearModel.to_control")
        if env is None:
            return [self.to_control(e) for e in range(self.batch_size)]
        if not _checks.is_integer(env, -self.batch_size, self.batch_size):
            raise ArgumentError("env", _checks.describe(env), f"an environment index in [0, {self.batch_size - 1}]")
        a, b, c, d = (m[env].detach().cpu().numpy() for m in (self.A, self.B, self.C, self.D))
        return control.ss(a, b, c, d, states=list(self.state_names), inputs=list(self.input_names),
                          outputs=list(self.output_names), name=f"winged_cone_env{env % self.batch_size}")

    def to_numpy(self) -> dict:
        """The matrices and the point as NumPy arrays (``A`` [B, n, n] ... ``xdot0``) with the name lists: what
        ``numpy.savez`` writes, for scipy.signal, MATLAB (``scipy.io.savemat``) or python-control."""
        out = {k: getattr(self, k).detach().cpu().numpy() for k in ("A", "B", "C", "D", "x0", "u0", "y0", "xdot0")}
        out.update(state_names=list(self.state_names), input_names=list(self.input_names),
                   output_names=list(self.output_names))
        return out


def _output_functions(outputs: Sequence[str] | Mapping[str, OutputFn] | None) -> dict[str, OutputFn | int]:
    """Name -> an :data:`OUTPUTS` function, a user function, or a state index (an output that is a state)."""
    if outputs is None:
        return {s: i for i, s in enumerate(STATE_NAMES)}
    if isinstance(outputs, str) or not isinstance(outputs, (Sequence, Mapping)):
        raise ConfigError("outputs", outputs, "a sequence of output names or a mapping of names to functions")
    if isinstance(outputs, Mapping):
        bad = [k for k, v in outputs.items() if not (isinstance(k, str) and callable(v))]
        if bad:
            raise ConfigError("outputs", outputs, "a mapping of names (str) to functions f(plant, x, u) -> [B]")
        return dict(outputs)
    out: dict[str, OutputFn | int] = {}
    for name in outputs:
        if name in STATE_NAMES:
            out[name] = STATE_NAMES.index(name)
        elif name in OUTPUTS:
            out[name] = OUTPUTS[name]
        else:
            raise ConfigError("outputs", list(outputs),
                              f"names among the states {list(STATE_NAMES)} and the outputs {sorted(OUTPUTS)}")
    if len(out) != len(list(outputs)):
        raise ConfigError("outputs", list(outputs), "distinct names")
    return out


def _operating_point(plant: WingedCone, point: TrimResult | tuple | None, mach: float, altitude: float,
                     gamma: float, bank: float) -> tuple[Tensor, Tensor, dict]:
    """x0 [B, 12], u0 [B, 4] (float64) and the condition of the point."""
    B = plant.batch_size
    if point is None:
        try:
            t = trim(plant, mach=mach, altitude=altitude, gamma=gamma, bank=bank)
        except TrimError as err:
            raise TrimError(
                f"linearize: cannot trim at Mach {mach:g}, altitude {altitude:g} m, gamma {math.degrees(gamma):g} "
                f"deg, bank {math.degrees(bank):g} deg, so there is no operating point to linearise about ({err}). "
                f"Choose a condition the vehicle can trim: the +-20 deg elevons bound the trim angle of attack, so a "
                f"low Mach number or a high altitude (a low dynamic pressure) fails, e.g. Mach 6 at 33.5 km for the "
                f"light vehicle (docs/plant.md, docs/analysis.md); or pass point=(x, u) to linearise about a state "
                f"that is not a trim") from err
        cond = {"mach": float(mach), "altitude": float(altitude), "gamma": float(gamma), "bank": float(bank)}
        return t.x.double(), t.u.double(), cond
    if isinstance(point, TrimResult):
        x, u = point.x, point.u
    elif isinstance(point, (tuple, list)) and len(point) == 2:
        x, u = point
    else:
        raise ArgumentError("point", _checks.describe(point), "None (trim first), a TrimResult or a pair (x, u)")
    sizes = {}
    for name, v, cols in (("x", x, STATE_NAMES), ("u", u, INPUT_NAMES)):
        if not isinstance(v, Tensor) and isinstance(v, (tuple, list)):
            v = stacked(v) if all(isinstance(c, Tensor) for c in v) else v
        dtype = v.dtype if isinstance(v, Tensor) and v.dtype in _checks.FLOAT_DTYPES else torch.float64
        sizes[name] = _checks.signal(f"point.{name}", v, cols, dtype, plant.device, sequence_ok=False)
        if name == "x":
            x = v
        else:
            u = v
    _checks.batch({f"point.{k}": n for k, n in sizes.items()}, B, exact=True)
    return x.double().expand(B, -1).clone(), u.double().expand(B, -1).clone(), {}


def _check_validity(plant: WingedCone, x: Tensor, u: Tensor) -> None:
    """Raise :class:`LinearizationError` where the point lies outside the fits' range: there the plant evaluates the
    polynomials at clipped arguments, so its derivatives with respect to them are zero, not the vehicle's."""
    xs, us = named(VehicleState, x), named(ControlInput, u)
    if not bool(plant.outside_fit_range(xs, us).any()):
        return
    mach = xs.V / atmosphere(xs.h, check=False)["speed_of_sound"]
    dl, dr = mix_elevons(us.delta_e, us.delta_a)
    lo, hi = _aero.ALPHA_RANGE_DEG
    dmax = _aero.DELTA_MAX_DEG
    deg = 180 / math.pi
    checks = (("alpha", xs.alpha * deg, lo, hi, " deg"), ("delta_left", dl * deg, -dmax, dmax, " deg"),
              ("delta_right", dr * deg, -dmax, dmax, " deg"),
              ("delta_r", us.delta_r * deg, -dmax, dmax, " deg"), ("Mach", mach, *_aero.MACH_RANGE, ""))
    for name, v, a, b, unit in checks:
        bad = (v < a) | (v > b)
        if bool(bad.any()):
            e = int(torch.nonzero(bad)[0])
            raise LinearizationError(
                f"environment {e} has {name} = {float(v[e]):.4g}{unit}, outside the fits' range [{a:g}, {b:g}]{unit}: "
                f"the plant clips it there, so every derivative with respect to {name} is zero and A, B would "
                f"describe the clipping, not the vehicle. Linearise at a point inside the range, or pass "
                f"check_validity=False to accept the clipped model")


def _check_finite(M: Tensor, name: str, rows: Sequence[str], cols: Sequence[str], x: Tensor) -> None:
    bad = ~torch.isfinite(M)
    if bool(bad.any()):
        e, i, j = (int(v) for v in torch.nonzero(bad)[0])
        xs = named(VehicleState, x[e:e + 1])
        raise LinearizationError(
            f"singular linearisation: {name}[{i}, {j}] = d({rows[i]})/d({cols[j]}) is {float(M[e, i, j])} in "
            f"environment {e} (V = {float(xs.V):.6g} m/s, gamma = {math.degrees(float(xs.gamma)):.4g} deg, "
            f"beta = {math.degrees(float(xs.beta)):.4g} deg). The wind-axis equations divide by V, cos(gamma) and "
            f"cos(beta): linearise at a point with V > 0, |gamma| < 90 deg and |beta| < 90 deg")


def linearize(plant: WingedCone, point: TrimResult | tuple | None = None,
              outputs: Sequence[str] | Mapping[str, OutputFn] | None = None, *, mach: float = 15.0,
              altitude: float = 33_528.0, gamma: float = 0.0, bank: float = 0.0,
              check_validity: bool = True) -> LinearModel:
    """Linearise the plant about an operating point of every environment, with forward-mode autodiff.

    Parameters
    ----------
    plant : WingedCone, B environments (each with its own uncertainty multipliers).
    point : None, a TrimResult, or a pair (x [B or 1, 12], u [B or 1, 4]) of tensors
        None (default): trim every environment first (:func:`~hsuav_torch.trim` at ``mach``, ``altitude``,
        ``gamma``, ``bank``), so each is linearised about its own equilibrium. A TrimResult or (x, u): that point
        (it need not be an equilibrium; :attr:`LinearModel.xdot0` says how far it is from one).
    outputs : None, a sequence of names, or a mapping name -> f(plant, x, u) -> Tensor [B]
        The rows of C and D. None: the 12 states (C = I, D = 0). Names are state names (``"alpha"``, ...) or keys
        of :data:`OUTPUTS` (``mach``, ``qbar`` Pa, ``n_z``, ``n_y``); a function is evaluated on named states
        (:class:`~hsuav_torch.VehicleState`, :class:`~hsuav_torch.ControlInput`) and must be differentiable.
    mach : float, Mach number (trim).  altitude : float, m (trim).
    gamma : float, rad, flight-path angle (trim).  bank : float, rad, velocity bank (trim; a steady turn).
    check_validity : bool
        Raise where the point lies outside the aerodynamic fits' range and the plant clips its arguments there (the
        default corrections): the derivatives with respect to a clipped argument are zero.

    Returns
    -------
    LinearModel
        A [B, 12, 12], B [B, 12, 4], C [B, p, 12], D [B, p, 4] in float64 whatever the plant's dtype, states
        ``h, x_north, x_east, V, gamma, chi, alpha, beta, mu, p, q, r`` (m, m/s, rad, rad/s), inputs
        ``delta_e, delta_a, delta_r, throttle`` (rad, -).

    Raises
    ------
    TrimError
        ``point=None`` and the condition cannot be trimmed (the message says what to change).
    LinearizationError
        A non-finite derivative (V = 0, |gamma| or |beta| = 90 deg), or a point outside the fits' range.
    ArgumentError, ConfigError
        A malformed point or output list.

    Notes
    -----
    The plant computes every environment elementwise, so environment b's rates depend on its own x_b, u_b only.
    One perturbation z [16] added to every environment's (x, u) therefore gives, through ``jacfwd`` (16 forward-mode
    tangents, vmapped), the Jacobian of every environment at once: d f_b / d z = d f_b / d (x_b, u_b).
    """
    if not isinstance(plant, WingedCone):
        raise ConfigError("plant", plant, "a WingedCone")
    if not isinstance(check_validity, bool):
        raise ConfigError("check_validity", check_validity, "a bool")
    fns = _output_functions(outputs)
    work = plant if plant.dtype == torch.float64 else plant.converted(torch.float64)
    x0, u0, cond = _operating_point(work, point, mach, altitude, gamma, bank)
    # unclipped fits (AeroCorrections(clip=False)) are differentiated as they are, outside the range too
    if check_validity and work.aero_corrections.clip:
        _check_validity(work, x0, u0)
    n, m = len(STATE_NAMES), len(INPUT_NAMES)

    def f(z: Tensor) -> tuple[Tensor, Tensor]:
        xs, us = named(VehicleState, x0 + z[:n]), named(ControlInput, u0 + z[n:])
        dx = stacked(work.derivatives(xs, us))
        ys = [xs[v] if isinstance(v, int) else v(work, xs, us).expand(x0.shape[0]) for v in fns.values()]
        y = torch.stack(ys, -1) if ys else x0.new_zeros(x0.shape[0], 0)
        return dx, y

    z0 = torch.zeros(n + m, dtype=torch.float64, device=work.device)
    jf, jy = torch.func.jacfwd(f)(z0)
    with torch.no_grad():
        dx0, y0 = f(z0)
    A, Bm, C, D = jf[..., :n], jf[..., n:], jy[..., :n], jy[..., n:]
    names = tuple(fns)
    for name, M, rows, cols in (("A", A, STATE_NAMES, STATE_NAMES), ("B", Bm, STATE_NAMES, INPUT_NAMES),
                                ("C", C, names, STATE_NAMES), ("D", D, names, INPUT_NAMES)):
        _check_finite(M, name, [f"{r}_dot" if name in "AB" else r for r in rows], cols, x0)
    return LinearModel(A=A, B=Bm, C=C, D=D, x0=x0, u0=u0, y0=y0, xdot0=dx0, state_names=tuple(STATE_NAMES),
                       input_names=tuple(INPUT_NAMES), output_names=names, condition=cond)
