"""Structured configuration: the schema of every Hydra config group, with validation.

The dataclasses are registered in Hydra's ConfigStore by :mod:`hsuav_torch.experiment.app`, so a
typo or a wrong type is rejected at start-up with the key named; :func:`validate` checks ranges.
Angles in configs are in degrees where the name says ``_deg``; everything else is SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

from .. import _checks
from ..approximators import APPROXIMATORS
from ..approximators.base import MODIFICATIONS
from ..approximators.mlp import ACTIVATIONS
from ..control.dsc import FEATURES, ControllerParams
from ..errors import ConfigError
from ..integrators import INTEGRATORS
from ..sim.closed_loop import Envelope
from ..sim.faults import SENSOR_CHANNELS, SURFACES, FaultSpec
from ..sim.scenarios import SCENARIOS
from ..vehicle.actuators import ActuatorParams
from ..vehicle.uncertainty import UncertaintySpec
from .grid import parameter_grid, point_config
from .instantiate import approximator_arguments, build_scenario, build_uncertainty

__all__ = ["LoopApproximatorConfig", "ApproximatorConfig", "ScenarioConfig", "SimConfig", "FeasibilityConfig",
           "VehicleConfig", "UncertaintyConfig", "LoggerConfig", "ObjectiveConfig", "ExperimentConfig",
           "validate", "uncertainty_spec", "env_ids", "batch_size", "run_duration", "compile_mode"]


@dataclass
class LoopApproximatorConfig:
    """Approximator of one backstepping step (see :mod:`hsuav_torch.approximators`).

    ``inputs`` name the features X (see ``hsuav_torch.control.dsc.FEATURES``), each divided by its
    ``scales`` entry (SI units, rad) so that X is O(1); the RBF centres lie on a grid over [-1, 1].
    """

    kind: str = "mlp"
    # Any Approximator subclass by its dotted path (e.g. my_module.MyApprox), instead of a registered kind; it gets the
    # keys below that its constructor names, and those of params (hsuav_torch.experiment.instantiate).
    _target_: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    inputs: list[str] = field(default_factory=lambda: ["alpha", "beta", "mu"])
    scales: list[float] = field(default_factory=lambda: [0.035, 0.0175, 0.35])
    hidden: int = 8
    activation: str = "sigmoid"
    init_scale: float = 0.5
    centres_per_dim: int = 3
    width: float = 1.0
    gamma_w: float = 10.0
    gamma_v: float = 1.0
    gamma_c: float = 0.5
    gamma_s: float = 0.1
    sigma_w: float = 0.01
    sigma_v: float = 0.01
    sigma_c: float = 0.01
    sigma_s: float = 0.01
    modification: str = "sigma"
    normalize: bool = False
    freeze_on_saturation: bool = False
    adapt: bool = True  # False: the weights stay at their initial values (a baseline: robust term, no learning)
    robust: bool = True
    eta: float = 1.0
    c0: float = 0.5


def _loop1() -> LoopApproximatorConfig:
    return LoopApproximatorConfig(inputs=["z_gamma", "z_chi", "alpha", "mu"], scales=[0.0035, 0.0035, 0.035, 0.35],
                                  gamma_w=1.0, gamma_v=0.1, c0=0.5)


def _loop3() -> LoopApproximatorConfig:
    return LoopApproximatorConfig(inputs=["alpha", "beta", "delta_e"], scales=[0.035, 0.0175, 0.087], c0=2.0)


@dataclass
class ApproximatorConfig:
    """One approximator per step: loop1 (flight path -> alpha_d, mu_d), loop2 (attitude), loop3 (rates)."""

    name: str = "mlp"
    loop1: LoopApproximatorConfig = field(default_factory=_loop1)
    loop2: LoopApproximatorConfig = field(default_factory=LoopApproximatorConfig)
    loop3: LoopApproximatorConfig = field(default_factory=_loop3)


@dataclass
class ScenarioConfig:
    """A command scenario from :data:`hsuav_torch.sim.scenarios.SCENARIOS`, with its own parameters, or the user's own
    by ``_target_`` (a callable taking ``params`` as keywords and returning a Scenario; ``name`` then labels it and
    must not be a built-in's; :func:`~hsuav_torch.experiment.instantiate.build_scenario`).

    The scenario fixes the controller mode: ``attitude`` ([alpha, beta, mu] commands) or
    ``flight_path`` ([gamma, chi] commands through step 1)."""

    name: str = "manoeuvre"
    _target_: str = ""
    mach: float = 15.0
    altitude: float = 33_528.0
    duration: float = 30.0
    params: dict[str, Any] = field(default_factory=dict)


@dataclass
class FeasibilityConfig:
    """The feasibility screen run before a simulation (:mod:`hsuav_torch.sim.feasibility`)."""

    screen: bool = True  # trim every sampled vehicle over the scenario's commands before the run
    # What to do with an infeasible vehicle: "keep" flies it (reported apart in metrics.json, left out of the
    # statistics and the objective); "resample" replaces it by the next environment indices past the batch's
    # (sim.env_ids records the ones flown) until a feasible one is found.
    infeasible: str = "keep"
    # deg of every surface's travel that a vehicle must keep beyond the steady trims the screen computes (the pitch
    # trim at every commanded alpha; the steady flight, turn and sideslip trims): the authority the controller needs
    # for the transients, since the alpha steps and the +-15 deg bank reversals take up to ~7-10 deg of differential
    # elevon for a moment (nominal vehicle: peak |delta_a| 9.9 deg). A vehicle that trims only within the last 3 deg
    # of its 20 deg cannot fly the manoeuvre whatever the controller, and is screened out rather than counted as a
    # controller failure. The one declared margin: README and docs/benchmark_method.md say the same.
    margin_deg: float = 3.0
    max_resample_rounds: int = 20


@dataclass
class SimConfig:
    dt: float = 0.002  # plant step (s)
    duration: float | None = None  # s, a multiple of controller.dt; None: the scenario's duration
    batch_size: int = 1
    # Environment indices of the batch (empty: 0 .. batch_size - 1). Every draw of environment i (its
    # uncertainty multipliers, its sensor noise) is a function of (seed, i) alone, so sim.env_ids=[24]
    # sim.batch_size=1 reruns environment 24 of a Monte-Carlo batch on its own (see its divergence record).
    env_ids: list[int] = field(default_factory=list)
    device: str = "cpu"
    dtype: str = "float64"
    log_dt: float = 0.02  # s between logged samples, a multiple of controller.dt; 0 disables trajectory logging
    integrator: str = "rk4"
    # Fast path: the controller period as one compiled graph, kept on disk (docs/performance.md). "auto": compiled
    # when a compiled period of this structure is on disk, or when the run's eager time (measured over its first
    # periods) would exceed a compile; true: always; false: never (eager).
    compile: str = "auto"
    progress: bool = True  # a tqdm bar while a run goes, when its stderr is a terminal (the app)
    # Per period, the true lumped uncertainty Delta_i of steps 2, 3 against the approximators' N_i (metrics.json:
    # delta<i>_rms, n<i>_error_rms, n<i>_error_ratio; Delta2/Delta3 signals): one more plant evaluation per period.
    approximation_metrics: bool = True
    envelope: Envelope = field(default_factory=Envelope)
    feasibility: FeasibilityConfig = field(default_factory=FeasibilityConfig)


@dataclass
class VehicleConfig:
    preset: str = "light"
    aero_corrections: bool = True


@dataclass
class UncertaintyConfig:
    """Relative ranges per parameter group, amplitudes of structured errors (see :class:`hsuav_torch.UncertaintySpec`
    and :data:`hsuav_torch.vehicle.uncertainty.STRUCTURED_ERRORS`), and explicit values for chosen environments
    (``overrides: {"3": {"Cm_control": 0.1}}``). ``_target_``: an uncertainty family of one's own, a subclass of
    UncertaintySpec built with these keys and ``params`` (:func:`~hsuav_torch.experiment.instantiate.build_uncertainty`)."""

    ranges: dict[str, float] = field(default_factory=dict)
    distribution: str = "uniform"
    overrides: dict[str, dict[str, float]] = field(default_factory=dict)
    errors: dict[str, float] = field(default_factory=dict)
    _target_: str = ""
    params: dict[str, Any] = field(default_factory=dict)


@dataclass
class LoggerConfig:
    """What a run writes besides metrics.json."""

    tensorboard: bool = True
    figures: bool = True
    trajectory: bool = True  # trajectory.npz: the logged signals, redrawn by hsuav-plot without simulating
    histograms: int = 50  # W3 histograms over the run
    flush_s: float = 5.0  # s of wall time between writes of the TensorBoard events while a run goes
    weight_elements: bool = True  # a trace per adapted weight (the multi-line W3 charts); false: histograms, norms
    figure_processes: int = 0  # processes drawing the figures (forked, Linux): 0, one per CPU the run may use


OBJECTIVE_CHANNELS = ("alpha", "beta", "mu", "gamma", "chi")  # tracked angles (deg); gamma, chi in flight-path mode


@dataclass
class ObjectiveConfig:
    """The run's scalar objective (lower is better): what the app's ``main`` returns, what an Optuna study minimises
    (``+tune=gains``), and metrics.json's ``objective`` (per grid point too); docs/tuning.md.

    ``J = (1/B) sum_i J_i`` over the run's B environments, with ``J_i = sum_c RMS_c,i + effort_weight * effort_i +
    rate_weight * rate_i`` for an environment that stayed in the envelope (RMS_c,i: the tracking error of channel c in
    ``channels``, deg; effort_i, rate_i: the RMS surface deflection from trim (deg) and its rate (deg/s) over the
    three surfaces: metrics ``<c>_rms_deg``, ``effort_rms_deg``, ``rate_rms_deg_s``) and ``J_i = divergence_value``
    for one that diverged. ``prune``: in an Optuna sweep with a study storage, stop a run once its objective is
    certain to exceed the study's best (a lower bound from every controller period so far; needs ``sim.log_dt`` =
    ``controller.dt``); the trial's value is then that bound (hsuav_torch.experiment.objective)."""

    channels: list[str] = field(default_factory=lambda: ["alpha"])
    effort_weight: float = 0.0  # per deg of effort RMS
    rate_weight: float = 5e-4  # per deg/s of surface-rate RMS: at the paper's gains, about the alpha RMS term
    divergence_value: float = 1000.0  # J_i of a diverged environment
    prune: bool = False


@dataclass
class ExperimentConfig:
    """A run. ``grid`` (optional) varies controller and approximator numbers in one batch: ``{"controller.k2": [8, 11,
    14], ...}`` (or nested, ``{"controller": {"k2": [...]}}``) flies every combination with ``sim.batch_size``
    environments each (:mod:`hsuav_torch.experiment.grid`)."""

    seed: int = 0
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    uncertainty: UncertaintyConfig = field(default_factory=UncertaintyConfig)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    approximator: ApproximatorConfig = field(default_factory=ApproximatorConfig)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    faults: FaultSpec = field(default_factory=FaultSpec)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    grid: dict[str, Any] = field(default_factory=dict)


def _finite(key: str, v: Any) -> None:
    if isinstance(v, bool):
        return
    if isinstance(v, (int, float)) and not math.isfinite(v):
        raise ConfigError(key, v, "a finite number")


def _positive(key: str, v: Any) -> None:
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
        raise ConfigError(key, v, "a positive finite number")


def uncertainty_spec(cfg: ExperimentConfig) -> UncertaintySpec:
    """The :class:`~hsuav_torch.UncertaintySpec` of ``cfg.uncertainty`` (ranges, distribution, overrides, structured
    errors); raises :class:`ConfigError` naming ``uncertainty.<key>`` for a bad one."""
    return build_uncertainty(cfg.uncertainty)


def compile_mode(value: str | bool) -> str:
    """``sim.compile`` as ``"auto"``, ``"always"`` or ``"never"`` (from ``auto``, ``true``/``always``,
    ``false``/``never``, any case, or a bool)."""
    mode = {"auto": "auto", "true": "always", "always": "always", "false": "never", "never": "never"}.get(
        str(value).lower())
    if mode is None:
        raise ConfigError("sim.compile", value, "auto, true or false")
    return mode


def validate(cfg: ExperimentConfig) -> None:
    """Check every range of ``cfg``; raises :class:`ConfigError` naming the key, the value and the range."""
    def walk(prefix: str, obj: Any) -> None:
        items = obj.__dict__.items() if hasattr(obj, "__dataclass_fields__") else (
            obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ())
        for k, v in items:
            key = f"{prefix}.{k}" if prefix else str(k)
            _finite(key, v)
            walk(key, v)

    walk("", cfg)
    if not _checks.is_integer(cfg.seed, 0, 2**63):
        raise ConfigError("seed", cfg.seed, "an integer in [0, 2**63)")
    c, s = cfg.controller, cfg.sim
    for key in ("dt", "k1", "k2", "k3", "tau2", "tau3", "tau_delta", "k_v", "prefilter_omega", "prefilter_zeta"):
        _positive(f"controller.{key}", getattr(c, key))
    if c.k_vi < 0:
        raise ConfigError("controller.k_vi", c.k_vi, "a number >= 0")
    if not c.alpha_min_deg < c.alpha_max_deg:
        raise ConfigError("controller.alpha_max_deg", c.alpha_max_deg, f"> controller.alpha_min_deg = {c.alpha_min_deg}")
    if not 0 < c.mu_max_deg < 85:
        raise ConfigError("controller.mu_max_deg", c.mu_max_deg, "in (0, 85) deg")
    if cfg.logger.histograms < 1:
        raise ConfigError("logger.histograms", cfg.logger.histograms, "an integer >= 1")
    if not isinstance(cfg.logger.figure_processes, int) or cfg.logger.figure_processes < 0:
        raise ConfigError("logger.figure_processes", cfg.logger.figure_processes,
                          "an integer >= 0 (0: one per CPU the run may use; 1: drawn in the run's process)")
    if cfg.logger.flush_s < 0:
        raise ConfigError("logger.flush_s", cfg.logger.flush_s, "a number of seconds >= 0 (0: after every sample)")
    if not (isinstance(c.newton_iterations, int) and c.newton_iterations >= 1):
        raise ConfigError("controller.newton_iterations", c.newton_iterations, "an integer >= 1")
    _positive("sim.dt", s.dt)
    ratio = c.dt / s.dt
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        raise ConfigError("controller.dt", c.dt, f"a positive integer multiple of sim.dt = {s.dt}")
    for key, tau in (("controller.tau2", c.tau2), ("controller.tau3", c.tau3)):
        if tau < s.dt:
            raise ConfigError(key, tau, f">= sim.dt = {s.dt} s (a filter faster than the step is not resolved)")
    if not (isinstance(s.batch_size, int) and s.batch_size >= 1):
        raise ConfigError("sim.batch_size", s.batch_size, "an integer >= 1")
    if s.dtype not in ("float32", "float64"):
        raise ConfigError("sim.dtype", s.dtype, "'float32' or 'float64'")
    if s.integrator not in INTEGRATORS:
        raise ConfigError("sim.integrator", s.integrator, f"one of {sorted(INTEGRATORS)}")
    compile_mode(s.compile)
    e = s.envelope
    for key in ("alpha_max_deg", "beta_max_deg", "rate_max_rad_s", "mach_min"):
        _positive(f"sim.envelope.{key}", getattr(e, key))
    if not e.mach_min < e.mach_max:
        raise ConfigError("sim.envelope.mach_max", e.mach_max, f"> sim.envelope.mach_min = {e.mach_min}")
    if not 0.0 <= e.altitude_min < e.altitude_max <= 86_000.0:
        raise ConfigError("sim.envelope.altitude_max", e.altitude_max,
                          f"in (sim.envelope.altitude_min = {e.altitude_min}, 86000] m (the US-1976 range)")
    if s.log_dt < 0:
        raise ConfigError("sim.log_dt", s.log_dt, "a number >= 0 (0: no trajectory logging)")
    if s.duration is not None:
        _positive("sim.duration", s.duration)
    _positive("scenario.duration", cfg.scenario.duration)
    for key, v in (("sim.duration", s.duration if s.duration is not None else cfg.scenario.duration),
                   ("sim.log_dt", s.log_dt)):
        n = v / c.dt
        if abs(n - round(n)) > 1e-6 * max(1.0, n):  # the run advances in whole controller periods
            raise ConfigError(key if key != "sim.duration" or s.duration is not None else "scenario.duration", v,
                              f"a multiple of controller.dt = {c.dt} s (the run advances in whole controller periods)")
    if s.env_ids:
        if len(s.env_ids) != s.batch_size:
            raise ConfigError("sim.batch_size", s.batch_size, f"len(sim.env_ids) = {len(s.env_ids)}")
        if not all(_checks.is_integer(i, 0) for i in s.env_ids) or len(set(s.env_ids)) != len(s.env_ids):
            raise ConfigError("sim.env_ids", list(s.env_ids), "distinct environment indices >= 0")
    if not (s.device == "cpu" or s.device.startswith("cuda")):
        raise ConfigError("sim.device", s.device, "'cpu' or 'cuda[:N]'")
    if s.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError("sim.device", s.device, "an available device (torch.cuda.is_available() is False)")
    if not cfg.scenario._target_ and cfg.scenario.name not in SCENARIOS:
        raise ConfigError("scenario.name", cfg.scenario.name, f"one of {sorted(SCENARIOS)}, or a scenario of your own "
                          "by scenario._target_")
    build_scenario(cfg.scenario)  # checks the built-in's params, or the user's callable, its keywords and result
    if not 4.0 <= cfg.scenario.mach <= 24.0:
        raise ConfigError("scenario.mach", cfg.scenario.mach, "in [4, 24], the range of the hypersonic fits")
    if not 0 <= cfg.scenario.altitude <= 80_000:
        raise ConfigError("scenario.altitude", cfg.scenario.altitude, "in [0, 80000] m")
    for k in cfg.uncertainty.overrides:
        if not str(k).isdigit():
            raise ConfigError(f"uncertainty.overrides.{k}", cfg.uncertainty.overrides[k], "an environment index key")
    uncertainty_spec(cfg)  # checks every range, amplitude and override, naming uncertainty.<key>
    _validate_feasibility(cfg)
    for loop in ("loop1", "loop2", "loop3"):
        a: LoopApproximatorConfig = getattr(cfg.approximator, loop)
        p = f"approximator.{loop}"
        if not a._target_ and a.kind not in APPROXIMATORS:
            raise ConfigError(f"{p}.kind", a.kind, f"one of {sorted(APPROXIMATORS)} (or a class by {p}._target_)")
        approximator_arguments(a, cfg.seed, p)  # the class imports, and params names its keywords
        if a.modification not in MODIFICATIONS:
            raise ConfigError(f"{p}.modification", a.modification, f"one of {list(MODIFICATIONS)}")
        if a.activation not in ACTIVATIONS:
            raise ConfigError(f"{p}.activation", a.activation, f"one of {list(ACTIVATIONS)}")
        for name in a.inputs:
            if name not in FEATURES:
                raise ConfigError(f"{p}.inputs", name, f"feature names from {sorted(FEATURES)}")
        if len(a.scales) != len(a.inputs) or not a.inputs:
            raise ConfigError(f"{p}.scales", list(a.scales), f"{len(a.inputs)} positive scales, one per input")
        for i, v in enumerate(a.scales):
            _positive(f"{p}.scales[{i}]", v)
        for key in ("gamma_w", "gamma_v", "gamma_c", "gamma_s", "eta", "width", "init_scale"):
            _positive(f"{p}.{key}", getattr(a, key))
        for key in ("sigma_w", "sigma_v", "sigma_c", "sigma_s", "c0"):
            if getattr(a, key) < 0:
                raise ConfigError(f"{p}.{key}", getattr(a, key), "a number >= 0")
        for key in ("hidden", "centres_per_dim"):
            if not (isinstance(getattr(a, key), int) and getattr(a, key) >= 1):
                raise ConfigError(f"{p}.{key}", getattr(a, key), "an integer >= 1")
    for key in ("tau", "max_deflection_deg", "max_rate_deg_s"):
        _positive(f"actuator.{key}", getattr(cfg.actuator, key))
    if cfg.actuator.max_deflection_deg > 20.0:  # Keshmiri 2005: the control-increment fits hold for |delta| <= 20 deg
        raise ConfigError("actuator.max_deflection_deg", cfg.actuator.max_deflection_deg,
                          "a limit <= 20 deg, the validity range of the control-increment fits")
    _validate_faults(cfg)
    _validate_objective(cfg)
    _validate_grid(cfg)


def _validate_objective(cfg: ExperimentConfig) -> None:
    """``objective``: channels the scenario tracks, weights >= 0, and every period sampled when it prunes."""
    o = cfg.objective
    mode = build_scenario(cfg.scenario).mode
    tracked = OBJECTIVE_CHANNELS if mode == "flight_path" else OBJECTIVE_CHANNELS[:3]
    if not o.channels or len(set(o.channels)) != len(o.channels):
        raise ConfigError("objective.channels", list(o.channels), f"distinct channels from {list(tracked)}")
    for c in o.channels:
        if c not in tracked:
            raise ConfigError("objective.channels", list(o.channels),
                              f"channels from {list(tracked)} (scenario {cfg.scenario.name!r} flies {mode} mode)")
    for key in ("effort_weight", "rate_weight"):
        if not getattr(o, key) >= 0:
            raise ConfigError(f"objective.{key}", getattr(o, key), "a weight >= 0")
    _positive("objective.divergence_value", o.divergence_value)
    if o.prune and abs(cfg.sim.log_dt - cfg.controller.dt) > 1e-12:
        raise ConfigError("sim.log_dt", cfg.sim.log_dt, f"controller.dt = {cfg.controller.dt} s when objective.prune="
                          "true: the pruning bound sums every controller period's errors (+tune=gains sets it)")


def _validate_grid(cfg: ExperimentConfig) -> None:
    """The grid's keys and lists (:func:`~hsuav_torch.experiment.grid.parameter_grid`), and every point as a config of its
    own: a value out of its range is reported as ``grid.<key>``."""
    grid = parameter_grid(cfg)
    for point in grid.points if grid is not None else ():
        try:
            validate(point_config(cfg, point))
        except ConfigError as err:
            if err.key in point:
                raise ConfigError(f"grid.{err.key}", err.value, err.expected) from None
            raise


def batch_size(cfg: ExperimentConfig) -> int:
    """The environments of a run: ``sim.batch_size`` times the number of points of its grid (1 without one)."""
    grid = parameter_grid(cfg)
    return cfg.sim.batch_size * (grid.size if grid is not None else 1)


def run_duration(cfg: ExperimentConfig) -> float:
    """The simulated time of a run (s): ``sim.duration``, or the scenario's duration when it is None."""
    return cfg.sim.duration if cfg.sim.duration is not None else cfg.scenario.duration


def env_ids(cfg: ExperimentConfig) -> Sequence[int]:
    """The environment indices of a run's batch positions: ``sim.env_ids``, or ``range(sim.batch_size)`` (lazy: B may
    be huge), repeated for every point of its grid (each point flies the same environments)."""
    ids = list(cfg.sim.env_ids) or range(cfg.sim.batch_size)
    grid = parameter_grid(cfg)
    return ids if grid is None else grid.environment_ids(ids)


def _validate_feasibility(cfg: ExperimentConfig) -> None:
    f = cfg.sim.feasibility
    if f.infeasible not in ("keep", "resample"):
        raise ConfigError("sim.feasibility.infeasible", f.infeasible, "'keep' or 'resample'")
    if not (_checks.is_real(f.margin_deg) and 0 <= f.margin_deg < cfg.actuator.max_deflection_deg):
        raise ConfigError("sim.feasibility.margin_deg", f.margin_deg,
                          f"a margin in [0, actuator.max_deflection_deg = {cfg.actuator.max_deflection_deg:g}) deg")
    if not _checks.is_integer(f.max_resample_rounds, 1):
        raise ConfigError("sim.feasibility.max_resample_rounds", f.max_resample_rounds, "an integer >= 1")
    if f.infeasible == "resample":
        if not f.screen:
            raise ConfigError("sim.feasibility.infeasible", f.infeasible, "'keep' with sim.feasibility.screen=false "
                              "(resampling needs the screen)")
        grid = parameter_grid(cfg)
        if grid is not None and "seed" in grid.keys:
            raise ConfigError("sim.feasibility.infeasible", f.infeasible, "'keep' with a grid over seeds (each point "
                              "then flies other vehicles; resample per run instead)")


def _validate_faults(cfg: ExperimentConfig) -> None:

    f = cfg.faults
    ids = env_ids(cfg)
    for i, env in enumerate(f.envs):
        if not (isinstance(env, int) and env in ids):
            where = f"[0, {cfg.sim.batch_size})" if not cfg.sim.env_ids else f"sim.env_ids = {ids}"
            raise ConfigError(f"faults.envs[{i}]", env, f"an environment index of this run, in {where}")
    for key, table, lo, hi in (("effectiveness", f.effectiveness, 0.0, 1.0), ("bias_deg", f.bias_deg, -20.0, 20.0)):
        for name, v in table.items():
            if name not in SURFACES:
                raise ConfigError(f"faults.{key}.{name}", v, f"a surface in {list(SURFACES)}")
            if not lo <= v <= hi:
                raise ConfigError(f"faults.{key}.{name}", v, f"in [{lo}, {hi}]")
    if f.stuck_surface and f.stuck_surface not in SURFACES:
        raise ConfigError("faults.stuck_surface", f.stuck_surface, f"'' or a surface in {list(SURFACES)}")
    if f.stuck_at_deg is not None and abs(f.stuck_at_deg) > cfg.actuator.max_deflection_deg:
        raise ConfigError("faults.stuck_at_deg", f.stuck_at_deg, f"within +-{cfg.actuator.max_deflection_deg} deg")
    for key, table in (("sensor_noise", f.sensor_noise), ("sensor_bias", f.sensor_bias)):
        for name, v in table.items():
            if name not in SENSOR_CHANNELS:
                raise ConfigError(f"faults.{key}.{name}", v, f"a state name in {list(SENSOR_CHANNELS)}")
            if key == "sensor_noise" and v < 0:
                raise ConfigError(f"faults.{key}.{name}", v, "a standard deviation >= 0")
    if len(f.moment_amplitude) != 3:
        raise ConfigError("faults.moment_amplitude", list(f.moment_amplitude), "three moments [l, m, n] in N m")
    if f.moment_shape not in ("gust", "sine"):
        raise ConfigError("faults.moment_shape", f.moment_shape, "'gust' or 'sine'")
    _positive("faults.moment_length", f.moment_length)
    if f.onset_time < 0 or f.moment_start < 0:
        raise ConfigError("faults.onset_time" if f.onset_time < 0 else "faults.moment_start",
                          min(f.onset_time, f.moment_start), "a time >= 0 s")
