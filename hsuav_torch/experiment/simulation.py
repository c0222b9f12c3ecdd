"""A run from a config: the plant, controller and scenario built from an :class:`ExperimentConfig`, flown for the
whole batch by the closed loop of :mod:`hsuav_torch.sim.closed_loop`, with the run's logging, divergence records
and interruption."""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
import warnings
from typing import Any, Iterator, Sequence

import torch
from omegaconf import DictConfig
from torch import Tensor

from .._lowering import SMALL_BATCH, PrecompiledStep
from ..control.dsc import ControllerParams, DynamicSurfaceController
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
from .config import ExperimentConfig
from .grid import ParameterGrid
from .instantiate import build_approximators
from .plan import RunPlan, as_experiment_config, resolve

__all__ = ["simulate", "intra_op_threads", "as_experiment_config", "build", "command_limits", "controller_period"]

log = logging.getLogger(__name__)


def build(plan: RunPlan):
    """Plant, actuated plant, controller, scenario and nominal trim of a run's plan.

    With a grid (:mod:`~hsuav_torch.experiment.grid`) the batch holds every point's ``sim.batch_size`` environments, point
    after point, the same environments (uncertainty draws, faults, sensor noise) in each, and the controller gets
    the points' values as per-environment parameters."""
    B, grid, ids, dtype = plan.batch_size, plan.grid, plan.vehicle_ids, plan.dtype
    vehicle = WingedCone(plan.vehicle.preset, B, plan.uncertainty, plan.seeds, plan.vehicle.aero_corrections,
                         device=plan.device, dtype=dtype, env_ids=ids)
    tr = trim(vehicle.nominal(1), mach=plan.mach, altitude=plan.altitude)
    check_commands(plan.scenario, tr, plan.duration, plan.scenario_key)
    faults = Faults(plan.faults, B, dtype, vehicle.device, plan.seeds, ids)
    plant = ActuatedPlant(vehicle, plan.actuator, plan.integrator, faults)
    values = {} if grid is None else {k: grid.values(k, dtype, vehicle.device) for k in grid.keys if k != "seed"}
    approximators = build_approximators(plan.loops, B, plan.seeds, dtype, vehicle.device,
                                        {k: v for k, v in values.items() if k.startswith("approximator.")})
    controller = DynamicSurfaceController(vehicle.nominal(), plan.controller, plan.loops, tr,
                                          math.radians(plan.actuator.max_deflection_deg), approximators,
                                          plan.scenario.mode, {k.removeprefix("controller."): v
                                                               for k, v in values.items() if k.startswith("controller.")})
    return vehicle, plant, controller, plan.scenario, tr


def screen_feasibility(plan: RunPlan, vehicle: WingedCone, tr) -> Feasibility:
    """The feasibility screen (:func:`~hsuav_torch.sim.feasibility.screen`) of every environment of ``vehicle`` for the
    plan's scenario at its flight condition, surface limit and ``sim.feasibility.margin_deg``. Without a grid over
    seeds every grid point flies the same vehicles: the first point's are screened and the verdict repeated."""
    grid = plan.grid
    n = plan.point_size if grid is None or "seed" not in grid.keys else vehicle.batch_size
    f = _screen(plan, vehicle if n == vehicle.batch_size else vehicle.select(slice(0, n)), tr)
    return f.repeated(vehicle.batch_size // n)


def _screen(plan: RunPlan, vehicle: WingedCone, tr) -> Feasibility:
    return screen(vehicle, plan.scenario, tr, plan.duration, plan.mach, plan.altitude,
                  math.radians(plan.actuator.max_deflection_deg), math.radians(plan.feasibility.margin_deg))


def _resample(plan: RunPlan, feasibility: Feasibility, tr) -> tuple[RunPlan, Feasibility, list[dict]]:
    """(the plan flying a feasible environment in place of every infeasible one, the verdict for those, the
    replacements ``[{"env", "replaced_by", "reason"}]``). Candidates are the environment indices past the batch's,
    in order, screened a batch at a time for ``sim.feasibility.max_resample_rounds`` rounds; an environment named by
    ``faults.envs`` or ``uncertainty.overrides`` is kept (the setting names it)."""
    ids = list(plan.chosen_ids) or list(range(plan.point_size))
    pending = [i for i in range(len(ids)) if not bool(feasibility.feasible[i]) and ids[i] not in plan.pinned]
    feasible, reasons = feasibility.feasible[:len(ids)].clone(), list(feasibility.reasons[:len(ids)])
    next_id, replaced, rounds = max(ids) + 1, [], plan.feasibility.max_resample_rounds
    for _ in range(rounds):
        if not pending:
            break
        candidates = list(range(next_id, next_id + len(pending)))
        next_id += len(pending)
        v = WingedCone(plan.vehicle.preset, len(candidates), plan.uncertainty, plan.seed,
                       plan.vehicle.aero_corrections, dtype=torch.float64, env_ids=candidates)
        f = _screen(plan, v, tr)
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
                    "and reported as infeasible", len(pending), rounds)
    base = Feasibility(feasible, reasons, feasibility.conditions, feasibility.margin_deg)
    return plan.with_env_ids(ids), base.repeated(len(feasibility.reasons) // len(ids)), replaced


def screened_build(plan: RunPlan):
    """:func:`build` after the feasibility screen: ``(plan, (vehicle, plant, controller, scenario, trim), record)``,
    with ``plan`` the plan flown (other environments with ``sim.feasibility.infeasible=resample``) and ``record``
    None without the screen, else ``{"feasibility": Feasibility, "resampled": [...]}``."""
    built = build(plan)
    if not plan.feasibility.screen:
        return plan, built, None
    feasibility = screen_feasibility(plan, built[0], built[4])
    replaced: list[dict] = []
    if plan.feasibility.infeasible == "resample" and feasibility.n_infeasible:
        plan, feasibility, replaced = _resample(plan, feasibility, built[4])
        built = build(plan)
    if feasibility.n_infeasible:
        first = feasibility.infeasible(list(plan.env_ids))[0]
        log.info("feasibility screen: %d of %d environments cannot be trimmed over the scenario's commands "
                 "(flown, reported apart, left out of the statistics), e.g. environment %s: %s",
                 feasibility.n_infeasible, len(feasibility.reasons), first["env"], first["reason"])
    return plan, built, {"feasibility": feasibility, "resampled": replaced}


def command_limits(controller: ControllerParams) -> dict[str, tuple[float, float]]:
    """The range (rad) of each command the controller can fly: alpha within the trimmable range
    (``controller.alpha_min_deg``, ``alpha_max_deg``), |mu| <= ``controller.mu_max_deg``, |beta|, |gamma| <= 5 deg."""
    c = controller
    return {"alpha_c": (math.radians(c.alpha_min_deg), math.radians(c.alpha_max_deg)),
            "mu_c": (-math.radians(c.mu_max_deg), math.radians(c.mu_max_deg)),
            "beta_c": (-math.radians(5.0), math.radians(5.0)),
            "gamma_c": (-math.radians(5.0), math.radians(5.0))}


def controller_period(plan: RunPlan, plant: ActuatedPlant, ctrl: DynamicSurfaceController, tr, n_periods: int,
                      outputs: str = "telemetry") -> tuple[ControllerPeriod, Any, Any]:
    """(period, initial carry, commands) of :meth:`ControllerPeriod.at_trim` for the objects :func:`build` made of
    ``plan``, with its steps, envelope and command limits."""
    return ControllerPeriod.at_trim(plant, ctrl, plan.scenario, tr, n_periods, dt=plan.dt, dtc=plan.controller.dt,
                                    envelope=plan.envelope, limits=command_limits(plan.controller),
                                    params=plan.scenario_params, outputs=outputs, approximation=plan.approximation,
                                    point_size=plan.point_size)


def simulate(cfg: RunPlan | ExperimentConfig | DictConfig | dict, progress: Any = None,
             stop: threading.Event | None = None, on_sample: Any = None, on_screen: Any = None) -> SimResult:
    """Run plant + actuators + controller for a batch and return signals and metrics.

    Parameters
    ----------
    cfg : RunPlan (:func:`~hsuav_torch.experiment.plan.resolve`), or ExperimentConfig, OmegaConf object or dict
        (merged onto the defaults, validated and resolved first).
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
    plan = cfg if isinstance(cfg, RunPlan) else resolve(cfg)
    check_memory(plan)
    with intra_op_threads(plan.batch_size):
        return _simulate(plan, progress, stop, on_sample, on_screen)


@contextlib.contextmanager
def intra_op_threads(batch: int) -> Iterator[None]:
    """A run of ``batch`` environments on one intra-op thread below :data:`~hsuav_torch._lowering.SMALL_BATCH`
    (restored afterwards), as the compiled small-batch period's own kernels are. Its tensors are too small for
    threads to pay, but BLAS threads its matrix products (the approximators' layers) all the same, and with the other
    cores busy each product then waits for a thread to be scheduled (docs/performance.md)."""
    if batch >= SMALL_BATCH:
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _simulate(plan: RunPlan, progress: Any, stop: threading.Event | None, on_sample: Any, on_screen: Any
              ) -> SimResult:
    """:func:`simulate` of a plan that fits the memory."""
    plan, (vehicle, plant, ctrl, scenario, tr), screened = screened_build(plan)
    if on_screen is not None and screened is not None:
        on_screen(screened["feasibility"].feasible)
    ids, grid = plan.env_ids, plan.grid
    B, dtc, n_ctrl, every = vehicle.batch_size, plan.controller.dt, plan.n_periods, plan.log_every
    rec = SignalRecorder(n_ctrl // every + 1) if every else None
    period, carry, table = controller_period(plan, plant, ctrl, tr, n_ctrl + 1,
                                             outputs="state" if rec is None else "sample")
    mode = plan.compile_mode
    fast = PrecompiledStep(period, B) if mode != "never" else None
    run_period = period
    inputs = None
    warned_exits = False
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
                inputs = period.inputs(carry, t, table[k], inputs)
                last = k == n_ctrl  # the last sample is measured, controlled and logged, not integrated
                if k == 1:
                    eager_from = time.perf_counter()
                if fast is not None and run_period is period and k in (0, AUTO_DECIDE_AT) and not last:
                    eager_s = (time.perf_counter() - eager_from) / max(k - 1, 1) if k else 0.0
                    if k:  # after eager periods: one layout, no shared storage (at_trim's carry has them)
                        carry = own(carry)
                    if _fast_path_pays(mode, fast, (carry, inputs), k, n_ctrl, eager_s):
                        run_period = fast
                if last:
                    carry, out = period.finish(carry, inputs)
                else:
                    carry, out = run_period(carry, inputs)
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
                    warned_exits = warned_exits or _warn_exits(carry.exits)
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
    ctrl.load_weights(carry.controller)  # the run's weights in the approximators' buffers (state_dict, the app)
    wall = time.perf_counter() - start
    info = {"wall_time_s": wall, "compile": dict(fast.info) if run_period is fast else {"how": "eager"},
            "env_steps": B * k * period.n_sub, "controller_steps": k, "t_end_s": k * dtc,
            "trim": {"alpha_deg": math.degrees(tr.alpha.item()), "delta_e_deg": math.degrees(tr.delta_e.item()),
                     "throttle": tr.throttle.item(), "V": tr.x[0, 3].item()},
            "scenario": scenario.description, "mode": scenario.mode, "divergences": records, "env_ids": list(ids),
            "fit_range_exit_steps": carry.exits.cpu(), "channels": period.metrics.channels}
    if grid is not None:
        info["grid"] = grid
    if screened is not None:
        f = screened["feasibility"]
        info["feasibility"] = {"screened": True, "margin_deg": f.margin_deg, "conditions": f.conditions,
                               "reasons": f.reasons, "resampled": screened["resampled"],
                               "env_ids": list(plan.chosen_ids)}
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


def _warn_exits(exits: Tensor) -> bool:
    """Warn that environments have left the aerodynamic fits' range (``exits`` [B]: plant steps outside it); returns
    whether it warned (once a run is enough)."""
    if not bool(exits.any()):
        return False
    envs = torch.nonzero(exits).flatten()[:8].tolist()
    warnings.warn(f"WingedCone: state left the validity range of the aerodynamic fits (alpha in [-1, 12] deg, "
                  f"|delta| <= 20 deg, Mach in [4, 24]) in environments {envs}"
                  f"{' ...' if int((exits > 0).sum()) > 8 else ''}; counts per environment in the result's "
                  f"info['fit_range_exit_steps']", RuntimeWarning, stacklevel=3)
    return True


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
