"""Feasibility screening of Monte-Carlo samples: can each sampled vehicle be trimmed over the scenario's commands?

A controller cannot be blamed for a vehicle that no controller could fly. Before a run, every environment's
true plant (its uncertainty draws included) is trimmed, vectorised over the batch, at the extremes of what the
scenario commands, within the surface limits less a margin left for manoeuvring:

* attitude mode: the pitching moment about the c.g. must be zeroed with the symmetric elevon at every commanded
  angle of attack (a grid over the commanded range, wings level, beta = 0, the trim speed); with a sideslip
  command, the steady-sideslip trim at the largest commanded |beta| must hold within the aileron and rudder limits;
* flight-path mode: the steady-flight trim (alpha, elevon, aileron, rudder, throttle) at the extremes of the
  commanded flight-path angle, straight and with both the bank a steady turn at the largest commanded heading rate
  needs and the largest commanded |beta|, must converge within the fits' alpha range, the surface and the throttle
  limits.

Each infeasible environment gets a reason naming the condition, what it needs and the limit. The screen is a
necessary condition (steady trim), not a proof that a manoeuvre can be flown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from ..errors import ConfigError
from ..vehicle import aero as _aero
from ..vehicle.dynamics import WingedCone, mix_elevons
from ..vehicle.trim import TrimResult, pitch_trim_elevon, trim
from .closed_loop import command_table
from .scenarios import Scenario

__all__ = ["Feasibility", "screen"]

_G0 = 9.80665  # m/s^2, only to size the bank of a steady turn from a heading rate


@dataclass
class Feasibility:
    """The screen's verdict for every environment of a batch.

    Attributes
    ----------
    feasible : Tensor [B] bool
    reasons : list of B str: "" for a feasible environment, else why not (the first condition that fails)
    conditions : list of str, the trim conditions checked (e.g. "alpha 1.5..3 deg")
    margin_deg : float, the surface margin left for manoeuvring (deg)
    """

    feasible: Tensor
    reasons: list[str]
    conditions: list[str] = field(default_factory=list)
    margin_deg: float = 0.0

    @property
    def n_infeasible(self) -> int:
        return int((~self.feasible).sum())

    def repeated(self, n: int) -> "Feasibility":
        """The verdict for a batch of ``n`` copies of these environments, one after another (the points of a grid)."""
        return Feasibility(self.feasible.repeat(n), self.reasons * n, self.conditions, self.margin_deg)

    def infeasible(self, ids: list[int] | range | None = None) -> list[dict]:
        """``[{"env": index, "reason": why}]`` of the infeasible environments (``ids``: their indices, default the
        batch positions)."""
        pos = torch.nonzero(~self.feasible).flatten().tolist()
        return [{"env": int(ids[i]) if ids is not None else i, "reason": self.reasons[i]} for i in pos]


def _fail(reasons: list[str], bad: Tensor, why: list[str]) -> None:
    """Give every environment of ``bad`` [B] without a reason yet its ``why``."""
    for i in torch.nonzero(bad).flatten().tolist():
        if not reasons[i]:
            reasons[i] = why[i]


def _deg(v: Tensor) -> list[float]:
    return [math.degrees(x) for x in v.double().tolist()]


def _check_trim(t: TrimResult, plant: WingedCone, limit: float, condition: str, reasons: list[str]) -> None:
    """Per environment: converged, alpha inside the fits' range, every surface within ``limit`` (rad), the throttle
    within the vehicle's limits; else a reason."""
    worst = torch.stack(list(t.residuals.values()), -1).abs().max(-1).values.nan_to_num(float("inf"))
    _fail(reasons, worst > 1e-6, [f"{condition}: trim does not converge (residual {w:.2g})" for w in worst.tolist()])
    lo, hi = (math.radians(a) for a in _aero.ALPHA_RANGE_DEG)
    a = t.alpha
    _fail(reasons, (a < lo) | (a > hi), [f"{condition}: trims at alpha = {x:.3g} deg, outside the fits' "
                                         f"[{_aero.ALPHA_RANGE_DEG[0]:g}, {_aero.ALPHA_RANGE_DEG[1]:g}] deg"
                                         for x in _deg(a)])
    left, right = mix_elevons(t.delta_e, t.delta_a)
    for name, d in (("left elevon", left), ("right elevon", right), ("rudder", t.delta_r)):
        _fail(reasons, d.abs() > limit, [f"{condition}: needs {x:.3g} deg of {name} (limit +-{math.degrees(limit):.3g} "
                                         "deg with the margin)" for x in _deg(d)])
    v = plant.vehicle
    phi = t.throttle
    _fail(reasons, (phi < v.throttle_min) | (phi > v.throttle_max),
          [f"{condition}: needs throttle {x:.3g} (limits {v.throttle_min:g}..{v.throttle_max:g})" for x in phi.tolist()])


def screen(plant: WingedCone, scenario: Scenario, tr: TrimResult, duration: float, mach: float, altitude: float,
           max_deflection: float, margin: float, sample_dt: float = 0.05,
           alpha_points: int = 9) -> Feasibility:
    """Screen every environment of ``plant`` for the commands ``scenario`` gives over ``duration`` (s).

    Parameters
    ----------
    plant : WingedCone, the true plant (B environments, with their uncertainty)
    scenario, tr : the scenario and the nominal trim its commands refer to
    duration : s;  mach, altitude (m) : the flight condition trims are computed at
    max_deflection : rad, the actuators' position limit;  margin : rad (>= 0) of every surface's travel left beyond
        the steady trims for manoeuvring (a run passes ``sim.feasibility.margin_deg``, the one declared value)
    sample_dt : s between the command samples the extremes are read from;  alpha_points : grid over the alpha range

    Returns
    -------
    Feasibility

    Raises
    ------
    ConfigError
        ``sim.feasibility.margin_deg`` negative or not smaller than the deflection limit.
    """
    if not 0.0 <= margin < max_deflection:
        raise ConfigError("sim.feasibility.margin_deg", math.degrees(margin),
                          f"a margin in [0, {math.degrees(max_deflection):g}) deg (the surface limit)")
    limit = max_deflection - margin
    times = [i * sample_dt for i in range(int(duration / sample_dt) + 1)]
    names, table = command_table(scenario, tr, times, torch.zeros((), dtype=torch.float64))
    cmd = {n: table[:, j] for j, n in enumerate(names)}
    B = plant.batch_size
    reasons = [""] * B
    conditions = []
    beta_max = float(cmd["beta_c"].abs().max())
    if scenario.mode == "attitude":
        lo, hi = float(cmd["alpha_c"].min()), float(cmd["alpha_c"].max())
        grid = torch.linspace(lo, hi, alpha_points if hi > lo else 1, dtype=torch.float64)
        de = pitch_trim_elevon(plant, grid, mach, altitude)  # [B, n]
        need = de.abs().nan_to_num(float("inf"))
        worst, at = need.max(-1)
        condition = f"alpha {math.degrees(lo):.3g}..{math.degrees(hi):.3g} deg"
        conditions.append(condition)
        _fail(reasons, worst > limit, [f"{condition}: needs {math.degrees(de[i, j]):.3g} deg of elevon at alpha = "
                                       f"{math.degrees(grid[j]):.3g} deg (limit +-{math.degrees(limit):.3g} deg with the "
                                       "margin)" for i, j in enumerate(at.tolist())])
        corners = [(0.0, 0.0, beta_max)] if beta_max > 0 else []
    else:
        gammas = sorted({float(cmd["gamma_c"].min()), float(cmd["gamma_c"].max())})
        chi_rate = float((cmd["chi_c"].diff() / sample_dt).abs().max()) if len(times) > 1 else 0.0
        V = float(tr.x[0, 3])
        bank = math.atan(V * chi_rate / _G0)
        # straight flight at each extreme flight-path angle, and the same with the turn's bank and the largest sideslip
        corners = [(g, 0.0, 0.0) for g in gammas]
        corners += [(g, bank, beta_max) for g in gammas if bank or beta_max]
    for gamma, bank, beta in corners:
        condition = (f"gamma {math.degrees(gamma):.3g} deg, bank {math.degrees(bank):.3g} deg, "
                     f"beta {math.degrees(beta):.3g} deg")
        conditions.append(condition)
        t = trim(plant, mach, altitude, gamma=gamma, bank=bank, beta=beta, check_validity=False,
                 check_convergence=False)
        _check_trim(t, plant, limit, condition, reasons)
    feasible = torch.tensor([not r for r in reasons], dtype=torch.bool)
    return Feasibility(feasible, reasons, conditions, math.degrees(margin))
