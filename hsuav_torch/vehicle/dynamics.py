"""The winged-cone 6-DOF rigid-body plant in wind axes, batched over environments."""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from typing import Sequence

import torch
from torch import Tensor

from .. import _checks
from ..columns import stack_rows
from ..errors import ArgumentError, ConfigError
from ..integrators import rk4_step
from . import aero as _aero
from .atmosphere import G0, atmosphere
from .presets import PRESETS, VehicleParams, get_preset
from .propulsion import thrust_coefficient
from .state import INPUT_NAMES, STATE_NAMES, ControlInput, VehicleState, in_form_of, named, stacked
from .uncertainty import _POSITIVE, STRUCTURED_ERRORS, UNCERTAIN_NAMES, UncertaintySpec, coefficient_errors

__all__ = ["WingedCone", "AeroCorrections", "STATE_NAMES", "INPUT_NAMES", "mix_elevons", "unmix_elevons"]

RAD2DEG = 180.0 / math.pi
_COEFFS = ("CL", "CD", "CY", "Cl", "Cm", "Cn")
# The columns of each checked argument of the plant's methods (None: a vector [B]).
_ARGUMENT_COLUMNS = {"x": STATE_NAMES, "u": INPUT_NAMES, "alpha": None, "mach": None}


@dataclass(frozen=True)
class AeroCorrections:
    """Corrections the plant applies on top of the printed Keshmiri 2005 fits (winged_cone_data.md s. 3.2).

    Attributes
    ----------
    clip : bool
        Evaluate the polynomials at alpha, Mach and deflections clipped to the fits' validity range
        (alpha -1..12 deg, Mach 4..24, |delta| <= 20 deg); outside it the polynomials diverge.
    cm_rudder_high_mach : bool
        Cm_dr's Mach polynomial does not vanish at dr = 0 (+9.6e-3 at Mach 20, +4.6e-2 at 24, against
        0 in S1 Fig. 24). Above Mach 18 keep only its dr terms minus their value at dr = 0, blended in
        linearly over Mach 17..19 so that Cm stays continuous in Mach (the offset is -9.4e-4 at 18).
    remove_deflection_offsets : bool
        Subtract every control increment's value at zero deflection (the fits give, e.g.,
        CD_da(0, 15, 0) = -5.8e-4 per elevon, a negative drag). Off by default: it moves the Mach-15
        level trim from delta_e = -9.5 deg to -11.8 deg and the throttle from 0.254 to 0.337, away from
        every published trim of these fits (winged_cone_data.md s. 8), which use them as printed.
    """

    clip: bool = True
    cm_rudder_high_mach: bool = True
    remove_deflection_offsets: bool = False


def mix_elevons(delta_e: Tensor, delta_a: Tensor) -> tuple[Tensor, Tensor]:
    """Left and right elevon deflections (rad) from symmetric and differential ones: dL = de + da, dR = de - da."""
    return delta_e + delta_a, delta_e - delta_a


def unmix_elevons(d_left: Tensor, d_right: Tensor) -> tuple[Tensor, Tensor]:
    """Symmetric and differential elevon (rad) from left and right ones: the inverse of :func:`mix_elevons`."""
    return 0.5 * (d_left + d_right), 0.5 * (d_left - d_right)


def _check_draws(family: str, multipliers: dict[str, Tensor], errors: dict[str, Tensor], batch_size: int) -> None:
    """The draws of an uncertainty family: a [B] tensor of finite values for every multiplier (> 0 where a zero is no
    vehicle) and for each structured error it names; ConfigError naming ``uncertainty`` otherwise."""
    if set(multipliers) != set(UNCERTAIN_NAMES) or not set(errors) <= set(STRUCTURED_ERRORS):
        raise ConfigError("uncertainty", family, f"draws of every multiplier {list(UNCERTAIN_NAMES)} and of structured "
                          f"errors among {list(STRUCTURED_ERRORS)}; got {sorted(multipliers)} and {sorted(errors)}")
    for name, t in (*multipliers.items(), *errors.items()):
        if not (isinstance(t, Tensor) and t.shape == (batch_size,) and bool(torch.isfinite(t).all())):
            raise ConfigError("uncertainty", family, f"a finite tensor [{batch_size}] for {name}, got "
                              f"{tuple(t.shape) if isinstance(t, Tensor) else type(t).__name__}")
    bad = [n for n in _POSITIVE if bool((multipliers[n] <= 0).any())]
    if bad:
        raise ConfigError("uncertainty", family, f"multipliers > 0 for {bad} (a zero or negative one is no vehicle)")


class WingedCone:
    """NASA winged-cone hypersonic vehicle, 6-DOF, flat non-rotating Earth, batched.

    Description
    -----------
    Point-mass translational equations in wind axes and Euler's rotational equations in body axes
    (docs/plant.md#equations-of-motion), with the Keshmiri 2005 hypersonic aerodynamic fits, the Wang-Stengel
    thrust model and the US-1976 atmosphere. Each of the ``B`` environments carries its own
    multiplicative uncertainty on every physical parameter and aerodynamic coefficient group, and optionally the
    structured errors of :data:`.uncertainty.STRUCTURED_ERRORS` (terms the nominal model lacks).

    State
    -----
    x : Tensor [B, 12] = [h, xN, xE, V, gamma, chi, alpha, beta, mu, p, q, r]
        altitude (m), north and east position (m), airspeed (m/s), flight-path angle, heading,
        angle of attack, sideslip, velocity bank (rad), body roll, pitch and yaw rates (rad/s).

    Inputs
    ------
    u : Tensor [B, 4] = [delta_e, delta_a, delta_r, phi]
        symmetric and differential elevon (rad; left = de + da, right = de - da, positive trailing
        edge up), rudder (rad, positive trailing edge left), fuel equivalence ratio phi (-).
        A positive delta_a gives a negative (left) rolling moment.

    Parameters
    ----------
    vehicle : str or VehicleParams
        Preset name (``"light"`` default, ``"takeoff"``, ``"light_cg_at_mrc"``) or parameters.
    batch_size : int
        Number of environments B.
    uncertainty : UncertaintySpec, dict or None
        Relative parameter uncertainty, drawn per environment from ``seed``.
    seed : int, or a sequence of B ints (one per environment, e.g. a grid over seeds)
        With an environment's index, the only input of its draws (:func:`.uncertainty.sample_multipliers`).
    env_ids : sequence of B ints, optional
        The environments' indices (default 0 .. B - 1): ``env_ids=[24]`` is environment 24 of any batch.
    aero_corrections : bool or AeroCorrections
        ``True`` (default) applies :class:`AeroCorrections` () on top of the printed fits: clipping
        to the validity range and the Cm_dr artefact fix; zero-deflection offset removal is an
        option of :class:`AeroCorrections`. ``False`` gives exactly the printed fits.
    gravity : float, m/s^2 (9.80665, flat Earth).
    device, dtype : where the batch lives (default CPU, float64; float32 is the only other dtype).

    Conventions
    -----------
    Moments are transferred from the moment reference centre to the c.g. as in TM-102610 (the
    beta = 0 form of r x F): m = m_mrc + x_cg (L cos alpha + D sin alpha), n = n_mrc + x_cg Y, no
    roll transfer; x_cg > 0 aft. Side force C = qbar S C_Y acts along the wind y axis. Rate damping
    uses pb/2V, q cbar/2V, rb/2V with rates in rad/s. Thrust acts along body x through the c.g.

    :meth:`step`, :meth:`derivatives` and :meth:`control_effectiveness` check their x and u; the other methods
    check theirs (x, u, alpha, mach) when x or u is a tensor, and nothing when both are named (:mod:`.state`), the
    closed loop's form. A check raises :class:`~hsuav_torch.errors.ArgumentError` on a
    wrong type, shape, dtype or device, on batch sizes that do not broadcast with B, or on NaN or inf (a host
    synchronisation).

    Sources
    -------
    NASA TM-102610 (Shaughnessy et al. 1990); AIAA 2005-6257 (Keshmiri, Colgren, Mirmirani);
    ``docs/sources/winged_cone_data.md`` (data with sources); presets in :mod:`.presets`.
    """

    # Used only to draw the multipliers and errors when the plant is built (a compiled period's structure does not
    # depend on them: :class:`hsuav_torch._lowering.PrecompiledStep`).
    _untraced = frozenset({"seed", "uncertainty"})

    n_state = 12
    n_input = 4

    def __init__(self, vehicle: str | VehicleParams = "light", batch_size: int = 1,
                 uncertainty: UncertaintySpec | dict | None = None, seed: _checks.Seed = 0,
                 aero_corrections: bool | AeroCorrections = True, gravity: float = G0,
                 device: torch.device | str | None = None, dtype: torch.dtype = torch.float64,
                 env_ids: Sequence[int] | None = None) -> None:
        if not isinstance(vehicle, (str, VehicleParams)):
            raise ConfigError("vehicle", vehicle, f"a preset name (one of {sorted(PRESETS)}) or a VehicleParams")
        self.vehicle = get_preset(vehicle) if isinstance(vehicle, str) else vehicle
        if not _checks.is_integer(batch_size, 1):
            raise ConfigError("sim.batch_size", batch_size, "an integer >= 1")
        if not (uncertainty is None or isinstance(uncertainty, (UncertaintySpec, dict))):
            raise ConfigError("uncertainty", uncertainty, "an UncertaintySpec, a dict of relative ranges or None")
        seed = _checks.seeds("seed", seed, batch_size if _checks.is_integer(batch_size, 1) else 1)
        if not isinstance(aero_corrections, (bool, AeroCorrections)):
            raise ConfigError("aero_corrections", aero_corrections, "a bool or an AeroCorrections")
        if not _checks.is_real(gravity, lambda g: g > 0):
            raise ConfigError("gravity", gravity, "a positive finite number (m/s^2)")
        if isinstance(uncertainty, dict):
            uncertainty = UncertaintySpec(ranges=dict(uncertainty))
        self.batch_size, self.seed, self.uncertainty = int(batch_size), seed, uncertainty
        if isinstance(aero_corrections, bool):
            aero_corrections = AeroCorrections() if aero_corrections else AeroCorrections(False, False, False)
        self.aero_corrections, self.gravity = aero_corrections, float(gravity)
        self.device, self.dtype = _checks.device("device", device), _checks.float_dtype("dtype", dtype)
        # The multipliers and the structured errors' amplitudes [B] by name (no errors: the plant computes none), drawn
        # by the spec's methods, which a family of one's own may override.
        # (no uncertainty: an empty spec, every multiplier exactly 1 and no error term).
        spec = uncertainty if uncertainty is not None else UncertaintySpec()
        self.multipliers = spec.draw_multipliers(self.batch_size, self.seed, self.device, self.dtype, env_ids)
        self.errors = spec.draw_errors(self.batch_size, self.seed, self.device, self.dtype, env_ids)
        _check_draws(type(spec).__name__, self.multipliers, self.errors, self.batch_size)
        k, v = self.multipliers, self.vehicle
        self.mass = v.mass * k["mass"]
        self.ixx, self.iyy, self.izz = v.ixx * k["ixx"], v.iyy * k["iyy"], v.izz * k["izz"]
        self.x_cg = v.x_cg * k["x_cg"]
        self.s_ref, self.span, self.chord = v.s_ref, v.span, v.chord
        # External body moments [B, 3] (N m) added to the aerodynamic ones, e.g. a gust; None: none.
        self.disturbance: Tensor | None = None
        # Envelope exits of the fits, counted per environment and integration step (see step()).
        self.validity_exits = torch.zeros(batch_size, dtype=torch.int64, device=self.device)
        self._warned = False

    # --- construction helpers -------------------------------------------------------------------
    def nominal(self, batch_size: int | None = None) -> "WingedCone":
        """The same vehicle with every multiplier 1: the model the controller knows."""
        seed = self.seed if isinstance(self.seed, int) else 0  # no uncertainty: no draw reads it
        return WingedCone(self.vehicle, self.batch_size if batch_size is None else batch_size, None, seed,
                          self.aero_corrections, self.gravity, self.device, self.dtype)

    def select(self, index: int | slice | Tensor) -> "WingedCone":
        """A plant holding the environments ``index`` of this one (same draws), e.g. to rerun one alone."""
        out = object.__new__(WingedCone)
        out.__dict__.update(self.__dict__)
        out.multipliers = {n: m[index].reshape(-1) for n, m in self.multipliers.items()}
        out.errors = {n: e[index].reshape(-1) for n, e in self.errors.items()}
        for name in ("mass", "ixx", "iyy", "izz", "x_cg", "validity_exits"):
            setattr(out, name, getattr(self, name)[index].reshape(-1).clone())
        out.batch_size = out.mass.shape[0]
        out._warned = False
        return out

    def converted(self, dtype: torch.dtype, clip: bool | None = None) -> "WingedCone":
        """The same vehicle (same draws, corrections, disturbance) computing in ``dtype``; ``clip`` (if given) replaces
        :attr:`AeroCorrections.clip` (trim runs Newton on an unclipped float64 copy). Shares nothing mutable."""
        out = object.__new__(WingedCone)
        out.__dict__.update(self.__dict__)
        out.dtype = dtype
        if clip is not None:
            out.aero_corrections = dataclasses.replace(self.aero_corrections, clip=clip)
        out.multipliers = {k: v.to(dtype) for k, v in self.multipliers.items()}
        out.errors = {k: v.to(dtype) for k, v in self.errors.items()}
        for name in ("mass", "ixx", "iyy", "izz", "x_cg"):
            setattr(out, name, getattr(self, name).to(dtype))
        if self.disturbance is not None:
            out.disturbance = self.disturbance.to(dtype)
        return out

    def _check(self, exact: bool = False, sequence_ok: bool = True, **args: object) -> None:
        """Check the call arguments ``args`` by name (x [N, 12], u [N, 4], alpha and mach [N]; where ``sequence_ok``
        x and u also named): the plant's dtype and device, finite values, batch sizes N that broadcast
        with B (``exact``: each N is 1 or B). Raises :class:`ArgumentError`; a host synchronisation."""
        sizes = {name: _checks.signal(name, v, _ARGUMENT_COLUMNS[name], self.dtype, self.device, sequence_ok)
                 for name, v in args.items()}
        _checks.batch(sizes, self.batch_size, exact)

    # --- aerodynamics -----------------------------------------------------------------------------
    def coefficients(self, x: Tensor | VehicleState, u: Tensor | ControlInput, mach: Tensor) -> dict[str, Tensor]:
        """Total aerodynamic coefficients with rate damping, corrections and uncertainty multipliers.

        Parameters
        ----------
        x : Tensor [B, 12] or VehicleState, state.  u : Tensor [B, 4] or ControlInput, inputs.
        mach : Tensor [B].

        Returns
        -------
        dict of Tensor [B]: CL, CD, CY, Cl, Cm, Cn (about the mrc).
        """
        if isinstance(x, Tensor) or isinstance(u, Tensor):
            self._check(x=x, u=u, mach=mach)
        x = named(VehicleState, x)
        a, m, (dl, dre, drud), _, _ = self._fit_arguments(x.alpha, mach, u)
        corr = self.aero_corrections
        g = _aero.aero_groups(a, m, x.beta, dl, dre, drud)
        if corr.remove_deflection_offsets:
            zero = torch.zeros_like(a)
            offsets = _aero.control_increments(a, m, zero, zero, zero)
            for name in _COEFFS:
                g[f"{name}_control"] = g[f"{name}_control"] - offsets[name]
        elif corr.cm_rudder_high_mach:
            blend = ((m - 17.0) * 0.5).clamp(0.0, 1.0)
            g["Cm_control"] = g["Cm_control"] - blend * g["Cm_rudder_at_zero"]
        damp = g
        k = self.multipliers
        half_v = 0.5 / x.V
        pb, qc, rb = x.p * self.span * half_v, x.q * self.chord * half_v, x.r * self.span * half_v
        added, control_factor = coefficient_errors(self.errors, x.alpha, x.beta, pb, qc, rb) if self.errors else ({}, None)
        if control_factor is not None:
            g = {**g, **{f"{n}_control": control_factor * g[f"{n}_control"] for n in ("Cl", "Cm", "Cn")}}
        out = {name: k[f"{name}_basic"] * g[f"{name}_basic"] + k[f"{name}_control"] * g[f"{name}_control"]
               for name in _COEFFS}
        out["Cl"] = out["Cl"] + k["Cl_damping"] * (damp["Clp"] * pb + damp["Clr"] * rb)
        out["Cm"] = out["Cm"] + k["Cm_damping"] * damp["Cmq"] * qc
        out["Cn"] = out["Cn"] + k["Cn_damping"] * (damp["Cnp"] * pb + damp["Cnr"] * rb)
        for name, e in added.items():
            out[name] = out[name] + e
        return out

    def forces_moments(self, x: Tensor | VehicleState, u: Tensor | ControlInput) -> dict[str, Tensor]:
        """Forces and moments about the c.g.

        Parameters
        ----------
        x : Tensor [B, 12] or VehicleState.  u : Tensor [B, 4] or ControlInput.

        Returns
        -------
        dict of Tensor [B]
            ``L, D, C, T`` (N: lift, drag, wind-axis side force, thrust), ``l, m, n`` (N m, body roll,
            pitch, yaw moments about the c.g.), ``qbar`` (Pa), ``mach``, ``density`` (kg/m^3) and the
            coefficients ``CL, CD, CY, Cl, Cm, Cn``.
        """
        if isinstance(x, Tensor) or isinstance(u, Tensor):
            self._check(x=x, u=u)
        x, u = named(VehicleState, x), named(ControlInput, u)
        atm = atmosphere(x.h, check=False)
        V, alpha = x.V, x.alpha
        qbar = 0.5 * atm["density"] * V * V
        mach = V / atm["speed_of_sound"]
        c = self.coefficients(x, u, mach)
        qs = qbar * self.s_ref
        lift, drag, side = qs * c["CL"], qs * c["CD"], qs * c["CY"]
        thrust = qs * thrust_coefficient(u.throttle) * self.multipliers["thrust"]
        roll = qs * self.span * c["Cl"]
        pitch = qs * self.chord * c["Cm"] + self.x_cg * (lift * torch.cos(alpha) + drag * torch.sin(alpha))
        yaw = qs * self.span * c["Cn"] + self.x_cg * side
        return {"L": lift, "D": drag, "C": side, "T": thrust, "l": roll, "m": pitch, "n": yaw,
                "qbar": qbar, "mach": mach, "density": atm["density"], **c}

    def _fit_arguments(self, alpha: Tensor, mach: Tensor, u: Tensor | ControlInput
                       ) -> tuple[Tensor, Tensor, tuple[Tensor, ...], Tensor, tuple[Tensor, ...]]:
        """Fit arguments: alpha (deg), Mach, the deflections (left, right elevon, rudder; deg) [B] each, and the masks
        [B] of the alpha and of each deflection inside the clip range (all True unclipped)."""
        u = named(ControlInput, u)
        a, m = alpha * RAD2DEG, mach
        d = tuple(v * RAD2DEG for v in (*mix_elevons(u.delta_e, u.delta_a), u.delta_r))
        a_in = torch.ones_like(a, dtype=torch.bool)
        d_in = (a_in,) * 3
        if self.aero_corrections.clip:
            lo, hi, dmax = *_aero.ALPHA_RANGE_DEG, _aero.DELTA_MAX_DEG
            a_in = (a >= lo) & (a <= hi)
            d_in = tuple(v.abs() <= dmax for v in d)
            a, m = a.clamp(lo, hi), m.clamp(*_aero.MACH_RANGE)
            d = tuple(v.clamp(-dmax, dmax) for v in d)
        return a, m, d, a_in, d_in

    def lift_coefficient(self, alpha: Tensor, mach: Tensor, u: Tensor | ControlInput) -> tuple[Tensor, Tensor]:
        """C_L and dC_L/dalpha (per rad) at angle of attack ``alpha`` [B] (rad), Mach [B] and deflections u [B, 4]
        (or a ControlInput).

        Includes the elevon lift at the given deflections, the corrections and the uncertainty multipliers;
        used by the flight-path inversion of the controller (Newton on alpha). Checked when u is a tensor.
        """
        if isinstance(u, Tensor):
            self._check(alpha=alpha, mach=mach, u=u)
        a, m, d, a_in, _ = self._fit_arguments(alpha, mach, u)
        k = self.multipliers
        f = _aero.evaluate_fits(a, m, *d)
        f_da = _aero.evaluate_fits(a, m, *d, wrt="a")
        basic, basic_da, ctrl, ctrl_da = f["CLa"], f_da["CLa"], f["CL_control"], f_da["CL_control"]
        if self.aero_corrections.remove_deflection_offsets:
            z = torch.zeros_like(a)
            ctrl = ctrl - _aero.control_increments(a, m, z, z, z)["CL"]
            ctrl_da = ctrl_da - _aero.control_increments(a, m, z, z, z, wrt="a")["CL"]
        cl = k["CL_basic"] * basic + k["CL_control"] * ctrl
        dcl = (k["CL_basic"] * basic_da + k["CL_control"] * ctrl_da) * RAD2DEG * a_in.to(a.dtype)
        return cl, dcl

    def control_effectiveness(self, x: Tensor | VehicleState, u: Tensor | ControlInput) -> Tensor:
        """b2 = d[p_dot, q_dot, r_dot]/d[delta_e, delta_a, delta_r] [B, 3, 3] at state x [B, 12] and deflection u [B, 4]
        (either also named); the stacked :meth:`control_effectiveness_rows`."""
        self._check(x=x, u=u)
        return stack_rows(self.control_effectiveness_rows(named(VehicleState, x), named(ControlInput, u)))

    def control_effectiveness_rows(self, x: Tensor | VehicleState, u: Tensor | ControlInput
                                   ) -> tuple[tuple[Tensor, ...], ...]:
        """b2 as its entries [B], row by row (rows p_dot, q_dot, r_dot; columns delta_e, delta_a, delta_r).

        Analytic, from the derivative tables of the fits, with the x_cg transfer terms (docs/plant.md#control-effectiveness):
        pitch row qbar S [cbar dCm + x_cg (dCL cos alpha + dCD sin alpha)]/Iy, yaw row qbar S [b dCn + x_cg dCY]/Iz.
        A surface clipped at the fits' range has zero effectiveness, as in the plant.
        """
        if isinstance(x, Tensor) or isinstance(u, Tensor):
            self._check(x=x, u=u)
        x = named(VehicleState, x)
        atm = atmosphere(x.h, check=False)
        V, alpha = x.V, x.alpha
        qs = 0.5 * atm["density"] * V * V * self.s_ref
        a, m, d, _, d_in = self._fit_arguments(alpha, V / atm["speed_of_sound"], u)
        der = _aero.control_derivative_columns(a, m, *d)  # per deg of L, R, rudder
        scale = [inside.to(V.dtype) * RAD2DEG for inside in d_in]  # per rad, zero where clipped
        k = self.multipliers
        dc = {}
        for n in _COEFFS:  # per (de, da, dr): d/d de = d/dL + d/dR, d/d da = d/dL - d/dR (mix_elevons)
            left, right, rudder = (k[f"{n}_control"] * dn * sc for dn, sc in zip(der[n], scale))
            dc[n] = (left + right, left - right, rudder)
        ca, sa, xcg = torch.cos(alpha), torch.sin(alpha), self.x_cg
        roll = tuple(qs * self.span * c / self.ixx for c in dc["Cl"])
        pitch = tuple(qs * (self.chord * cm + xcg * (cl * ca + cd * sa)) / self.iyy
                      for cm, cl, cd in zip(dc["Cm"], dc["CL"], dc["CD"]))
        yaw = tuple(qs * (self.span * cn + xcg * cy) / self.izz for cn, cy in zip(dc["Cn"], dc["CY"]))
        return roll, pitch, yaw

    # --- dynamics ---------------------------------------------------------------------------------
    def derivatives(self, x: Tensor | VehicleState, u: Tensor | ControlInput) -> Tensor | VehicleState:
        """Time derivative of the state, docs/plant.md#equations-of-motion, in the form of ``x``.

        Parameters
        ----------
        x : Tensor [B, 12] or VehicleState, SI units and rad.  u : Tensor [B, 4] or ControlInput, rad and phi.
        Checked when either is a tensor (the public boundary); named states are not (the closed loop's RK4 stages,
        trim's iterations).

        Returns
        -------
        dx/dt (m/s, m/s^2, rad/s, rad/s^2): Tensor [B, 12] for a tensor ``x``, else a VehicleState of rates [B].
        """
        if isinstance(x, Tensor) or isinstance(u, Tensor):
            self._check(x=x, u=u)
        xs, us = named(VehicleState, x), named(ControlInput, u)
        dx = self.derivatives_from_forces(xs, self.forces_moments(xs, us))
        return in_form_of(dx, x)

    def derivatives_from_forces(self, x: Tensor | VehicleState, fm: dict[str, Tensor]) -> VehicleState:
        """dx/dt (a VehicleState of rates [B]) from the state [B, 12] (or VehicleState) and the forces and moments of
        :meth:`forces_moments`. x is checked when it is a tensor; ``fm`` is not."""
        if isinstance(x, Tensor):
            self._check(x=x)
        x = named(VehicleState, x)
        V, gam, chi, alpha, beta, mu, p, q, r = x.V, x.gamma, x.chi, x.alpha, x.beta, x.mu, x.p, x.q, x.r
        m, g = self.mass, self.gravity
        sa, ca, sb, cb = torch.sin(alpha), torch.cos(alpha), torch.sin(beta), torch.cos(beta)
        sg, cg, sm, cm = torch.sin(gam), torch.cos(gam), torch.sin(mu), torch.cos(mu)
        tb, tg = sb / cb, sg / cg
        thrust = fm["T"]
        lift_t = fm["L"] + thrust * sa  # lift plus thrust normal component
        side_t = fm["C"] - thrust * ca * sb  # side force plus thrust side component
        mv = m * V
        h_dot = V * sg
        xn_dot = V * cg * torch.cos(chi)
        xe_dot = V * cg * torch.sin(chi)
        v_dot = (thrust * ca * cb - fm["D"]) / m - g * sg
        gam_dot = (lift_t * cm - side_t * sm) / mv - g * cg / V
        chi_dot = (lift_t * sm + side_t * cm) / (mv * cg)
        alpha_dot = q - tb * (p * ca + r * sa) + (-lift_t + m * g * cg * cm) / (mv * cb)
        beta_dot = p * sa - r * ca + (side_t + m * g * cg * sm) / mv
        mu_dot = ((p * ca + r * sa) / cb + lift_t * (tg * sm + tb) / mv + side_t * tg * cm / mv
                  - g * cg * cm * tb / V)
        roll, pitch, yaw = fm["l"], fm["m"], fm["n"]
        if self.disturbance is not None:
            roll, pitch, yaw = roll + self.disturbance[:, 0], pitch + self.disturbance[:, 1], yaw + self.disturbance[:, 2]
        p_dot = ((self.iyy - self.izz) * q * r + roll) / self.ixx
        q_dot = ((self.izz - self.ixx) * p * r + pitch) / self.iyy
        r_dot = ((self.ixx - self.iyy) * p * q + yaw) / self.izz
        return VehicleState(h_dot, xn_dot, xe_dot, v_dot, gam_dot, chi_dot, alpha_dot, beta_dot, mu_dot, p_dot, q_dot,
                            r_dot)

    # --- validity of the fits ---------------------------------------------------------------------
    def outside_fit_range(self, x: Tensor | VehicleState, u: Tensor | ControlInput) -> Tensor:
        """Bool [B]: alpha outside [-1, 12] deg, any surface beyond 20 deg, or Mach outside [4, 24]; x [B, 12] and
        u [B, 4] as tensors (checked) or named."""
        if isinstance(x, Tensor) or isinstance(u, Tensor):
            self._check(x=x, u=u)
        x, u = named(VehicleState, x), named(ControlInput, u)
        lo, hi = (math.radians(v) for v in _aero.ALPHA_RANGE_DEG)
        dmax = math.radians(_aero.DELTA_MAX_DEG)
        mach = x.V / atmosphere(x.h, check=False)["speed_of_sound"]
        d_left, d_right = mix_elevons(u.delta_e, u.delta_a)
        return ((x.alpha < lo) | (x.alpha > hi) | (d_left.abs() > dmax) | (d_right.abs() > dmax)
                | (u.delta_r.abs() > dmax) | (mach < _aero.MACH_RANGE[0]) | (mach > _aero.MACH_RANGE[1]))

    def count_exits(self, outside: Tensor, warn: bool = True) -> None:
        """Add ``outside`` [B] (bool or counts, from :meth:`outside_fit_range`) to :attr:`validity_exits`; with
        ``warn``, :meth:`warn_exits`."""
        self.validity_exits += outside
        if warn:
            self.warn_exits()

    def warn_exits(self) -> None:
        """Warn the first time any environment has left the fits' range (:attr:`validity_exits`; a host sync)."""
        if not self._warned and bool(self.validity_exits.any()):
            self._warned = True
            envs = torch.nonzero(self.validity_exits).flatten()[:8].tolist()
            warnings.warn(f"WingedCone: state left the validity range of the aerodynamic fits "
                          f"(alpha in [-1, 12] deg, |delta| <= 20 deg, Mach in [4, 24]) in environments "
                          f"{envs}{' ...' if int((self.validity_exits > 0).sum()) > 8 else ''}; counts per "
                          f"environment in WingedCone.validity_exits", RuntimeWarning, stacklevel=2)

    def step(self, x: Tensor, u: Tensor, dt: float, warn: bool = True) -> Tensor:
        """One fixed RK4 step of length ``dt`` (s, a positive finite number) with ``u`` held (zero-order hold); x, u:
        tensors [B, 12], [B, 4] (or batch 1)."""
        self._check(exact=True, sequence_ok=False, x=x, u=u)
        if not _checks.is_real(dt, lambda v: v > 0):
            raise ArgumentError("dt", _checks.describe(dt), "a positive finite number of seconds")
        with torch.inference_mode():
            xs, us = named(VehicleState, x), named(ControlInput, u)
            self.count_exits(self.outside_fit_range(xs, us), warn)
            return stacked(rk4_step(self.derivatives, xs, us, dt))
