"""Trim of the winged-cone: steady wings-level or steady turning flight at given Mach and altitude."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from .. import _checks
from ..errors import ConfigError, TrimError
from . import aero as _aero
from .atmosphere import H_MAX, H_MIN, atmosphere
from .dynamics import WingedCone, mix_elevons
from .state import ControlInput, VehicleState, named, stacked

__all__ = ["trim", "TrimResult", "turn_body_rates", "pitch_trim_elevon"]

UNKNOWNS = ("alpha", "delta_e", "delta_a", "delta_r", "throttle", "turn_rate")
RESIDUALS = ("V_dot", "gamma_dot", "chi_dot", "alpha_dot", "beta_dot", "mu_dot", "p_dot", "q_dot", "r_dot")


@dataclass
class TrimResult:
    """Trimmed flight condition of every environment.

    Attributes
    ----------
    x : Tensor [B, 12], trimmed state (see WingedCone).  u : Tensor [B, 4], trimmed inputs.
    alpha, delta_e, delta_a, delta_r : Tensor [B], rad.  throttle : Tensor [B].
    turn_rate : Tensor [B], rad/s, heading rate chi_dot.
    residuals : dict of str to Tensor [B]: every state derivative that trim drives to zero
        (V_dot m/s^2; gamma_dot, chi_dot - turn_rate, alpha_dot, beta_dot, mu_dot rad/s;
        p_dot, q_dot, r_dot rad/s^2).
    iterations : int, Newton iterations used.
    """

    x: Tensor
    u: Tensor
    alpha: Tensor
    delta_e: Tensor
    delta_a: Tensor
    delta_r: Tensor
    throttle: Tensor
    turn_rate: Tensor
    residuals: dict[str, Tensor]
    iterations: int

    def max_residual(self) -> float:
        """Largest absolute residual over all axes and environments."""
        return max(float(r.abs().max()) for r in self.residuals.values())


def turn_body_rates(alpha: Tensor, beta: Tensor, gamma: Tensor, mu: Tensor, turn_rate: Tensor) -> Tensor:
    """Body rates [B, 3] (rad/s) of a steady turn: the NED-vertical rotation turn_rate expressed in body axes.

    C_bn = C_bw(alpha, beta) C_wn(mu, gamma, chi); the heading chi does not enter.
    """
    sg, cg, sm, cm = torch.sin(gamma), torch.cos(gamma), torch.sin(mu), torch.cos(mu)
    w_wind = torch.stack((-sg, sm * cg, cm * cg), dim=-1) * turn_rate.unsqueeze(-1)  # C_wn e_z
    sa, ca, sb, cb = torch.sin(alpha), torch.cos(alpha), torch.sin(beta), torch.cos(beta)
    # C_bw = R2(alpha) R3(-beta)
    p = ca * cb * w_wind[:, 0] - ca * sb * w_wind[:, 1] - sa * w_wind[:, 2]
    q = sb * w_wind[:, 0] + cb * w_wind[:, 1]
    r = sa * cb * w_wind[:, 0] - sa * sb * w_wind[:, 1] + ca * w_wind[:, 2]
    return torch.stack((p, q, r), dim=-1)


def _rates(plant: WingedCone, x: Tensor, u: Tensor) -> Tensor:
    """dx/dt [B, 12] at x [B, 12], u [B, 4], without the argument checks (a host synchronisation per iteration)."""
    return stacked(plant.derivatives(named(VehicleState, x), named(ControlInput, u)))


def _state(plant: WingedCone, z: Tensor, V: Tensor, h: float, gamma: float, beta: float, bank: float
           ) -> tuple[Tensor, Tensor]:
    B = z.shape[0]
    full = lambda v: torch.full((B,), v, dtype=z.dtype, device=z.device)  # noqa: E731
    alpha, turn = z[:, 0], z[:, 5]
    g_, b_, m_ = full(gamma), full(beta), full(bank)
    rates = turn_body_rates(alpha, b_, g_, m_, turn)
    x = torch.stack((full(h), full(0.0), full(0.0), V, g_, full(0.0), alpha, b_, m_,
                     rates[:, 0], rates[:, 1], rates[:, 2]), dim=-1)
    return x, z[:, 1:5]


def trim(plant: WingedCone | None = None, mach: float = 15.0, altitude: float = 33_528.0,
         gamma: float = 0.0, bank: float = 0.0, beta: float = 0.0, tol: float = 1e-10,
         max_iter: int = 50, check_validity: bool = True, check_convergence: bool = True) -> TrimResult:
    """Trim every environment of ``plant`` for steady flight.

    Solves alpha, delta_e, delta_a, delta_r, throttle and the turn rate so that V_dot, gamma_dot,
    chi_dot - turn_rate and p_dot, q_dot, r_dot vanish with the body rates of a steady turn
    (alpha_dot, beta_dot, mu_dot then vanish too and are reported). Newton's method with a Jacobian
    from forward-mode autodiff, in float64.

    Parameters
    ----------
    plant : WingedCone or None (default: the nominal light vehicle, B = 1)
    mach : float, Mach number in [4, 24], the range of the hypersonic fits (the speed is mach * a(altitude), US-1976)
    altitude : float, m, in [-5 km, 86 km], the range of the US-1976 atmosphere
    gamma : float, rad, flight-path angle (0: level; |gamma| < 30 deg)
    bank : float, rad, velocity bank mu (0: wings level; |bank| < 80 deg)
    beta : float, rad, sideslip held (0: coordinated; |beta| < 10 deg)
    tol : float > 0, convergence on the largest residual (SI units)
    max_iter : int >= 1
    check_validity : bool, raise if the trim lies outside the fits' validity range or the throttle limits
    check_convergence : bool, raise if an environment did not converge; False: return what Newton reached, with the
        residuals saying which environments converged (the feasibility screen's per-environment trim)

    Returns
    -------
    TrimResult

    Raises
    ------
    ConfigError
        An argument of the wrong type or outside the ranges above (the key names it: ``trim.tol``, ...).
    TrimError
        No convergence within ``max_iter`` (the message gives the worst residual and environment),
        or a trim outside alpha in [-1, 12] deg, |delta| <= 20 deg, throttle limits.
    """
    if not (plant is None or isinstance(plant, WingedCone)):
        raise ConfigError("trim.plant", plant, "a WingedCone or None")
    plant = WingedCone() if plant is None else plant
    for key, v, lim in (("trim.bank", bank, math.radians(80)), ("trim.gamma", gamma, math.radians(30)),
                        ("trim.beta", beta, math.radians(10))):
        if not _checks.is_real(v, lambda a: abs(a) < lim):
            raise ConfigError(key, v, f"a finite angle in rad with |value| < {lim:.4f}")
    lo, hi = _aero.MACH_RANGE
    if not _checks.is_real(mach, lambda m: lo <= m <= hi):
        raise ConfigError("trim.mach", mach, f"a Mach number in [{lo:g}, {hi:g}], the range of the hypersonic fits")
    if not _checks.is_real(altitude, lambda h: H_MIN <= h <= H_MAX):
        raise ConfigError("trim.altitude", altitude, f"an altitude in [{H_MIN:.0f}, {H_MAX:.0f}] m (US-1976)")
    if not _checks.is_real(tol, lambda t: t > 0):
        raise ConfigError("trim.tol", tol, "a positive finite number")
    if not _checks.is_integer(max_iter, 1):
        raise ConfigError("trim.max_iter", max_iter, "an integer >= 1")
    if not isinstance(check_validity, bool):
        raise ConfigError("trim.check_validity", check_validity, "a bool")
    # Newton runs on an unclipped float64 copy: inside the fits' range it is the same model, and outside it
    # the solution stays well defined, so a trim beyond the range is reported as such, not as a failure.
    work = plant.converted(torch.float64, clip=False)
    B, dev = work.batch_size, work.device
    V = mach * atmosphere(torch.full((B,), float(altitude), dtype=torch.float64, device=dev))["speed_of_sound"]
    g0 = work.gravity
    z = torch.tensor([math.radians(1.0), math.radians(-5.0), 0.0, 0.0, 0.3, 0.0],
                     dtype=torch.float64, device=dev).repeat(B, 1)
    z[:, 5] = g0 * math.tan(bank) / V

    def residual(zz: Tensor) -> Tensor:
        x, u = _state(work, zz, V, altitude, gamma, beta, bank)
        dx = _rates(work, x, u)
        return torch.stack((dx[:, 3], dx[:, 4], dx[:, 5] - zz[:, 5], dx[:, 9], dx[:, 10], dx[:, 11]), dim=-1)

    directions = torch.eye(6, dtype=torch.float64, device=dev).unsqueeze(1).expand(6, B, 6)
    it = 0
    for it in range(1, max_iter + 1):
        res = residual(z)
        # The six Jacobian columns in one vectorised forward-mode pass, not six jvp calls (docs/performance.md).
        cols = torch.func.vmap(lambda v: torch.func.jvp(residual, (z,), (v,))[1])(directions)  # [6, B, 6]
        jac = cols.permute(1, 2, 0)  # [B, 6, 6]
        step, info = torch.linalg.solve_ex(jac, -res.unsqueeze(-1))
        # A singular Jacobian (e.g. every input clipped at the fits' range) leaves that environment
        # where it is; it is then reported as not converged below.
        step = torch.where((info == 0).unsqueeze(-1), step.squeeze(-1), torch.zeros_like(z)).nan_to_num(0.0)
        # Limit the angle steps to 2 deg and the throttle step to 0.5 so Newton stays inside the fits.
        lim = torch.tensor([math.radians(2.0)] * 4 + [0.5, 0.05], dtype=torch.float64, device=dev)
        scale = (lim / step.abs().clamp(min=1e-300)).min(dim=-1, keepdim=True).values.clamp(max=1.0)
        z = z + scale * step
        if float(residual(z).abs().max()) < tol:
            break
    x, u = _state(work, z, V, altitude, gamma, beta, bank)
    dx = _rates(work, x, u)
    res = dx[:, [3, 4, 5, 6, 7, 8, 9, 10, 11]].clone()
    res[:, 2] -= z[:, 5]
    residuals = {name: res[:, i] for i, name in enumerate(RESIDUALS)}
    worst = res.abs().max(dim=-1).values
    if check_convergence and (not bool(torch.isfinite(res).all()) or float(worst.max()) >= tol * 100):
        env = int(worst.nan_to_num(float("inf")).argmax())
        axis = RESIDUALS[int(res[env].abs().nan_to_num(float("inf")).argmax())]
        raise TrimError(f"trim did not converge at Mach {mach}, h = {altitude} m, bank = {bank} rad: "
                        f"environment {env} has |{axis}| = {float(worst[env]):.3e} after {it} iterations "
                        f"(alpha = {math.degrees(float(z[env, 0])):.3g} deg, "
                        f"delta_e = {math.degrees(float(z[env, 1])):.3g} deg)")
    out = TrimResult(x=x.to(plant.dtype), u=u.to(plant.dtype), alpha=z[:, 0], delta_e=z[:, 1],
                     delta_a=z[:, 2], delta_r=z[:, 3], throttle=z[:, 4], turn_rate=z[:, 5],
                     residuals=residuals, iterations=it)
    if check_validity:
        _check_trim_validity(out, plant)
    return out


def _check_trim_validity(t: TrimResult, plant: WingedCone) -> None:
    lo, hi = _aero.ALPHA_RANGE_DEG
    d_left, d_right = mix_elevons(t.delta_e, t.delta_a)
    checks = (
        ("alpha", t.alpha, math.radians(lo), math.radians(hi)),
        ("delta_left", d_left, -math.radians(_aero.DELTA_MAX_DEG), math.radians(_aero.DELTA_MAX_DEG)),
        ("delta_right", d_right, -math.radians(_aero.DELTA_MAX_DEG), math.radians(_aero.DELTA_MAX_DEG)),
        ("delta_r", t.delta_r, -math.radians(_aero.DELTA_MAX_DEG), math.radians(_aero.DELTA_MAX_DEG)),
        ("throttle", t.throttle, plant.vehicle.throttle_min, plant.vehicle.throttle_max),
    )
    for name, v, a, b in checks:
        bad = (v < a) | (v > b)
        if bool(bad.any()):
            env = int(torch.nonzero(bad)[0])
            deg = name != "throttle"
            val = math.degrees(float(v[env])) if deg else float(v[env])
            lo_, hi_ = (math.degrees(a), math.degrees(b)) if deg else (a, b)
            raise TrimError(f"trim of environment {env} has {name} = {val:.4g}{' deg' if deg else ''}, "
                            f"outside the validity range [{lo_:.4g}, {hi_:.4g}]")


def pitch_trim_elevon(plant: WingedCone, alpha: Tensor, mach: float = 15.0, altitude: float = 33_528.0,
                      tol: float = 1e-12, max_iter: int = 30) -> Tensor:
    """Symmetric elevon [B, n] (rad) that zeroes the pitching moment about the c.g. at angles of attack ``alpha``.

    Wings level, beta = 0, no rates, at the speed mach * a(altitude); unclipped fits, so the result
    shows where +-20 deg stops trimming (alpha is [B, n] or [n], rad). This is the moment-trim curve
    delta_e(alpha) of the flight envelope: the trimmable alpha range is where |delta_e| <= 20 deg.
    """
    work = plant.converted(torch.float64, clip=False)
    B = work.batch_size
    alpha = torch.as_tensor(alpha, dtype=torch.float64, device=work.device)
    alpha = alpha.expand(B, -1) if alpha.dim() == 1 else alpha
    n = alpha.shape[1]
    V = mach * atmosphere(torch.tensor(float(altitude), dtype=torch.float64))["speed_of_sound"].item()
    x = torch.zeros(B * n, 12, dtype=torch.float64, device=work.device)
    x[:, 0], x[:, 3], x[:, 6] = altitude, V, alpha.reshape(-1)
    rep = _repeat(work, n)
    de = torch.full((B * n,), math.radians(-8.0), dtype=torch.float64, device=work.device)

    def q_dot(d: Tensor) -> Tensor:
        u = torch.stack((d, torch.zeros_like(d), torch.zeros_like(d), torch.full_like(d, 0.3)), -1)
        return _rates(rep, x, u)[:, 10]

    for _ in range(max_iter):
        f, df = torch.func.jvp(q_dot, (de,), (torch.ones_like(de),))
        de = de - f / df
        if float(f.abs().max()) < tol:
            break
    return de.reshape(B, n)


def _repeat(plant: WingedCone, n: int) -> WingedCone:
    """The plant with every environment repeated n times (environment-major)."""
    return plant.select(torch.arange(plant.batch_size).repeat_interleave(n))
