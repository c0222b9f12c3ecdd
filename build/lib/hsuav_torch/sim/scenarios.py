"""Command scenarios: a registry from names to command generators and their parameter schemas.

Each scenario says which controller mode it needs and gives the commands at time t. Angles are
commanded relative to the nominal trim where that keeps a scenario valid for any vehicle preset.
All commands stay inside what the default vehicle can fly at Mach 15 / 33.5 km (docs/results.md):
level trim alpha = 1.15 deg with delta_e = -9.5 deg, and alpha above ~2.6 deg cannot be trimmed with
+-20 deg elevons (the c.g. lies 4.47 m aft of the moment reference centre).

Each scenario's ``scenario.params`` have a schema, a dataclass (:class:`ManoeuvreParams`,
:class:`PaperParams`, :class:`TurnParams`): an unknown name, a wrong type or a bad value raises
:class:`~hsuav_torch.errors.ConfigError` naming ``scenario.params.<name>`` when the scenario is built,
before any simulation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Callable, NamedTuple

from ..errors import ConfigError
from ..vehicle.trim import TrimResult

__all__ = ["Scenario", "ScenarioType", "ManoeuvreParams", "PaperParams", "TurnParams", "SCENARIOS",
           "parse_params", "validate_params", "get_scenario"]

D = math.radians
_PREFIX = "scenario.params"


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


def _number(name: str, v: Any, unit: str) -> float:
    """``v`` as a float if it is a finite real number (bool and strings rejected); ConfigError naming ``name``."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{_PREFIX}.{name}", v, f"a finite number ({unit})")
    return float(v)


def _time(name: str, v: Any) -> float:
    """``v`` as a float if it is a finite time >= 0 s."""
    t = _number(name, v, "s")
    if t < 0:
        raise ConfigError(f"{_PREFIX}.{name}", v, "a time >= 0 s")
    return t


def _positive(name: str, v: Any, unit: str) -> float:
    """``v`` as a float if it is a finite number > 0."""
    x = _number(name, v, unit)
    if x <= 0:
        raise ConfigError(f"{_PREFIX}.{name}", v, f"a number > 0 ({unit})")
    return x


def _step_list(name: str, v: Any, unit: str) -> list[list[float]]:
    """``v`` as [[t (s), value (unit)], ...] with finite values and times >= 0, non-decreasing."""
    expected = (f"a list of [t (s), value ({unit})] pairs with times >= 0, non-decreasing, "
                "e.g. [[2.0, 0.25], [10.0, -0.25]]")
    if isinstance(v, (str, bytes)) or not isinstance(v, Sequence):
        raise ConfigError(f"{_PREFIX}.{name}", v, expected)
    out: list[list[float]] = []
    for i, pair in enumerate(v):
        key = f"{name}[{i}]"
        if isinstance(pair, (str, bytes)) or not isinstance(pair, Sequence) or len(pair) != 2:
            raise ConfigError(f"{_PREFIX}.{key}", pair, f"a [t (s), value ({unit})] pair: {name} is {expected}")
        t, value = _time(f"{key}[0]", pair[0]), _number(f"{key}[1]", pair[1], unit)
        if out and t < out[-1][0]:
            raise ConfigError(f"{_PREFIX}.{key}[0]", pair[0],
                              f"a time >= the previous step's {out[-1][0]:g} s (step times non-decreasing)")
        out.append([t, value])
    return out


def _ramp_times(p: PaperParams | TurnParams) -> None:
    """Check and convert ``p.ramp_start`` and ``p.ramp_end`` (s) in place: 0 <= ramp_start < ramp_end."""
    end = p.ramp_end
    p.ramp_start, p.ramp_end = _time("ramp_start", p.ramp_start), _time("ramp_end", p.ramp_end)
    if not p.ramp_end > p.ramp_start:
        raise ConfigError(f"{_PREFIX}.ramp_end", end, f"a time > {_PREFIX}.ramp_start = {p.ramp_start:g} s")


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


@dataclass
class ManoeuvreParams:
    """``scenario.params`` of scenario ``manoeuvre`` (attitude mode).

    Attributes
    ----------
    alpha_steps_deg : list of [t (s), dalpha (deg)] pairs, default [[2, 0.25], [10, -0.25], [18, 0]]
        alpha command about the nominal trim, piecewise constant: dalpha_i from t_i on, 0 before the
        first step. Times >= 0, non-decreasing.
    alpha_sine_deg : float, deg, default 0.15
        amplitude of the sine added to the alpha command from t = 18 s on.
    sine_period : float, s, > 0, default 5.0
        period of that sine.
    mu_steps_deg : list of [t (s), mu (deg)] pairs, default [[4, 15], [12, -15], [20, 15], [26, 0]]
        bank-angle command, piecewise constant like ``alpha_steps_deg`` (absolute, not about trim).

    A wrong type or value raises :class:`~hsuav_torch.errors.ConfigError` naming ``scenario.params.<name>``.
    """

    # +-0.25 deg about trim: under +-20 % aerodynamic uncertainty the least trimmable of 64 sampled vehicles
    # reaches -20 deg of elevon at alpha = 1.45 deg, 0.3 deg above the nominal trim (docs/results.md).
    alpha_steps_deg: list[list[float]] = field(default_factory=lambda: [[2.0, 0.25], [10.0, -0.25], [18.0, 0.0]])
    alpha_sine_deg: float = 0.15
    sine_period: float = 5.0
    mu_steps_deg: list[list[float]] = field(
        default_factory=lambda: [[4.0, 15.0], [12.0, -15.0], [20.0, 15.0], [26.0, 0.0]])

    def __post_init__(self) -> None:
        self.alpha_steps_deg = _step_list("alpha_steps_deg", self.alpha_steps_deg, "deg")
        self.alpha_sine_deg = _number("alpha_sine_deg", self.alpha_sine_deg, "deg")
        self.sine_period = _positive("sine_period", self.sine_period, "s")
        self.mu_steps_deg = _step_list("mu_steps_deg", self.mu_steps_deg, "deg")


@dataclass
class PaperParams:
    """``scenario.params`` of scenario ``paper`` (flight-path mode, the paper's Figs. 1-7).

    Attributes
    ----------
    gamma_final_deg : float, deg, default 1.0
        flight-path angle at the end of the ramp (the ramp starts from 0).
    ramp_start : float, s, >= 0, default 2.0
        time the gamma ramp starts.
    ramp_end : float, s, > ramp_start, default 17.0
        time the gamma ramp reaches ``gamma_final_deg``; held from then on.
    """

    gamma_final_deg: float = 1.0
    ramp_start: float = 2.0
    ramp_end: float = 17.0

    def __post_init__(self) -> None:
        self.gamma_final_deg = _number("gamma_final_deg", self.gamma_final_deg, "deg")
        _ramp_times(self)


@dataclass
class TurnParams:
    """``scenario.params`` of scenario ``turn`` (flight-path mode, level heading change).

    Attributes
    ----------
    chi_final_deg : float, deg, default 1.0
        heading change at the end of the ramp (the ramp starts from 0).
    ramp_start : float, s, >= 0, default 2.0
        time the heading ramp starts.
    ramp_end : float, s, > ramp_start, default 32.0
        time the heading ramp reaches ``chi_final_deg``; held from then on.
    """

    chi_final_deg: float = 1.0
    ramp_start: float = 2.0
    ramp_end: float = 32.0

    def __post_init__(self) -> None:
        self.chi_final_deg = _number("chi_final_deg", self.chi_final_deg, "deg")
        _ramp_times(self)


def manoeuvre(p: ManoeuvreParams) -> Scenario:
    """Attitude mode: alpha steps and a sine about trim, with bank reversals of +-15 deg."""
    sine_t0 = 18.0

    def commands(t: float, tr: TrimResult) -> dict[str, float]:
        da = _steps(t, p.alpha_steps_deg)
        if t >= sine_t0:
            da += p.alpha_sine_deg * math.sin(2 * math.pi * (t - sine_t0) / p.sine_period)
        return {"alpha_c": tr.alpha.item() + D(da), "beta_c": 0.0, "mu_c": D(_steps(t, p.mu_steps_deg)),
                "V_c": tr.x[0, 3].item()}

    return Scenario("manoeuvre", "attitude", "alpha steps (+0.25, -0.25 deg about trim) and a 0.15 deg sine, "
                    "bank reversals +-15 deg, beta = 0", commands)


def paper(p: PaperParams) -> Scenario:
    """Flight-path mode, the paper's Figs. 1-7: track gamma (the paper's theta) with beta = 0, heading held."""

    def commands(t: float, tr: TrimResult) -> dict[str, float]:
        return {"gamma_c": D(_ramp(t, p.ramp_start, p.ramp_end, 0.0, p.gamma_final_deg)), "chi_c": 0.0,
                "beta_c": 0.0, "V_c": tr.x[0, 3].item()}

    return Scenario("paper", "flight_path", "gamma ramp 0 -> 1 deg over 15 s (1 g of extra lift gives only "
                    "0.12 deg/s of path rate at Mach 15), heading held, beta = 0, speed held", commands)


def turn(p: TurnParams) -> Scenario:
    """Flight-path mode: a heading change in level flight (20 deg of bank turns only ~0.045 deg/s at Mach 15)."""

    def commands(t: float, tr: TrimResult) -> dict[str, float]:
        return {"gamma_c": 0.0, "chi_c": D(_ramp(t, p.ramp_start, p.ramp_end, 0.0, p.chi_final_deg)),
                "beta_c": 0.0, "V_c": tr.x[0, 3].item()}

    return Scenario("turn", "flight_path", "level turn: heading ramp 0 -> 1 deg over 30 s (about 15 deg of "
                    "bank), gamma = 0, beta = 0", commands)


class ScenarioType(NamedTuple):
    """A registered scenario: the dataclass of its ``scenario.params`` and the factory that builds it from them."""

    params: type
    build: Callable[[Any], Scenario]


SCENARIOS: dict[str, ScenarioType] = {
    "manoeuvre": ScenarioType(ManoeuvreParams, manoeuvre),
    "paper": ScenarioType(PaperParams, paper),
    "turn": ScenarioType(TurnParams, turn),
}


def _entry(name: str) -> ScenarioType:
    try:
        return SCENARIOS[name]
    except (KeyError, TypeError):
        raise ConfigError("scenario.name", name, f"one of {sorted(SCENARIOS)}") from None


def parse_params(name: str, params: Mapping[str, Any] | None = None) -> ManoeuvreParams | PaperParams | TurnParams:
    """The parameters of scenario ``name`` as its params dataclass (e.g. :class:`ManoeuvreParams`).

    Parameters
    ----------
    name : str, a key of :data:`SCENARIOS`
    params : mapping from parameter name to value (``scenario.params``; dict or OmegaConf DictConfig),
        None or empty for the defaults.

    Raises
    ------
    ConfigError
        naming ``scenario.name`` for an unknown scenario, ``scenario.params.<name>`` for an unknown
        parameter, a wrong type (a string for a number, a number for a list of pairs, a pair of the
        wrong length) or a bad value (non-finite, a period <= 0, ramp_end <= ramp_start, a negative
        time, step times that decrease).
    """
    cls = _entry(name).params
    if params is None:
        params = {}
    if not isinstance(params, Mapping):
        raise ConfigError(_PREFIX, params, f"a mapping from the parameters of scenario '{name}' to values")
    known = sorted(f.name for f in fields(cls))
    for k, v in params.items():
        if k not in known:
            raise ConfigError(f"{_PREFIX}.{k}", v, f"one of the parameters of scenario '{name}': {known}")
    return cls(**{str(k): v for k, v in params.items()})


def validate_params(name: str, params: Mapping[str, Any] | None = None) -> None:
    """Check ``scenario.params`` of scenario ``name`` without building it (for config validation).

    Raises :class:`~hsuav_torch.errors.ConfigError` exactly as :func:`parse_params` does.
    """
    parse_params(name, params)


def get_scenario(name: str, params: Mapping[str, Any] | None = None) -> Scenario:
    """The scenario registered as ``name``, built with ``params`` (checked by :func:`parse_params`)."""
    return _entry(name).build(parse_params(name, params))
