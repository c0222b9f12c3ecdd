"""Command scenarios: a registry from names to command generators and their parameter schemas.

Each scenario says which controller mode it needs and gives the commands at time t. Angles are
commanded relative to the nominal trim where that keeps a scenario valid for any vehicle preset.
All commands stay inside what the default vehicle can fly at Mach 15 / 33.5 km (docs/results.md):
level trim alpha = 1.15 deg with delta_e = -9.5 deg, and alpha above ~2.6 deg cannot be trimmed with
+-20 deg elevons (the c.g. lies 4.47 m aft of the moment reference centre).

Two scenarios span the envelope so that the lumped uncertainty is not constant along a run: ``envelope``
(attitude mode, alpha 1.5-3.0 deg, bank reversals and sideslip steps; for the take-off vehicle, which
trims that range) and ``climb_turn`` (flight-path mode: a climb and a heading change with bank at once; sideslip
steps if given). Every scenario's timing and amplitudes are our choices: the paper gives no initial condition,
command, duration or uncertainty for its Figs. 1-7, only the gains.

A scenario of the user's own, in the user's own module, is any callable that takes its parameters as keywords and
returns a :class:`Scenario` (``scenario._target_=my_module.my_scenario``, built by Hydra's ``instantiate`` in the
experiment layer; ``examples/scenarios/`` has one); :func:`check_commands` checks what its commands return before
a run.

Each built-in scenario's ``scenario.params`` have a schema, a dataclass (:class:`ManoeuvreParams`,
:class:`EnvelopeParams`, :class:`PaperParams`, :class:`TurnParams`, :class:`ClimbTurnParams`): an unknown name,
a wrong type or a bad value raises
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

__all__ = ["Scenario", "ScenarioType", "ManoeuvreParams", "EnvelopeParams", "PaperParams", "TurnParams",
           "ClimbTurnParams", "SCENARIOS", "MODES", "COMMANDS", "parse_params", "get_scenario",
           "check_commands"]

COMMANDS = {"attitude": ("alpha_c", "beta_c", "mu_c", "V_c"), "flight_path": ("gamma_c", "chi_c", "beta_c", "V_c")}
"""The commands a scenario's ``commands(t, trim)`` returns in each controller mode (rad; ``V_c`` m/s)."""
MODES = tuple(COMMANDS)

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


def _interval(name: str, v: Any) -> list[float]:
    """``v`` as [t0, t1] (s) with 0 <= t0 < t1."""
    if isinstance(v, (str, bytes)) or not isinstance(v, Sequence) or len(v) != 2:
        raise ConfigError(f"{_PREFIX}.{name}", v, "a [t0, t1] pair of times (s) with 0 <= t0 < t1")
    t0, t1 = _time(f"{name}[0]", v[0]), _time(f"{name}[1]", v[1])
    if not t1 > t0:
        raise ConfigError(f"{_PREFIX}.{name}[1]", v[1], f"a time > {name}[0] = {t0:g} s")
    return [t0, t1]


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

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError("scenario.mode", self.mode, f"a controller mode, one of {list(MODES)}")
        if not callable(self.commands):
            raise ConfigError("scenario.commands", self.commands, "a callable (t [s], trim) -> dict of commands")

    def first_change(self, tr: TrimResult, until: float, dt: float) -> float | None:
        """The first of the times t = k ``dt`` < ``until`` (s; k = 1, 2, ...) at which a command differs from its
        value at t = 0, or None when every command holds its t = 0 value there. ``dt``: the controller period (s),
        the instants at which a run samples the commands; found by evaluating :attr:`commands`, so it holds for any
        scenario."""
        start, k = self.commands(0.0, tr), 1
        while k * dt < until:
            if self.commands(k * dt, tr) != start:
                return k * dt
            k += 1
        return None


def check_commands(scenario: Scenario, tr: TrimResult, duration: float, key: str = "scenario") -> None:
    """Check, before a run, that ``scenario.commands`` gives every command of its mode (:data:`COMMANDS`) as a finite
    number at the start, the middle and the end of ``duration`` (s). Raises
    :class:`~hsuav_torch.errors.ConfigError` naming ``key`` (e.g. ``scenario._target_``) and what was returned."""
    need = COMMANDS[scenario.mode]
    for t in (0.0, duration / 2, duration):
        try:
            got = scenario.commands(t, tr)
        except Exception as err:
            raise ConfigError(key, scenario.name, f"commands(t, trim) that can be called: at t = {t:g} s it raised "
                              f"{type(err).__name__}: {err}") from err
        if not isinstance(got, Mapping) or any(k not in got for k in need):
            raise ConfigError(key, scenario.name, f"commands(t, trim) returning a dict with {list(need)} "
                              f"({scenario.mode} mode); at t = {t:g} s it returned {got!r}")
        bad = [k for k in need if not (isinstance(got[k], (int, float)) and math.isfinite(got[k]))]
        if bad:
            raise ConfigError(key, scenario.name, f"finite commands (float; rad, m/s): at t = {t:g} s "
                              + ", ".join(f"{k} = {got[k]!r}" for k in bad))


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
    beta_steps_deg : list of [t (s), beta (deg)] pairs, default [] (beta = 0)
        sideslip command, piecewise constant like ``mu_steps_deg``.
    sine_start : float, s, >= 0, default 18.0
        time the alpha sine starts.

    A wrong type or value raises :class:`~hsuav_torch.errors.ConfigError` naming ``scenario.params.<name>``.
    """

    # +-0.25 deg about trim: under +-20 % aerodynamic uncertainty the least trimmable of 64 sampled vehicles
    # reaches -20 deg of elevon at alpha = 1.43 deg, 0.28 deg above the nominal trim (docs/results.md, "Flight
    # envelope": hsuav-analyze report=trim uncertainty=moderate samples=64).
    alpha_steps_deg: list[list[float]] = field(default_factory=lambda: [[2.0, 0.25], [10.0, -0.25], [18.0, 0.0]])
    alpha_sine_deg: float = 0.15
    sine_period: float = 5.0
    mu_steps_deg: list[list[float]] = field(
        default_factory=lambda: [[4.0, 15.0], [12.0, -15.0], [20.0, 15.0], [26.0, 0.0]])
    beta_steps_deg: list[list[float]] = field(default_factory=list)
    sine_start: float = 18.0
    # alpha_steps_deg are about the nominal trim (False) or absolute angles of attack (True: EnvelopeParams).
    absolute_alpha = False

    def __post_init__(self) -> None:
        self.alpha_steps_deg = _step_list("alpha_steps_deg", self.alpha_steps_deg, "deg")
        self.alpha_sine_deg = _number("alpha_sine_deg", self.alpha_sine_deg, "deg")
        self.sine_period = _positive("sine_period", self.sine_period, "s")
        self.mu_steps_deg = _step_list("mu_steps_deg", self.mu_steps_deg, "deg")
        self.beta_steps_deg = _step_list("beta_steps_deg", self.beta_steps_deg, "deg")
        self.sine_start = _time("sine_start", self.sine_start)


@dataclass
class EnvelopeParams(ManoeuvreParams):
    """``scenario.params`` of scenario ``envelope`` (attitude mode): :class:`ManoeuvreParams` with absolute alpha.

    Attributes
    ----------
    alpha_steps_deg : list of [t (s), alpha (deg)] pairs, default [[2, 1.5], [7, 3.0], [12, 2.25]]
        ABSOLUTE angle-of-attack command (the nominal trim alpha before the first step), piecewise constant.
    alpha_sine_deg : float, deg, default 0.75;  sine_period : float, s, default 6.0;  sine_start : s, default 22.0
        a sine of that amplitude added from ``sine_start`` on, about the last step's 2.25 deg: 1.5-3.0 deg.
    mu_steps_deg : default [[13, 10], [17, -10], [21, 0]], bank reversals (deg) at alpha = 2.25 deg.
    beta_steps_deg : default [[3, 0.5], [5, -0.5], [7, 0]], a sideslip doublet (deg) at alpha = 1.5 deg.

    The range, alpha 1.5-3.0 deg, is what the take-off vehicle (``vehicle=takeoff``) trims with +-20 deg of elevon
    at Mach 15 (elevon -14.1 deg at 3.0 deg nominally), not the light one (2.6 deg at most): ``experiment=envelope``
    selects the vehicle, the controller's alpha limits and the uncertainty together. The sideslip doublet and the
    bank reversals fly where the elevons have travel left for roll (a reversal needs ~5 deg of differential elevon
    on top of the pitch trim): designs with them at alpha = 3-3.25 deg saturated one elevon in the reversal and lost
    2-5 of 8 uncertain vehicles whatever the approximator.
    """

    alpha_steps_deg: list[list[float]] = field(default_factory=lambda: [[2.0, 1.5], [7.0, 3.0], [12.0, 2.25]])
    alpha_sine_deg: float = 0.75
    sine_period: float = 6.0
    mu_steps_deg: list[list[float]] = field(default_factory=lambda: [[13.0, 10.0], [17.0, -10.0], [21.0, 0.0]])
    beta_steps_deg: list[list[float]] = field(default_factory=lambda: [[3.0, 0.5], [5.0, -0.5], [7.0, 0.0]])
    sine_start: float = 22.0
    absolute_alpha = True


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


@dataclass
class ClimbTurnParams:
    """``scenario.params`` of scenario ``climb_turn`` (flight-path mode: longitudinal and lateral-directional at once).

    Attributes
    ----------
    gamma_final_deg : float, deg, default 0.75;  gamma_ramp : [t0, t1] (s), default [2, 14]
        flight-path angle ramp 0 -> gamma_final_deg over [t0, t1], held after.
    chi_final_deg : float, deg, default 1.0;  chi_ramp : [t0, t1] (s), default [5, 35]
        heading ramp 0 -> chi_final_deg over [t0, t1] (about 20 deg of bank at Mach 15, docs/plant.md#manoeuvre-limits).
    beta_steps_deg : list of [t (s), beta (deg)] pairs, default [] (beta = 0)
        sideslip command, piecewise constant. Not in the default: a sideslip doublet in the banked climb departs the
        vehicles (+-0.5 deg: the nominal one 0.9 s after the first step; +-0.1 deg: 4 of 4 moderate vehicles 1.6-2.3
        s after a step), while the attitude-mode envelope scenario flies +-0.5 deg wings level: an open question of
        the flight-path mode's beta channel (docs/results.md).
    """

    gamma_final_deg: float = 0.75
    gamma_ramp: list[float] = field(default_factory=lambda: [2.0, 14.0])
    chi_final_deg: float = 1.0
    chi_ramp: list[float] = field(default_factory=lambda: [5.0, 35.0])
    beta_steps_deg: list[list[float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.gamma_final_deg = _number("gamma_final_deg", self.gamma_final_deg, "deg")
        self.chi_final_deg = _number("chi_final_deg", self.chi_final_deg, "deg")
        self.gamma_ramp = _interval("gamma_ramp", self.gamma_ramp)
        self.chi_ramp = _interval("chi_ramp", self.chi_ramp)
        self.beta_steps_deg = _step_list("beta_steps_deg", self.beta_steps_deg, "deg")


def _pairs(steps: list[list[float]]) -> str:
    """``[[t, v], ...]`` (deg) as words."""
    return ", ".join(f"{v:g} deg at {t:g} s" for t, v in steps) or "none"


def manoeuvre(p: ManoeuvreParams) -> Scenario:
    """Attitude mode: alpha steps and a sine (about trim, or absolute for :class:`EnvelopeParams`), bank reversals
    and sideslip steps."""

    def commands(t: float, tr: TrimResult) -> dict[str, float]:
        stepped = bool(p.alpha_steps_deg) and t >= p.alpha_steps_deg[0][0]
        if p.absolute_alpha:  # the trim alpha before the first step, then the steps' absolute values
            alpha_c = D(_steps(t, p.alpha_steps_deg)) if stepped else tr.alpha.item()
        else:
            alpha_c = tr.alpha.item() + D(_steps(t, p.alpha_steps_deg))
        if t >= p.sine_start:
            alpha_c += D(p.alpha_sine_deg) * math.sin(2 * math.pi * (t - p.sine_start) / p.sine_period)
        return {"alpha_c": alpha_c, "beta_c": D(_steps(t, p.beta_steps_deg)), "mu_c": D(_steps(t, p.mu_steps_deg)),
                "V_c": tr.x[0, 3].item()}

    name = "envelope" if p.absolute_alpha else "manoeuvre"
    alpha = (f"alpha {_pairs(p.alpha_steps_deg)} (absolute; trim before)" if p.absolute_alpha else
             f"alpha steps {_pairs(p.alpha_steps_deg)} about trim")
    return Scenario(name, "attitude", f"{alpha}, a {p.alpha_sine_deg:g} deg sine of period {p.sine_period:g} s from "
                    f"{p.sine_start:g} s; bank {_pairs(p.mu_steps_deg)}; sideslip {_pairs(p.beta_steps_deg)}",
                    commands)


def _flight_path(gamma: Callable[[float], float], chi: Callable[[float], float], beta: Callable[[float], float]
                 ) -> Callable[[float, TrimResult], dict[str, float]]:
    """Flight-path commands of functions t -> gamma, chi, beta (deg), the speed held at trim."""

    def commands(t: float, tr: TrimResult) -> dict[str, float]:
        return {"gamma_c": D(gamma(t)), "chi_c": D(chi(t)), "beta_c": D(beta(t)), "V_c": tr.x[0, 3].item()}

    return commands


def paper(p: PaperParams) -> Scenario:
    """Flight-path mode in the spirit of the paper's Figs. 1-7 (which specify no command): a gamma (the paper's
    theta) ramp with beta = 0, heading held."""
    zero = lambda t: 0.0  # noqa: E731
    return Scenario("paper", "flight_path", f"in the spirit of the paper's Figs. 1-7 (the paper specifies no initial "
                    f"condition, command or duration; these are ours): gamma ramp 0 -> {p.gamma_final_deg:g} deg over "
                    f"{p.ramp_start:g}-{p.ramp_end:g} s (1 g of extra lift gives only 0.12 deg/s of path rate at Mach "
                    "15), heading held, beta = 0, speed held",
                    _flight_path(lambda t: _ramp(t, p.ramp_start, p.ramp_end, 0.0, p.gamma_final_deg), zero, zero))


def turn(p: TurnParams) -> Scenario:
    """Flight-path mode: a heading change in level flight (20 deg of bank turns only ~0.045 deg/s at Mach 15)."""
    zero = lambda t: 0.0  # noqa: E731
    return Scenario("turn", "flight_path", f"level turn: heading ramp 0 -> {p.chi_final_deg:g} deg over "
                    f"{p.ramp_start:g}-{p.ramp_end:g} s (about 15 deg of bank for 1 deg in 30 s), gamma = 0, beta = 0",
                    _flight_path(zero, lambda t: _ramp(t, p.ramp_start, p.ramp_end, 0.0, p.chi_final_deg), zero))


def climb_turn(p: ClimbTurnParams) -> Scenario:
    """Flight-path mode: a climb and a heading change with bank at once (and sideslip steps if given)."""
    return Scenario("climb_turn", "flight_path", f"climbing turn: gamma 0 -> {p.gamma_final_deg:g} deg over "
                    f"{p.gamma_ramp[0]:g}-{p.gamma_ramp[1]:g} s, heading 0 -> {p.chi_final_deg:g} deg over "
                    f"{p.chi_ramp[0]:g}-{p.chi_ramp[1]:g} s (banked), sideslip {_pairs(p.beta_steps_deg)}",
                    _flight_path(lambda t: _ramp(t, *p.gamma_ramp, 0.0, p.gamma_final_deg),
                                 lambda t: _ramp(t, *p.chi_ramp, 0.0, p.chi_final_deg),
                                 lambda t: _steps(t, p.beta_steps_deg)))


class ScenarioType(NamedTuple):
    """A registered scenario: the dataclass of its ``scenario.params`` and the factory that builds it from them."""

    params: type
    build: Callable[[Any], Scenario]


SCENARIOS: dict[str, ScenarioType] = {
    "manoeuvre": ScenarioType(ManoeuvreParams, manoeuvre),
    "envelope": ScenarioType(EnvelopeParams, manoeuvre),
    "paper": ScenarioType(PaperParams, paper),
    "turn": ScenarioType(TurnParams, turn),
    "climb_turn": ScenarioType(ClimbTurnParams, climb_turn),
}


def _entry(name: str) -> ScenarioType:
    try:
        return SCENARIOS[name]
    except (KeyError, TypeError):
        raise ConfigError("scenario.name", name, f"one of {sorted(SCENARIOS)}") from None


def parse_params(name: str, params: Mapping[str, Any] | None = None
                 ) -> ManoeuvreParams | PaperParams | TurnParams | ClimbTurnParams:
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


def get_scenario(name: str, params: Mapping[str, Any] | None = None) -> Scenario:
    """The scenario registered as ``name``, built with ``params`` (checked by :func:`parse_params`)."""
    return _entry(name).build(parse_params(name, params))
