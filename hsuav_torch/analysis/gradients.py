"""Gradients of a closed-loop cost with respect to the controller's and approximators' gains, by autograd.

The closed loop is the one :func:`~hsuav_torch.simulate` flies (:func:`~hsuav_torch.experiment.simulation.build` and
:class:`~hsuav_torch.sim.closed_loop.ControllerPeriod`; only the time loop around the period is written again), run
in float64 with autograd on: the
chosen gains (``controller.k2``, ``approximator.loop3.gamma_w``, ...; :func:`parameter_keys`) become leaf tensors
that require grad, shared by every environment or one per environment, and are copied into the controller's and
approximators' per-environment buffers, so that every use of them (control law, DSC filters, prefilter, adaptive
laws) is differentiated. The approximators' weights still follow their adaptive laws inside the rollout, exactly as
in a plain run (``tests/test_gradients.py`` checks the trajectory against :func:`simulate` to 1e-10): a gradient is
an analysis and design tool on top of the loop, never an optimizer of the weights.

Cost: the project's tuning objective, the one an Optuna study minimises (``objective`` in the config,
:class:`~hsuav_torch.experiment.config.ObjectiveConfig`, :func:`hsuav_torch.experiment.objective.per_environment`): per
environment, the sum over ``objective.channels`` (default alpha) of the RMS tracking errors (deg), plus
``rate_weight`` (default 5e-4) times the RMS surface rate (deg/s) and ``effort_weight`` (default 0) times the RMS
surface deflection from trim (deg), over the periods 0 .. n of the horizon; ``divergence_value`` (default 1000) for an
environment that diverged (a constant: no gradient). The closed-loop cost is the mean over the environments. The
metrics are summed from each period's outputs (what :class:`~hsuav_torch.sim.metrics.StreamingMetrics` sums, with
its arithmetic), so that they stay in the graph; the same function then scores the differentiable metrics and a plain
:func:`simulate` run's (:func:`evaluate_gains`), and the two are the same number.

Horizon: ``horizon_s`` seconds from t = 0 (``DEFAULT_HORIZON_S`` = 6 s of the manoeuvre scenario, the duration of
docs/tuning.md's Optuna study: the initial transient of an uncertain vehicle from the nominal trim, the 0.25 deg alpha
step at 2 s and the 15 deg bank step at 4 s). The graph of one 2 ms controller period holds about 1.9 MB at B = 1 (2.4 MB at B = 16; measured in
docs/gradients.md), so the full horizon is differentiated while it fits ``max_graph_gb``; beyond it (or with an
explicit ``window``) the rollout is differentiated by truncated backpropagation through time: a first pass without
autograd gives the final sums (the cost, and its derivatives with respect to the sums), a second pass backpropagates
those through each window of ``window`` periods and cuts the graph between windows (the closed-loop state,
filters, adapted weights are detached; the parameters' own graph is kept). Truncation leaves out the dependence of
a window's errors on the parameters through the state at the window's start; the value of the cost is exact.

The period is a pure function of its carry (:class:`~hsuav_torch.sim.closed_loop.PeriodCarry`: the plant, the
controller's filters, references, integral and adapted weights, the metrics' accumulators), so cutting the graph
between windows is detaching the carry, and the adaptive laws make new weights every period, which autograd
differentiates as they are.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import torch
from torch import Tensor
from torch.utils import _pytree as pytree

from .. import _checks
from ..approximators import APPROXIMATOR_PARAMETERS
from ..control.dsc import CONTROLLER_PARAMETERS, LOOP_OUTPUTS
from ..errors import ArgumentError, ConfigError
from ..experiment.plan import RunPlan, resolve
from ..experiment.grid import point_config
from ..experiment.objective import per_environment
from ..experiment.simulation import as_experiment_config, build, controller_period, simulate
from ..sim.closed_loop import tracking_errors

__all__ = ["GradientResult", "TuningResult", "closed_loop_gradient", "per_env_cost", "parameter_keys", "tune_gains",
           "evaluate_gains", "graph_bytes_per_period", "DEFAULT_HORIZON_S"]

RAD2DEG = 180.0 / math.pi
DEFAULT_HORIZON_S = 6.0
# Measured graph size of one controller period with autograd (docs/gradients.md): about 1.9 MB + 0.03 MB per
# environment (B = 1: 1.94, B = 4: 2.05, B = 16: 2.38 MB; MLP in every loop, manoeuvre scenario).
_GRAPH_BYTES_BASE, _GRAPH_BYTES_PER_ENV = 1.9e6, 0.03e6


def per_env_cost(metrics: Mapping[str, Tensor], objective) -> Tensor:
    """The cost J_i [B] of every environment from its metrics (a plain run's ``SimResult.metrics``, or the
    differentiable ones of the rollout): :func:`hsuav_torch.experiment.objective.per_environment` with ``objective``
    (an :class:`~hsuav_torch.experiment.config.ObjectiveConfig`, e.g. ``cfg.objective``), the Optuna study's definition."""

    return per_environment(dict(metrics), objective)


def parameter_keys() -> list[str]:
    """Every key whose gradient can be taken: ``controller.<name>`` (:data:`CONTROLLER_PARAMETERS`) and
    ``approximator.<loop>.<name>`` (:data:`APPROXIMATOR_PARAMETERS`, those the loop's approximator has)."""
    return ([f"controller.{k}" for k in CONTROLLER_PARAMETERS]
            + [f"approximator.{loop}.{k}" for loop in LOOP_OUTPUTS for k in APPROXIMATOR_PARAMETERS])


def graph_bytes_per_period(batch_size: int) -> float:
    """Estimated bytes of autograd graph per controller period at batch ``batch_size`` (measured, docs/gradients.md)."""
    return _GRAPH_BYTES_BASE + _GRAPH_BYTES_PER_ENV * batch_size


@dataclass
class GradientResult:
    """What :func:`closed_loop_gradient` returns.

    Attributes
    ----------
    cost : float, the closed-loop cost (mean of ``per_env`` over the environments).
    grad : dict key -> Tensor, dcost/dparameter, shaped as the parameter was given ([] shared, [B] per environment);
        empty when called with ``grad=False``; NaN where the backward pass gave a non-finite value.
    values : dict key -> Tensor, the parameters' values (detached).
    per_env : Tensor [B], every environment's cost.
    metrics : dict of Tensor [B], the plain run's metrics (:class:`~hsuav_torch.sim.metrics.StreamingMetrics`) of
        the rollout, the ones :func:`per_env_cost` reads.
    periods : int, controller periods simulated (n; n + 1 samples measured).
    window : int or None, periods per truncated-backpropagation window (None: the full horizon).
    forward_s, backward_s, wall_time_s : float, wall times (s) of the passes with autograd, and of the whole call.
    """

    cost: float
    grad: dict[str, Tensor]
    values: dict[str, Tensor]
    per_env: Tensor
    metrics: dict[str, Tensor]
    periods: int
    horizon_s: float
    window: int | None
    forward_s: float = 0.0
    backward_s: float = 0.0
    wall_time_s: float = 0.0


# --- the rollout ----------------------------------------------------------------------------------------------------
def _config(cfg, horizon_s: float | None) -> RunPlan:
    """The plan of a differentiable rollout: float64, eager, no logging, no approximation diagnostics (the lumped
    uncertainty is an observer: not part of the cost, and one more plant evaluation per period on the graph)."""
    cfg = copy.deepcopy(as_experiment_config(cfg))
    cfg.sim.dtype, cfg.sim.compile, cfg.sim.log_dt = "float64", False, 0.0
    cfg.sim.approximation_metrics = False
    cfg.objective.prune = False  # an Optuna trial's early stop: not part of the cost
    duration = horizon_s if horizon_s is not None else DEFAULT_HORIZON_S
    if not _checks.is_real(duration, lambda v: v > 0):
        raise ArgumentError("horizon_s", repr(horizon_s), "a positive number of seconds")
    cfg.sim.duration = float(duration)
    return resolve(cfg)


def _target(ctrl, key: str) -> tuple[Any, str]:
    """(module holding the buffer, buffer name) of a parameter key."""
    parts = key.split(".")
    if len(parts) == 2 and parts[0] == "controller" and parts[1] in CONTROLLER_PARAMETERS:
        return ctrl, parts[1]
    if len(parts) == 3 and parts[0] == "approximator" and parts[1] in LOOP_OUTPUTS and parts[2] in APPROXIMATOR_PARAMETERS:
        a = ctrl.approx[parts[1]]
        if parts[2] not in a._buffers:
            raise ConfigError(key, None, f"a parameter of {parts[1]}'s approximator {type(a).__qualname__} "
                              f"(it has {sorted(k for k in a._buffers if k in APPROXIMATOR_PARAMETERS)})")
        return a, parts[2]
    raise ConfigError(key, None, "a per-environment gain: one of " + ", ".join(parameter_keys()))


def _leaves(params: Mapping[str, Any], B: int) -> dict[str, Tensor]:
    """The parameters as float64 leaves that require grad: a number -> [] (shared), a tensor [] or [B] as given;
    keys and values checked (before anything is built)."""
    out = {}
    for key, v in params.items():
        parts = key.split(".")
        if not (len(parts) == 2 and parts[0] == "controller" and parts[1] in CONTROLLER_PARAMETERS
                or len(parts) == 3 and parts[0] == "approximator" and parts[1] in LOOP_OUTPUTS
                and parts[2] in APPROXIMATOR_PARAMETERS):
            raise ConfigError(key, v, "a per-environment gain: one of " + ", ".join(parameter_keys()))
        t = torch.as_tensor(v.detach() if isinstance(v, Tensor) else v, dtype=torch.float64).clone()
        if t.dim() > 1 or t.dim() == 1 and t.shape[0] != B:
            raise ConfigError(key, _checks.describe(t), f"a number, or a tensor of shape [] or [{B}]")
        zero_ok = (CONTROLLER_PARAMETERS if parts[0] == "controller" else APPROXIMATOR_PARAMETERS)[parts[-1]]
        _checks.batch_parameter(key, t, B, torch.float64, t.device, zero_ok)
        out[key] = t.requires_grad_(True)
    return out


def _detach(t: Any) -> Any:
    return pytree.tree_map(lambda v: v.detach() if isinstance(v, Tensor) else v, t)


class _Sums:
    """The differentiable sums of one pass (per environment [B]): squared tracking error of every channel, squared
    surface deflection from trim and squared surface rate (over the three surfaces), and the live samples; as
    StreamingMetrics sums them, from each period's outputs."""

    def __init__(self, channels: Sequence[str]) -> None:
        self.channels = tuple(channels)
        self.track = {c: 0.0 for c in self.channels}
        self.effort = self.rate = self.count = 0.0

    def terms(self) -> list:
        return [*self.track.values(), self.effort, self.rate]

    def add(self, out: dict, u_prev, u_trim, live: Tensor, dtc: float) -> None:
        u = out["u_meas"]
        errs = tracking_errors(out["x"], out["cmd"], out["tel"])
        w = live.double()
        for c in self.channels:
            e = errs[c].nan_to_num(0.0) * w
            self.track[c] = self.track[c] + e * e
        self.effort = self.effort + sum((u[i] - u_trim[i]).nan_to_num(0.0).pow(2) for i in range(3)) * w
        self.rate = self.rate + sum(((u[i] - u_prev[i]) / dtc).nan_to_num(0.0).pow(2) for i in range(3)) * w
        self.count = self.count + w


def _metrics_from_sums(terms: Sequence[Tensor], channels: Sequence[str], count: Tensor, diverged: Tensor
                       ) -> dict[str, Tensor]:
    """The metrics (``<c>_rms_deg``, ``effort_rms_deg``, ``rate_rms_deg_s``, ``diverged``) of the sums ``terms``
    (:meth:`_Sums.terms`), as StreamingMetrics.per_env computes them; the mean squares are clamped at 1e-300 so that a
    sum of 0 (a channel never excited) has a finite derivative (the value is unchanged above it)."""
    n = count.clamp(min=1.0)
    rms = lambda s, d: torch.sqrt(torch.clamp(s / d, min=1e-300)) * RAD2DEG  # noqa: E731
    out = {f"{c}_rms_deg": rms(t, n) for c, t in zip(channels, terms)}
    out["effort_rms_deg"], out["rate_rms_deg_s"] = rms(terms[-2], 3 * n), rms(terms[-1], 3 * n)
    out["diverged"] = diverged.double()
    return out


def _rollout(plan: RunPlan, leaves: Mapping[str, Tensor], channels: Sequence[str], window: int | None, on_window: Callable | None,
             on_period: Callable | None):
    """One pass over the horizon (autograd as the caller's grad mode). Calls ``on_window(sums)`` at the end of every
    window of ``window`` periods (and at the end), then cuts the graph there (detaches the carry); returns (sums,
    period, final carry)."""

    vehicle, plant, ctrl, scenario, tr = build(plan)
    B = plan.batch_size
    for key, leaf in leaves.items():
        owner, name = _target(ctrl, key)
        owner._buffers[name].copy_(leaf.expand(B))  # in place: the parameter buffers then carry the leaf's graph
    dtc, n = plan.controller.dt, plan.n_periods
    # After the copies: the initial state discretises the filters from the buffers as they now are.
    period, carry, table = controller_period(plan, plant, ctrl, tr, n + 1)
    sums, inputs = _Sums(channels), None
    for k in range(n + 1):  # as simulate's loop (hsuav_torch/experiment/simulation.py), without logging
        t = k * dtc
        inputs = period.inputs(carry, t, table[k], inputs)
        last = k == n
        live = ~carry.metrics["diverged"]
        u_prev = carry.u_prev
        carry, out = (period.finish if last else period)(carry, inputs)
        sums.add(out, u_prev, period.u_trim, live, dtc)
        if on_period is not None:
            on_period(k, out, carry)
        if last:
            break
        new = out["new"]
        if bool(out["alarm"]) and bool(new.any()):
            carry = carry._replace(metrics=period.metrics.mark_diverged(carry.metrics, new, t + dtc, out["reason"]))
        if window is not None and (k + 1) % window == 0 and k + 1 < n:
            on_window(sums)
            carry = _detach(carry)
            sums = _Sums(channels)
    if window is not None:
        on_window(sums)
    return sums, period, carry


def closed_loop_gradient(cfg, params: Mapping[str, float | Tensor], horizon_s: float | None = None,
                         window: int | None = None, grad: bool = True, max_graph_gb: float = 8.0,
                         on_period: Callable | None = None) -> GradientResult:
    """The closed-loop cost of ``cfg`` with the gains ``params`` and its gradient with respect to them.

    Parameters
    ----------
    cfg : ExperimentConfig, OmegaConf object or dict (as :func:`simulate`); flown in float64, eagerly, over
        ``horizon_s`` (``sim.duration`` is set to it); its ``objective`` defines the cost (module docstring).
    params : key -> value: a number (one value shared by every environment: the gradient is [] ) or a tensor [B]
        (one per environment: the gradient is [B]). Keys: :func:`parameter_keys`, e.g. ``controller.k2``,
        ``approximator.loop3.gamma_w``. Values are checked as the config's (> 0, or >= 0).
    horizon_s : float, s (default ``DEFAULT_HORIZON_S``).
    window : int or None, periods per truncated-backpropagation window; None: the full horizon, or windows that keep
        the graph under ``max_graph_gb`` when the full horizon would not (see the module docstring).
    grad : bool, False: the cost only (one pass without autograd).
    on_period : optional callable (k, period outputs, carry after the period) after every period (tests read the
        trajectory).

    Returns
    -------
    GradientResult
    """

    start = time.perf_counter()
    plan = _config(cfg, horizon_s)
    B = plan.batch_size
    objective, channels = plan.objective, tuple(plan.objective.channels)
    leaves = _leaves(params, B)
    n = plan.n_periods
    if window is not None and not _checks.is_integer(window, 1):
        raise ArgumentError("window", repr(window), "an integer >= 1 (controller periods), or None")
    if grad and window is None and (n + 1) * graph_bytes_per_period(B) > max_graph_gb * 1e9:
        window = max(int(max_graph_gb * 1e9 / graph_bytes_per_period(B)), 1)
    if window is not None and window >= n:
        window = None

    def finish(terms, sums, carry) -> tuple[dict, Tensor]:
        m = _metrics_from_sums(terms, channels, torch.as_tensor(sums.count), carry.metrics["diverged"])
        return m, per_env_cost(m, objective)

    forward_s = backward_s = 0.0
    values = {k: v.detach().clone() for k, v in leaves.items()}
    if not grad or window is not None:
        with torch.no_grad():
            t0 = time.perf_counter()
            sums, period, carry = _rollout(plan, leaves, channels, None, None, on_period if not grad else None)
            _, per_env = finish(sums.terms(), sums, carry)
            if not grad:
                return GradientResult(float(per_env.mean()), {}, values, per_env,
                                      period.metrics.per_env(carry.metrics), n, plan.duration, None,
                                      time.perf_counter() - t0, 0.0, time.perf_counter() - start)
        # d cost / d sums at the final sums: what each window's sums are backpropagated with.
        finals = [t.detach().clone().requires_grad_(True) for t in sums.terms()]
        with torch.enable_grad():
            d = torch.autograd.grad(finish(finals, sums, carry)[1].mean(), finals, allow_unused=True)
        seeds = [g if g is not None else torch.zeros_like(f) for g, f in zip(d, finals)]

        def on_window(ws) -> None:
            nonlocal backward_s
            target = sum((g * t).sum() for g, t in zip(seeds, ws.terms()) if isinstance(t, Tensor))
            if isinstance(target, Tensor) and target.requires_grad:
                t1 = time.perf_counter()
                target.backward(retain_graph=True)  # the parameters' shared graph is backpropagated window after window
                backward_s += time.perf_counter() - t1

        t0 = time.perf_counter()
        with torch.enable_grad():
            _rollout(plan, leaves, channels, window, on_window, on_period)
        forward_s = time.perf_counter() - t0 - backward_s
    else:
        t0 = time.perf_counter()
        with torch.enable_grad():
            sums, period, carry = _rollout(plan, leaves, channels, None, None, on_period)
            _, per_env = finish(sums.terms(), sums, carry)
            cost = per_env.mean()
            forward_s = time.perf_counter() - t0
            t1 = time.perf_counter()
            if cost.requires_grad:
                cost.backward()
            backward_s = time.perf_counter() - t1
    grads = {k: (v.grad if v.grad is not None else torch.zeros_like(v)).detach() for k, v in leaves.items()}
    grads = {k: torch.where(torch.isfinite(g), g, torch.full_like(g, math.nan)) for k, g in grads.items()}
    per_env = per_env.detach()
    return GradientResult(float(per_env.mean()), grads, values, per_env,
                          _detach(period.metrics.per_env(carry.metrics)), n, plan.duration, window, forward_s,
                          backward_s, time.perf_counter() - start)


# --- the tuner ------------------------------------------------------------------------------------------------------
@dataclass
class TuningResult:
    """What :func:`tune_gains` returns: ``history`` (one dict per evaluation: ``step``, ``values``, ``cost``,
    ``grad``, ``wall_time_s``), the best evaluated point (``best_values``, ``best_cost``), ``evaluations`` (rollouts,
    each with its gradient) and the total ``wall_time_s``."""

    history: list[dict] = field(default_factory=list)
    best_values: dict[str, float] = field(default_factory=dict)
    best_cost: float = math.inf
    evaluations: int = 0
    wall_time_s: float = 0.0


def tune_gains(cfg, keys: Sequence[str], initial: Mapping[str, float] | None = None, steps: int = 6,
               lr: float = 0.2, horizon_s: float | None = None, window: int | None = None,
               bounds: Mapping[str, tuple[float, float]] | None = None,
               callback: Callable[[dict], None] | None = None) -> TuningResult:
    """Gradient-based gain tuning: Adam on the logarithms of the gains ``keys`` (positive by construction), each step
    one differentiable rollout (:func:`closed_loop_gradient`) of the config's environments (e.g. a few Monte-Carlo
    environments with ``uncertainty=moderate``), shared gains.

    Parameters
    ----------
    cfg : config (as :func:`simulate`).  keys : the gains (:func:`parameter_keys`).
    initial : starting values (default: the config's).  steps : int, evaluations (rollout + gradient).
    lr : float, Adam's step in log-gain (0.2: about 22 % per step).
    bounds : key -> (low, high), the interval a gain stays in (clipped); default a factor 5 either side of the
        initial value.
    callback : optional, called with every history entry.

    Returns
    -------
    TuningResult; the best point is the evaluated one with the lowest cost. A step whose gradient is not finite (an
    environment diverged inside) is not taken: the next point is halfway back to the best one, Adam's moments reset.
    """

    start = time.perf_counter()
    cfg = as_experiment_config(cfg)
    for k in keys:
        if k not in parameter_keys():
            raise ConfigError(k, None, "a per-environment gain: one of " + ", ".join(parameter_keys()))
    init = {k: float(initial[k]) if initial and k in initial else float(_config_value(cfg, k)) for k in keys}
    for k, v in init.items():
        if not _checks.is_real(v, lambda g: g > 0):
            raise ConfigError(k, v, "a positive initial value (the tuner works on the gain's logarithm)")
    u = torch.tensor([math.log(init[k]) for k in keys], dtype=torch.float64)
    box = {k: (bounds or {}).get(k, (init[k] / 5.0, init[k] * 5.0)) for k in keys}
    for k, (low, high) in box.items():
        if not (_checks.is_real(low, lambda g: g > 0) and _checks.is_real(high, lambda g: g > low)):
            raise ConfigError(f"bounds.{k}", (low, high), "(low, high) with 0 < low < high")
    lo = torch.tensor([math.log(box[k][0]) for k in keys], dtype=torch.float64)
    hi = torch.tensor([math.log(box[k][1]) for k in keys], dtype=torch.float64)
    u = torch.minimum(torch.maximum(u, lo), hi)
    m = torch.zeros_like(u)
    v = torch.zeros_like(u)
    b1, b2, eps = 0.9, 0.999, 1e-12  # eps below the gradients' scale (1e-6 .. 1e-3 per log gain)
    res = TuningResult()
    t_adam = 0
    best_u = u.clone()
    for step in range(steps):
        values = {k: float(math.exp(float(ui))) for k, ui in zip(keys, u)}
        r = closed_loop_gradient(cfg, values, horizon_s, window)
        g = torch.stack([r.grad[k] * values[k] for k in keys])  # d cost / d log gain
        entry = {"step": step, "values": values, "cost": r.cost, "grad": {k: float(r.grad[k]) for k in keys},
                 "diverged": int(r.metrics["diverged"].sum()), "wall_time_s": r.wall_time_s}
        res.history.append(entry)
        res.evaluations += 1
        if callback is not None:
            callback(entry)
        if r.cost < res.best_cost:
            res.best_cost, res.best_values, best_u = r.cost, dict(values), u.clone()
        if not bool(torch.isfinite(g).all()):
            u, m, v, t_adam = 0.5 * (u + best_u), torch.zeros_like(u), torch.zeros_like(u), 0
            continue
        # Adam normalises each coordinate: the cost's scale (1e-3 deg) does not set the step size.
        t_adam += 1
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        step_u = lr * (m / (1 - b1**t_adam)) / (torch.sqrt(v / (1 - b2**t_adam)) + eps)
        u = torch.minimum(torch.maximum(u - step_u, lo), hi)
    res.wall_time_s = time.perf_counter() - start
    return res


def _config_value(cfg, key: str) -> float:
    node = cfg
    for part in key.split("."):
        node = getattr(node, part)
    return node


def evaluate_gains(cfg, values: Mapping[str, float], horizon_s: float | None = None, log_dt: float = 0.0
                   ) -> dict[str, Any]:
    """The cost (``cfg.objective``) of gains ``values`` (key -> number, set in the config) by a plain :func:`simulate`
    run of ``cfg`` (no autograd, inference mode, the config's dtype), over ``horizon_s`` (default
    ``DEFAULT_HORIZON_S``) with trajectories logged every ``log_dt`` s (0: none): ``{"cost": mean, "per_env": [B], "metrics": the run's metrics,
    "result": the SimResult, "wall_time_s"}``."""

    cfg = point_config(as_experiment_config(cfg), dict(values))
    cfg.sim.duration = float(horizon_s if horizon_s is not None else DEFAULT_HORIZON_S)
    cfg.sim.log_dt, cfg.sim.progress, cfg.objective.prune = float(log_dt), False, False
    result = simulate(cfg)
    per_env = per_env_cost(result.metrics, cfg.objective)
    return {"cost": float(per_env.mean()), "per_env": per_env, "metrics": result.metrics, "result": result,
            "wall_time_s": result.info["wall_time_s"]}
