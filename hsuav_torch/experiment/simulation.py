"""A run from a config: the plant, controller and scenario built from an :class:`ExperimentConfig`, flown for the
whole batch by the closed loop of :mod:`hsuav_torch.sim.closed_loop`, with the run's logging, divergence records
and interruption."""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import threading
import time
import typing
from typing import Any, Iterator, Sequence

import torch
from omegaconf import DictConfig, OmegaConf
from torch import Tensor

from .._lowering import SMALL_BATCH, PrecompiledStep
from ..control.dsc import DynamicSurfaceController
from ..errors import ConfigError
from ..sim.closed_loop import ControllerPeriod, own
from ..sim.faults import Faults
from ..sim.feasibility import Feasibility, screen
from ..sim.metrics import DIVERGENCE_REASONS, lyapunov_fit
from ..sim.plant import ActuatedPlant
from ..sim.result import Sample, SignalRecorder, SimResult
from ..sim.scenarios import check_commands
from ..vehicle import WingedCone, trim
from ..vehicle.state import STATE_NAMES, stacked
from .budget import check_memory
from .config import ExperimentConfig, batch_size, compile_mode, env_ids, run_duration, uncertainty_spec, validate
from .grid import ParameterGrid, parameter_grid
from .instantiate import build_approximators, build_scenario

__all__ = ["simulate", "intra_op_threads", "as_experiment_config", "build", "command_limits", "controller_period"]

log = logging.getLogger(__name__)
DTYPES = {"float32": torch.float32, "float64": torch.float64}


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


def as_experiment_config(cfg: ExperimentConfig | DictConfig | dict) -> ExperimentConfig:
    """A validated :class:`ExperimentConfig` from a dataclass, an OmegaConf object or a dict."""
    if not isinstance(cfg, ExperimentConfig):
        unknown = _unknown_key(cfg, ExperimentConfig) if hasattr(cfg, "keys") else None
        if unknown:
            raise ConfigError(unknown, OmegaConf.select(OmegaConf.create(cfg) if isinstance(cfg, dict) else cfg, unknown),
                              "a key of the schema (hsuav_torch.experiment.config.ExperimentConfig): no such key")
        try:
            merged = OmegaConf.merge(OmegaConf.structured(ExperimentConfig), cfg)
        except Exception as err:  # omegaconf's ValidationError / ConfigKeyError name the key
            raise ConfigError(getattr(err, "full_key", "config"), getattr(err, "object_type_str", "?"),
                              str(err).splitlines()[0]) from err
        cfg = OmegaConf.to_object(merged)
    validate(cfg)
    return cfg


def build(cfg: ExperimentConfig):
    """Plant, actuated plant, controller, scenario and nominal trim of a validated config.

    With a grid (:mod:`~hsuav_torch.experiment.grid`) the batch holds every point's ``sim.batch_size`` environments, point
    after point, the same environments (uncertainty draws, faults, sensor noise) in each, and the controller gets
    the points' values as per-environment parameters."""
    dtype = DTYPES[cfg.sim.dtype]
    grid = parameter_grid(cfg)
    B = batch_size(cfg)
    ids = list(env_ids(cfg)) if cfg.sim.env_ids or grid is not None else None  # None: 0 .. B - 1
    seed = cfg.seed if grid is None else grid.seeds(cfg.seed)  # one per environment with a grid over seeds
    vehicle = WingedCone(cfg.vehicle.preset, B,
                         uncertainty_spec(cfg), seed,
                         cfg.vehicle.aero_corrections, device=cfg.sim.device, dtype=dtype, env_ids=ids)
    tr = trim(vehicle.nominal(1), mach=cfg.scenario.mach, altitude=cfg.scenario.altitude)
    scenario = build_scenario(cfg.scenario)
    check_commands(scenario, tr, run_duration(cfg), "scenario._target_" if cfg.scenario._target_ else "scenario.name")
    faults = Faults(cfg.faults, B, dtype, vehicle.device, seed, ids)
    plant = ActuatedPlant(vehicle, cfg.actuator, cfg.sim.integrator, faults)
    loops = {k: getattr(cfg.approximator, k) for k in ("loop1", "loop2", "loop3")}
    values = {} if grid is None else {k: grid.values(k, dtype, vehicle.device) for k in grid.keys if k != "seed"}
    approximators = build_approximators(loops, B, seed, dtype, vehicle.device,
                                        {k: v for k, v in values.items() if k.startswith("approximator.")})
    controller = DynamicSurfaceController(vehicle.nominal(), cfg.controller, loops, tr,
                                          math.radians(cfg.actuator.max_deflection_deg), approximators, scenario.mode,
                                          {k.removeprefix("controller."): v for k, v in values.items()
                                           if k.startswith("controller.")})
    return vehicle, plant, controller, scenario, tr


def screen_feasibility(cfg: ExperimentConfig, vehicle: WingedCone, scenario, tr) -> Feasibility:
    """The feasibility screen (:func:`~hsuav_torch.sim.feasibility.screen`) of every environment of ``vehicle`` for the
    scenario of ``cfg`` at its flight condition, surface limit and ``sim.feasibility.margin_deg``. Without a grid over
    seeds every grid point flies the same vehicles: the first point's are screened and the verdict repeated."""
    grid = parameter_grid(cfg)
    n = cfg.sim.batch_size if grid is None or "seed" not in grid.keys else vehicle.batch_size
    f = _screen(cfg, vehicle if n == vehicle.batch_size else vehicle.select(slice(0, n)), scenario, tr)
    return f.repeated(vehicle.batch_size // n)


def _screen(cfg: ExperimentConfig, vehicle: WingedCone, scenario, tr) -> Feasibility:
    return screen(vehicle, scenario, tr, run_duration(cfg), cfg.scenario.mach, cfg.scenario.altitude,
                  math.radians(cfg.actuator.max_deflection_deg), math.radians(cfg.sim.feasibility.margin_deg))


def _resample(cfg: ExperimentConfig, feasibility: Feasibility, scenario, tr
              ) -> tuple[ExperimentConfig, Feasibility, list[dict]]:
    """(the config with ``sim.env_ids`` set so that every infeasible environment is replaced by a feasible one, the
    verdict for those, the replacements ``[{"env", "replaced_by", "reason"}]``). Candidates are the environment
    indices past the batch's, in order, screened a batch at a time for ``sim.feasibility.max_resample_rounds``
    rounds; an environment named by ``faults.envs`` or ``uncertainty.overrides`` is kept (the setting names it)."""
    ids = list(cfg.sim.env_ids) or list(range(cfg.sim.batch_size))
    pinned = set(cfg.faults.envs) | {int(k) for k in cfg.uncertainty.overrides}
    pending = [i for i in range(len(ids)) if not bool(feasibility.feasible[i]) and ids[i] not in pinned]
    feasible, reasons = feasibility.feasible[:len(ids)].clone(), list(feasibility.reasons[:len(ids)])
    next_id, replaced, spec = max(ids) + 1, [], uncertainty_spec(cfg)
    for _ in range(cfg.sim.feasibility.max_resample_rounds):
        if not pending:
            break
        candidates = list(range(next_id, next_id + len(pending)))
        next_id += len(pending)
        v = WingedCone(cfg.vehicle.preset, len(candidates), spec, cfg.seed, cfg.vehicle.aero_corrections,
                       dtype=torch.float64, env_ids=candidates)
        f = _screen(cfg, v, scenario, tr)
        still = []
        for i, c, ok in zip(pending, candidates, f.feasible.tolist()):
            if ok:
                replaced.append({"env": ids[i], "replaced_by": c, "reason": reasons[i]})
                ids[i], feasible[i], reasons[i] = c, True, ""
            else:
                still.append(i)
        pending = still
    if pending:
        log.warning("sim.feasibility.infeasible=resample: %d environments still infeasible after %d rounds; flown "
                    "and reported as infeasible", len(pending), cfg.sim.feasibility.max_resample_rounds)
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, env_ids=ids))
    base = Feasibility(feasible, reasons, feasibility.conditions, feasibility.margin_deg)
    return cfg, base.repeated(len(feasibility.reasons) // len(ids)), replaced


def screened_build(cfg: ExperimentConfig):
    """:func:`build` after the feasibility screen: ``(cfg, (vehicle, plant, controller, scenario, trim), record)``,
    with ``cfg`` the config flown (``sim.env_ids`` changed by ``sim.feasibility.infeasible=resample``) and ``record``
    None without the screen, else ``{"feasibility": Feasibility, "resampled": [...]}``."""
    built = build(cfg)
    if not cfg.sim.feasibility.screen:
        return cfg, built, None
    feasibility = screen_feasibility(cfg, built[0], built[3], built[4])
    replaced: list[dict] = []
    if cfg.sim.feasibility.infeasible == "resample" and feasibility.n_infeasible:
        cfg, feasibility, replaced = _resample(cfg, feasibility, built[3], built[4])
        built = build(cfg)
    if feasibility.n_infeasible:
        first = feasibility.infeasible(list(env_ids(cfg)))[0]
        log.info("feasibility screen: %d of %d environments cannot be trimmed over the scenario's commands "
                 "(flown, reported apart, left out of the statistics), e.g. environment %s: %s",
                 feasibility.n_infeasible, len(feasibility.reasons), first["env"], first["reason"])
    return cfg, built, {"feasibility": feasibility, "resampled": replaced}


def command_limits(cfg: ExperimentConfig) -> dict[str, tuple[float, float]]:
    """The range (rad) of each command the controller of ``cfg`` can fly: alpha within the trimmable range
    (``controller.alpha_min_deg``, ``alpha_max_deg``), |mu| <= ``controller.mu_max_deg``, |beta|, |gamma| <= 5 deg."""
    c = cfg.controller
    return {"alpha_c": (math.radians(c.alpha_min_deg), math.radians(c.alpha_max_deg)),
            "mu_c": (-math.radians(c.mu_max_deg), math.radians(c.mu_max_deg)),
            "beta_c": (-math.radians(5.0), math.radians(5.0)),
            "gamma_c": (-math.radians(5.0), math.radians(5.0))}


def controller_period(cfg: ExperimentConfig, plant: ActuatedPlant, ctrl: DynamicSurfaceController, scenario, tr,
                      n_periods: int, outputs: str = "telemetry", point_size: int | None = None
                      ) -> tuple[ControllerPeriod, Any, Any]:
    """(period, initial carry, commands) of :meth:`ControllerPeriod.at_trim` for the objects :func:`build` made of
    ``cfg``, with its steps, envelope and command limits."""
    return ControllerPeriod.at_trim(plant, ctrl, scenario, tr, n_periods, dt=cfg.sim.dt, dtc=cfg.controller.dt,
                                    envelope=cfg.sim.envelope, limits=command_limits(cfg),
                                    params=cfg.scenario.params, outputs=outputs,
                                    approximation=cfg.sim.approximation_metrics, point_size=point_size)


def simulate(cfg: ExperimentConfig | DictConfig | dict, progress: Any = None,
             stop: threading.Event | None = None, on_sample: Any = None, on_screen: Any = None) -> SimResult:
    """Run plant + actuators + controller for a batch and return signals and metrics.

    Parameters
    ----------
    cfg : ExperimentConfig, OmegaConf object or dict (merged onto the defaults, validated first).
    progress : optional callable (fraction done) for a progress bar.
    stop : optional event; once set, the run ends after the current controller period (after the first one at
        the earliest), as a KeyboardInterrupt would: what was simulated is returned, marked ``partial``. The
        command-line app sets it from SIGINT/SIGTERM handlers, so that a signal never interrupts the run halfway
        through an operation.
    on_sample : optional callable (t [s], signals) called at every logged sample while the run goes, with
        ``signals`` the sample as recorded, a :class:`~hsuav_torch.sim.result.Sample`: a mapping name -> (Tensor
        [B, n], component names) that also holds its blocks; the app streams it to TensorBoard.
    on_screen : optional callable (feasible: bool Tensor [B]) called once the feasibility screen has run (the pruning
        averages its bound over the feasible environments, as the objective does).

    Returns
    -------
    SimResult
        ``signals`` decimated to ``sim.log_dt`` (x, u, u_cmd, references, z1/z2/z3, approximator
        outputs, weight norms, lyapunov, W3 of environment 0), ``metrics`` per environment (see
        :class:`~hsuav_torch.sim.metrics.StreamingMetrics`), ``info`` with wall time, env-steps, trim and
        the divergence record of each diverged environment (its index, time, reason, state, uncertainty
        multipliers, and the overrides that rerun it alone).

    Raises
    ------
    ConfigError
        An invalid config, or a run that cannot fit the machine's memory (:func:`~hsuav_torch.experiment.budget.check_memory`),
        before anything is allocated.
    """
    cfg = as_experiment_config(cfg)
    check_memory(cfg)
    with intra_op_threads(batch_size(cfg)):
        return _simulate(cfg, progress, stop, on_sample, on_screen)


@contextlib.contextmanager
def intra_op_threads(batch: int) -> Iterator[None]:
    """A run of ``batch`` environments on one intra-op thread below :data:`~hsuav_torch._lowering.SMALL_BATCH`
    (restored afterwards), as the compiled small-batch period's own kernels are. Its tensors are too small for
    threads to pay, but BLAS threads its matrix products (the approximators' layers: ``aten::mm``) all the same,
    and with the other cores busy (a second job of a sweep, the other worker of the tests) each product then waits
    for a thread to be scheduled: 1.9 ms a product. An eager run of 1 s at B = 8 with the other core busy took 16.3 s
    on two threads and 5.1 s on one; alone, 6.3 s on two (2-core AMD EPYC, session 19)."""
    if batch >= SMALL_BATCH:
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _simulate(cfg: ExperimentConfig, progress: Any, stop: threading.Event | None, on_sample: Any, on_screen: Any
              ) -> SimResult:
    """:func:`simulate` of a validated ``cfg`` that fits the memory."""
    cfg, (vehicle, plant, ctrl, scenario, tr), screened = screened_build(cfg)
    if on_screen is not None and screened is not None:
        on_screen(screened["feasibility"].feasible)
    ids = env_ids(cfg)
    grid = parameter_grid(cfg)
    B, dtc = vehicle.batch_size, cfg.controller.dt
    duration = run_duration(cfg)
    n_ctrl = round(duration / dtc)
    every = max(round(cfg.sim.log_dt / dtc), 1) if cfg.sim.log_dt > 0 else 0  # 0: no trajectory logging
    rec = SignalRecorder(n_ctrl // every + 1) if every else None
    period, carry, table = controller_period(cfg, plant, ctrl, scenario, tr, n_ctrl + 1,
                                             outputs="state" if rec is None else "sample",
                                             point_size=cfg.sim.batch_size)
    mode = compile_mode(cfg.sim.compile)
    fast = PrecompiledStep(period, B) if mode != "never" else None
    run_period = period
    exits_before = vehicle.validity_exits.clone()
    records: list[dict] = []
    interrupted = None
    start = time.perf_counter()
    k = 0
    estimate_at = start + 5.0  # s of wall time after which the run's wall time is estimated and logged
    rate_from = (0, start)  # (period, time) from which the estimate's rate is measured
    grad_mode = torch.inference_mode() if fast is None else torch.no_grad()  # compiled graphs reject inference tensors
    with grad_mode:
        try:
            for k in range(n_ctrl + 1):
                if k and stop is not None and stop.is_set():
                    raise KeyboardInterrupt("stop requested")
                t = k * dtc
                carry = period.prepare(carry, t)
                last = k == n_ctrl  # the last sample is measured, controlled and logged, not integrated
                if k == 1:
                    eager_from = time.perf_counter()
                if fast is not None and run_period is period and k in (0, AUTO_DECIDE_AT) and not last:
                    eager_s = (time.perf_counter() - eager_from) / max(k - 1, 1) if k else 0.0
                    if k:  # after eager periods: one layout, no shared storage (at_trim's carry has them)
                        carry = own(carry)
                    if _fast_path_pays(mode, fast, (carry, table[k]), k, n_ctrl, eager_s):
                        run_period = fast
                if last:
                    carry, out = period.finish(carry, table[k])
                else:
                    carry, out = run_period(carry, table[k])
                if run_period is fast and k in (0, AUTO_DECIDE_AT):
                    log.info("controller period %s in %.1f s (%s)", fast.info["how"], fast.info["seconds"],
                             fast.info["path"])
                    rate_from = (k + 1, time.perf_counter())  # the estimate's rate: periods on the fast path
                if rec is not None and k % every == 0:
                    sample = _record(rec, t, period, out["sample"], out.get("weights"))
                    if on_sample is not None:
                        on_sample(t, sample)
                if last:
                    break
                if bool(out["alarm"]):  # one host check per period: a divergence or a fit-range exit
                    vehicle.validity_exits = exits_before + carry.exits
                    vehicle.warn_exits()
                    new = out["new"]
                    if bool(new.any()):
                        x_last = stacked(carry.s.vehicle)  # frozen where diverged: the state before this period
                        records += [_divergence_record(vehicle, ids, grid, i, t + dtc, int(out["reason"][i]),
                                                       x_last[i], screened and screened["feasibility"])
                                    for i in torch.nonzero(new).flatten().tolist()]
                        carry = carry._replace(metrics=period.metrics.mark_diverged(carry.metrics, new, t + dtc,
                                                                                    out["reason"]))
                if progress is not None and k % 500 == 0:
                    progress(k / n_ctrl)
                now = time.perf_counter()
                if estimate_at and k - rate_from[0] >= 50 and k % 50 == 0 and now > estimate_at:
                    rate = (k - rate_from[0]) / (now - rate_from[1])  # periods per s since the fast path started
                    log.info("%d controller periods of %d in %.1f s: about %.3g s of wall time for the run",
                             k, n_ctrl, now - start, now - start + (n_ctrl - k) / rate)
                    estimate_at = 0.0
        except KeyboardInterrupt as err:
            interrupted = err
    vehicle.validity_exits = exits_before + carry.exits
    ctrl.load_weights(carry.controller)  # the run's weights in the approximators' buffers (state_dict, the app)
    wall = time.perf_counter() - start
    info = {"wall_time_s": wall, "compile": dict(fast.info) if run_period is fast else {"how": "eager"},
            "env_steps": B * k * period.n_sub, "controller_steps": k, "t_end_s": k * dtc,
            "trim": {"alpha_deg": math.degrees(tr.alpha.item()), "delta_e_deg": math.degrees(tr.delta_e.item()),
                     "throttle": tr.throttle.item(), "V": tr.x[0, 3].item()},
            "scenario": scenario.description, "mode": scenario.mode, "divergences": records, "env_ids": list(ids),
            "fit_range_exit_steps": vehicle.validity_exits.cpu(), "channels": period.metrics.channels}
    if grid is not None:
        info["grid"] = grid
    if screened is not None:
        f = screened["feasibility"]
        info["feasibility"] = {"screened": True, "margin_deg": f.margin_deg, "conditions": f.conditions,
                               "reasons": f.reasons, "resampled": screened["resampled"],
                               "env_ids": list(cfg.sim.env_ids)}
    else:
        info["feasibility"] = {"screened": False}
    base = SimResult(time=torch.zeros(0), signals={}) if rec is None else rec.result()
    base.metrics = period.metrics.per_env(carry.metrics)
    if screened is not None:
        base.metrics["feasible"] = screened["feasibility"].feasible.to(torch.float64)
    # The ultimate bound, fitted to the logged composite Lyapunov value (NaN without logging, and for diverged
    # environments: after divergence the controller goes on stepping on a frozen state).
    v = base.signal("lyapunov", "V") if "lyapunov" in base.signals else torch.zeros(0, B, dtype=torch.float64)
    diverged = base.metrics["diverged"] > 0.5
    base.metrics.update({k: torch.where(diverged, float("nan"), f)
                         for k, f in lyapunov_fit(base.time, v.cpu()).items()})
    base.partial = interrupted is not None or k < n_ctrl
    base.info = info
    if interrupted is not None:
        base.info["interrupted"] = True
    return base


# sim.compile=auto: the run decides after this many eager periods, from their measured cost, whether compiling pays.
AUTO_DECIDE_AT = 21


def _fast_path_pays(mode: str, fast: PrecompiledStep, args: tuple, k: int, n_ctrl: int, eager_s: float) -> bool:
    """Whether the run switches to the compiled period at period ``k`` (0 or :data:`AUTO_DECIDE_AT`): always with
    ``sim.compile=true``; with ``auto``, at period 0 if a compiled period of this structure is on disk, and at
    :data:`AUTO_DECIDE_AT` if the rest of the run would take longer eagerly (``eager_s`` s per period, measured)
    than a cold compile (:attr:`PrecompiledStep.cold_compile_s`)."""
    if mode == "always" or fast.on_disk(args):
        return True
    if k < AUTO_DECIDE_AT:
        return False
    remaining = (n_ctrl - k) * eager_s
    if remaining > fast.cold_compile_s:
        log.info("compiling the controller period: the rest of the run would take ~%.0f s eagerly", remaining)
        return True
    return False


def _divergence_record(vehicle: WingedCone, ids: Sequence[int], grid: ParameterGrid | None, i: int, t: float,
                       reason: int, x: Tensor, feasibility: Feasibility | None = None) -> dict:
    """What metrics.json keeps of environment ``i`` (batch position) diverging at ``t`` (s) in state ``x`` [12]: its
    index, time, reason, state, uncertainty multipliers and structured errors, the overrides that rerun it alone
    (with a grid: its point, whose values the overrides set) and, after the screen, whether it is a controller
    failure (``"feasible": true``) or a vehicle the screen found untrimmable (``"infeasible_reason"``)."""
    env = ids[i]
    rerun = [f"sim.env_ids=[{env}]", "sim.batch_size=1"]
    record = {"env": env, "time_s": t, "reason": DIVERGENCE_REASONS[reason],
              "state": dict(zip(STATE_NAMES, x.double().tolist())),
              "multipliers": {n: float(m[i]) for n, m in vehicle.multipliers.items()},
              "structured_errors": {n: float(e[i]) for n, e in vehicle.errors.items()}}
    if feasibility is not None:
        record["feasible"] = bool(feasibility.feasible[i])
        if not record["feasible"]:
            record["infeasible_reason"] = feasibility.reasons[i]
    if grid is not None:
        g = grid.point(i)
        record["grid_point"] = g
        rerun += grid.overrides(g)
    record["rerun"] = " ".join(rerun)
    return record


def _record(rec: SignalRecorder, t: float, period: ControllerPeriod, sample: Tensor, weights: Tensor | None
            ) -> Sample:
    """Record one sample of every logged signal, in two blocks: the period's ``sample`` [B, n] (columns as
    :attr:`ControllerPeriod.layout`) and ``weights`` [G, k], the approximators' adapted tensors of each grid point's
    environment 0 (:attr:`ControllerPeriod.weight_layout`; None without adapted tensors). Returns the sample."""
    blocks = [(sample, period.layout)] + ([(weights, period.weight_layout)] if weights is not None else [])
    rec.record(t, *blocks)
    return Sample(blocks)
