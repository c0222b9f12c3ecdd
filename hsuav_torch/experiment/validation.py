"""The checks of a config's values: every range, name and combination, each error a :class:`ConfigError` naming the
key. Checking builds the grid, the scenario and the uncertainty family once (their own checks run as they are
built) and hands them to :func:`hsuav_torch.experiment.plan.resolve`, which makes the run's plan of them."""

from __future__ import annotations

import math
from typing import Any

from .. import _checks
from ..approximators import APPROXIMATORS
from ..approximators.base import MODIFICATIONS
from ..approximators.mlp import ACTIVATIONS
from ..control.dsc import FEATURES
from ..errors import ConfigError
from ..integrators import INTEGRATORS
from ..sim.faults import SENSOR_CHANNELS, SURFACES
from ..sim.scenarios import SCENARIOS, Scenario
from ..vehicle.uncertainty import UncertaintySpec
from .config import OBJECTIVE_CHANNELS, ExperimentConfig, LoopApproximatorConfig
from .grid import ParameterGrid, parameter_grid, point_config
from .instantiate import approximator_arguments, build_scenario, build_uncertainty
from .progress import check_interval

__all__ = ["validate", "validated", "compile_mode"]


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
    validated(cfg)


def validated(cfg: ExperimentConfig) -> tuple[ParameterGrid | None, Scenario, UncertaintySpec]:
    """(grid or None, scenario, uncertainty family) of ``cfg``, each built once, after every check of ``cfg`` (and of
    each grid point as a config of its own) has passed; raises :class:`ConfigError` as :func:`validate`."""
    scenario, spec = _check(cfg)
    grid = parameter_grid(cfg)
    _check_grid_dependent(cfg, grid)
    for point in grid.points if grid is not None else ():
        try:
            _check(point_config(cfg, point), scenario, spec)
        except ConfigError as err:
            if err.key in point:
                raise ConfigError(f"grid.{err.key}", err.value, err.expected) from None
            raise
    return grid, scenario, spec


def _finite(key: str, v: Any) -> None:
    if isinstance(v, bool):
        return
    if isinstance(v, (int, float)) and not math.isfinite(v):
        raise ConfigError(key, v, "a finite number")


def _positive(key: str, v: Any) -> None:
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
        raise ConfigError(key, v, "a positive finite number")


def _check(cfg: ExperimentConfig, scenario: Scenario | None = None, spec: UncertaintySpec | None = None
           ) -> tuple[Scenario, UncertaintySpec]:
    """Every check of ``cfg`` but its grid's; builds its scenario and uncertainty family unless given (a grid point
    flies those of its run). Returns them."""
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
    if cfg.logger.figures:  # a bad figure setting is refused before the run, not after it, when the figures are drawn
        from .figures import figure_options  # matplotlib, only for a run that draws
        figure_options(cfg.logger)
    check_interval(cfg.sim.progress_interval_s)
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
    if scenario is None:  # checks the built-in's params, or the user's callable, its keywords and result
        scenario = build_scenario(cfg.scenario)
    if not 4.0 <= cfg.scenario.mach <= 24.0:
        raise ConfigError("scenario.mach", cfg.scenario.mach, "in [4, 24], the range of the hypersonic fits")
    if not 0 <= cfg.scenario.altitude <= 80_000:
        raise ConfigError("scenario.altitude", cfg.scenario.altitude, "in [0, 80000] m")
    for k in cfg.uncertainty.overrides:
        if not str(k).isdigit():
            raise ConfigError(f"uncertainty.overrides.{k}", cfg.uncertainty.overrides[k], "an environment index key")
    if spec is None:  # checks every range, amplitude and override, naming uncertainty.<key>
        spec = build_uncertainty(cfg.uncertainty)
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
    _validate_objective(cfg, scenario.mode)
    return scenario, spec


def _validate_objective(cfg: ExperimentConfig, mode: str) -> None:
    """``objective``: channels the scenario (flying ``mode``) tracks, weights >= 0, and every period sampled when it
    prunes."""
    o = cfg.objective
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


def _validate_feasibility(cfg: ExperimentConfig) -> None:
    f = cfg.sim.feasibility
    if f.infeasible not in ("keep", "resample"):
        raise ConfigError("sim.feasibility.infeasible", f.infeasible, "'keep' or 'resample'")
    if not (_checks.is_real(f.margin_deg) and 0 <= f.margin_deg < cfg.actuator.max_deflection_deg):
        raise ConfigError("sim.feasibility.margin_deg", f.margin_deg,
                          f"a margin in [0, actuator.max_deflection_deg = {cfg.actuator.max_deflection_deg:g}) deg")
    if not _checks.is_integer(f.max_resample_rounds, 1):
        raise ConfigError("sim.feasibility.max_resample_rounds", f.max_resample_rounds, "an integer >= 1")
    if f.infeasible == "resample" and not f.screen:
        raise ConfigError("sim.feasibility.infeasible", f.infeasible, "'keep' with sim.feasibility.screen=false "
                          "(resampling needs the screen)")


def _check_grid_dependent(cfg: ExperimentConfig, grid: ParameterGrid | None) -> None:
    """What a grid rules out: resampling infeasible vehicles when each point flies vehicles of its own seed."""
    if cfg.sim.feasibility.infeasible == "resample" and grid is not None and "seed" in grid.keys:
        raise ConfigError("sim.feasibility.infeasible", cfg.sim.feasibility.infeasible, "'keep' with a grid over "
                          "seeds (each point then flies other vehicles; resample per run instead)")


def _validate_faults(cfg: ExperimentConfig) -> None:
    f = cfg.faults
    ids = list(cfg.sim.env_ids) or range(cfg.sim.batch_size)  # every grid point flies these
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
