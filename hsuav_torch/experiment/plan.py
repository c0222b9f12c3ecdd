"""The run's plan: a config resolved once into everything a run reads (grid, batch, environments, seeds, scenario,
uncertainty family, duration, compile mode and the settings of each part), immutable. Everything below the
resolution takes the plan, never the config; a change of the run (the feasibility screen's resampled
environments) is a new plan (:meth:`RunPlan.with_env_ids`), the config is never written."""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import torch
from omegaconf import DictConfig, OmegaConf

from ..control.dsc import ControllerParams
from ..errors import ConfigError
from ..sim.closed_loop import Envelope
from ..sim.faults import FaultSpec
from ..sim.scenarios import Scenario
from ..vehicle.actuators import ActuatorParams
from ..vehicle.uncertainty import UncertaintySpec
from .config import ExperimentConfig, FeasibilityConfig, LoopApproximatorConfig, ObjectiveConfig, VehicleConfig
from .grid import ParameterGrid
from .validation import compile_mode, validated

__all__ = ["RunPlan", "resolve", "as_experiment_config", "to_schema", "run_batch_size", "run_env_ids"]

DTYPES = {"float32": torch.float32, "float64": torch.float64}


@dataclass(frozen=True, eq=False)
class RunPlan:
    """What a run flies, resolved once from its config (:func:`resolve`).

    Attributes
    ----------
    seed : the config's seed.  seeds : the seed of every batch position (a tuple [G B] with a grid over seeds),
        else ``seed``.
    grid : the parameter grid, or None.  point_size : environments per grid point (``sim.batch_size``).
    batch_size : the run's environments, G ``point_size``.
    chosen_ids : the environment indices each point flies when chosen (``sim.env_ids``, or the feasibility screen's
        replacements), else empty (0 .. ``point_size`` - 1).
    env_ids : the environment index of every batch position [G B] (a ``range`` without chosen indices or grid).
    scenario : the built scenario; ``scenario_key`` the config key that selected it; ``scenario_params`` its
        parameters; ``mach``, ``altitude`` (m) the flight condition.
    uncertainty : the uncertainty family.  pinned : environment indices a setting names (``faults.envs``,
        ``uncertainty.overrides``), kept by the resampling.
    duration : s of simulated time.  n_periods : controller periods.  log_dt : s between logged samples;
        log_every : controller periods between them (both 0: no trajectory logging).
    compile_mode : ``"auto"``, ``"always"`` or ``"never"``.
    dtype, device : of every tensor of the run.  dt : s, the plant step.  integrator : its name.
    envelope, approximation : the divergence checks, and whether the lumped uncertainty is computed.
    vehicle, actuator, controller, loops, faults, feasibility, objective : the settings of each part.
    """

    seed: int
    seeds: int | tuple[int, ...]
    grid: ParameterGrid | None
    point_size: int
    batch_size: int
    chosen_ids: tuple[int, ...]
    env_ids: Sequence[int]
    scenario: Scenario
    scenario_key: str
    scenario_params: Mapping[str, Any]
    mach: float
    altitude: float
    uncertainty: UncertaintySpec
    pinned: frozenset[int]
    duration: float
    n_periods: int
    log_dt: float
    log_every: int
    compile_mode: str
    dtype: torch.dtype
    device: str
    dt: float
    integrator: str
    envelope: Envelope
    approximation: bool
    vehicle: VehicleConfig
    actuator: ActuatorParams
    controller: ControllerParams
    loops: Mapping[str, LoopApproximatorConfig]
    faults: FaultSpec
    feasibility: FeasibilityConfig
    objective: ObjectiveConfig

    @property
    def vehicle_ids(self) -> list[int] | None:
        """The environment indices the vehicles and faults are drawn for: None for 0 .. B - 1."""
        return None if isinstance(self.env_ids, range) else list(self.env_ids)

    def with_env_ids(self, ids: Sequence[int]) -> "RunPlan":
        """This plan flying the environments ``ids`` (``point_size`` of them) at every grid point."""
        chosen = tuple(int(i) for i in ids)
        return dataclasses.replace(self, chosen_ids=chosen, env_ids=run_env_ids(chosen, self.point_size, self.grid))


def run_batch_size(point_size: int, grid: ParameterGrid | None) -> int:
    """The environments of a run: ``point_size`` times the number of points of its grid (1 without one)."""
    return point_size * (grid.size if grid is not None else 1)


def run_env_ids(chosen: Sequence[int], point_size: int, grid: ParameterGrid | None) -> Sequence[int]:
    """The environment index of every batch position: ``chosen`` or ``range(point_size)`` (lazy: B may be huge),
    repeated for every point of the grid (each point flies the same environments)."""
    ids = tuple(chosen) or range(point_size)
    return ids if grid is None else grid.environment_ids(ids)


def resolve(cfg: ExperimentConfig | DictConfig | dict) -> RunPlan:
    """The plan of a run of ``cfg`` (a dataclass, an OmegaConf object or a dict merged onto the defaults), after its
    validation; raises :class:`ConfigError` naming the key of an invalid value."""
    cfg = to_schema(cfg)
    grid, scenario, spec = validated(cfg)
    s, dtc = cfg.sim, cfg.controller.dt
    duration = s.duration if s.duration is not None else cfg.scenario.duration
    chosen = tuple(int(i) for i in s.env_ids)
    return RunPlan(
        seed=cfg.seed, seeds=cfg.seed if grid is None else _seeds(grid.seeds(cfg.seed)), grid=grid,
        point_size=s.batch_size, batch_size=run_batch_size(s.batch_size, grid), chosen_ids=chosen,
        env_ids=run_env_ids(chosen, s.batch_size, grid), scenario=scenario,
        scenario_key="scenario._target_" if cfg.scenario._target_ else "scenario.name",
        scenario_params=dict(cfg.scenario.params), mach=cfg.scenario.mach, altitude=cfg.scenario.altitude,
        uncertainty=spec, pinned=frozenset(cfg.faults.envs) | {int(k) for k in cfg.uncertainty.overrides},
        duration=duration, n_periods=round(duration / dtc), log_dt=s.log_dt, log_every=max(round(s.log_dt / dtc), 1) if s.log_dt > 0
        else 0, compile_mode=compile_mode(s.compile), dtype=DTYPES[s.dtype], device=s.device, dt=s.dt,
        integrator=s.integrator, envelope=s.envelope, approximation=s.approximation_metrics, vehicle=cfg.vehicle,
        actuator=cfg.actuator, controller=cfg.controller,
        loops={k: getattr(cfg.approximator, k) for k in ("loop1", "loop2", "loop3")}, faults=cfg.faults,
        feasibility=s.feasibility, objective=cfg.objective)


def _seeds(seeds: int | list[int]) -> int | tuple[int, ...]:
    return seeds if isinstance(seeds, int) else tuple(seeds)


def as_experiment_config(cfg: ExperimentConfig | DictConfig | dict) -> ExperimentConfig:
    """A validated :class:`ExperimentConfig` from a dataclass, an OmegaConf object or a dict."""
    cfg = to_schema(cfg)
    validated(cfg)
    return cfg


def to_schema(cfg: ExperimentConfig | DictConfig | dict) -> ExperimentConfig:
    """``cfg`` as the schema's dataclass (merged onto the defaults), not yet validated."""
    if isinstance(cfg, ExperimentConfig):
        return cfg
    unknown = _unknown_key(cfg, ExperimentConfig) if hasattr(cfg, "keys") else None
    if unknown:
        raise ConfigError(unknown, OmegaConf.select(OmegaConf.create(cfg) if isinstance(cfg, dict) else cfg, unknown),
                          "a key of the schema (hsuav_torch.experiment.config.ExperimentConfig): no such key")
    try:
        merged = OmegaConf.merge(OmegaConf.structured(ExperimentConfig), cfg)
    except Exception as err:  # omegaconf's ValidationError / ConfigKeyError name the key
        raise ConfigError(getattr(err, "full_key", "config"), getattr(err, "object_type_str", "?"),
                          str(err).splitlines()[0]) from err
    return OmegaConf.to_object(merged)


def _unknown_key(node: Any, schema: type, prefix: str = "") -> str | None:
    """The first key of ``node`` (a mapping) that the dataclass ``schema`` does not declare, or None.

    OmegaConf merges a key added with Hydra's ``+`` into a structured config and ``to_object`` then drops
    it, so ``+sim.durration=5`` would pass unnoticed; dict-typed fields (``scenario.params``, ...) are
    free-form and checked by their owners."""
    hints = typing.get_type_hints(schema)
    for key in node:
        if key not in hints:
            return f"{prefix}{key}"
        sub = node[key]
        if dataclasses.is_dataclass(hints[key]) and hasattr(sub, "keys"):
            found = _unknown_key(sub, hints[key], f"{prefix}{key}.")
            if found:
                return found
    return None
