"""Command scenarios: a registry from names to command generators.

Each scenario says which controller mode it needs and gives the commands at time t. Angles are
commanded relative to the nominal trim where that keeps a scenario valid for any vehicle preset.
All commands stay inside what the default vehicle can fly at Mach 15 / 33.5 km (docs/results.md):
level trim alpha = 1.15 deg with delta_e = -9.5 deg, and alpha above ~2.6 deg cannot be trimmed with
+-20 deg elevons (the c.g. lies 4.47 m aft of the moment reference centre).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from ..errors import ConfigError
from ..vehicle.trim import TrimResult

__all__ = ["Scenario", "SCENARIOS", "get_scenario"]

D = math.radians


def _ramp(t: float, t0: float, t1: float, v0: float, v1: float) -> float:
    if t <= t0:
        return v0
    if t >= t1:
        return v1
    return v0 + (v1 - v0) * (t - t0) / (t1 - t0)


def _steps(t: float, steps: list[list[float]]) -> float:
    """Piecewise-constant value of [[t_i, v_i], ...] (v = 0 before the first)."""
    v = 0.0
    for ti, vi in steps:
        if t >= ti:
            v = vi
    return v


@dataclass
class Scenario:
    """A command generator.

    Attributes
    ----------
    name, mode : str (mode ``"attitude"`` or ``"flight_path"``, the controller mode it needs)
    description : str
    commands : callable (t [s], trim) -> dict of float: ``alpha_c, beta_c, mu_c`` (rad) in attitude
        mode, ``gamma_c, chi_c, beta_c`` (rad) in flight-path mode, and ``V_c`` (m/s).
    """

    name: str
    mode: str
    description: str
    commands: Callable[[float, TrimResult], dict[str, float]]


def manoeuvre(params: dict[str, Any]) -> Scenario:
    """Attitude mode: alpha steps and a sine about trim, with bank reversals of +-15 deg."""
    # +-0.25 deg about trim: under +-20 % aerodynamic uncertainty the least trimmable of 64 sampled vehicles
    # reaches -20 deg of elevon at alpha = 1.45 deg, 0.3 deg above the nominal trim (docs/results.md).
    a_steps = params.get("alpha_steps_deg", [[2.0, 0.25], [10.0, -0.25], [18.0, 0.0]])
    sine_amp, sine_period, sine_t0 = params.get("alpha_sine_deg", 0.15), params.get("sine_period", 5.0), 18.0
    mu_steps = params.get("mu_steps_deg", [[4.0, 15.0], [12.0, -15.0], [20.0, 15.0], [26.0, 0.0]])

    def commands(t: float, tr: TrimResult) -> dict[str, float]:
        da = _steps(t, a_steps)
        if t >= sine_t0:
            da += sine_amp * math.sin(2 * math.pi * (t - sine_t0) / sine_period)
        return {"alpha_c": tr.alpha.item() + D(da), "beta_c": 0.0, "mu_c": D(_steps(t, mu_steps)),
                "V_c": tr.x[0, 3].item()}

    return Scenario("manoeuvre", "attitude", "alpha steps (+0.25, -0.25 deg about trim) and a 0.15 deg sine, "
                    "bank reversals +-15 deg, beta = 0", commands)


def paper(params: dict[str, Any]) -> Scenario:
    """Flight-path mode, the paper's Figs. 1-7: track gamma (the paper's theta) with beta = 0, heading held."""
    g_final, t0, t1 = params.get("gamma_final_deg", 1.0), params.get("ramp_start", 2.0), params.get("ramp_end", 17.0)

    def commands(t: float, tr: TrimResult) -> dict[str, float]:
        return {"gamma_c": D(_ramp(t, t0, t1, 0.0, g_final)), "chi_c": 0.0, "beta_c": 0.0, "V_c": tr.x[0, 3].item()}

    return Scenario("paper", "flight_path", "gamma ramp 0 -> 1 deg over 15 s (1 g of extra lift gives only "
                    "0.12 deg/s of path rate at Mach 15), heading held, beta = 0, speed held", commands)


def turn(params: dict[str, Any]) -> Scenario:
    """Flight-path mode: a heading change in level flight (20 deg of bank turns only ~0.045 deg/s at Mach 15)."""
    chi_final, t0, t1 = params.get("chi_final_deg", 1.0), params.get("ramp_start", 2.0), params.get("ramp_end", 32.0)

    def commands(t: float, tr: TrimResult) -> dict[str, float]:
        return {"gamma_c": 0.0, "chi_c": D(_ramp(t, t0, t1, 0.0, chi_final)), "beta_c": 0.0, "V_c": tr.x[0, 3].item()}

    return Scenario("turn", "flight_path", "level turn: heading ramp 0 -> 1 deg over 30 s (about 15 deg of "
                    "bank), gamma = 0, beta = 0", commands)


SCENARIOS: dict[str, Callable[[dict[str, Any]], Scenario]] = {
    "manoeuvre": manoeuvre,
    "paper": paper,
    "turn": turn,
}


def get_scenario(name: str, params: dict[str, Any] | None = None) -> Scenario:
    """The scenario registered as ``name``, built with ``params``."""
    try:
        factory = SCENARIOS[name]
    except KeyError:
        raise ConfigError("scenario.name", name, f"one of {sorted(SCENARIOS)}") from None
    return factory(dict(params or {}))
