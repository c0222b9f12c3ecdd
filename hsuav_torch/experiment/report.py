"""metrics.json: the run's summary in the shape that scripts and the comparison tool rely on."""

from __future__ import annotations

import math

import torch

from ..sim.metrics import batch_stats
from ..sim.result import SimResult

__all__ = ["summarize"]


def summarize(result: SimResult, n_envs: int) -> dict:
    """``{"n_envs", "n_diverged", "partial", "wall_time_s", "env_steps", "channels", "control", ...}``.

    ``channels`` maps each commanded channel to ``{"rms_deg": S, "max_abs_deg": S}`` (V: ``rms``,
    ``max_abs`` in m/s), ``control`` has ``effort_rms_deg``, ``rate_rms_deg_s``, ``saturation_fraction``,
    ``approximation`` (with ``sim.approximation_metrics``) the lumped uncertainty and the approximators' error against
    it, ``delta<i>_rms_*``, ``n<i>_error_rms_*``, ``n<i>_error_ratio`` for steps i = 2, 3; ``stability`` the
    composite Lyapunov value's maximum, final value and fitted ultimate bound (``lyapunov_*``, the fit with
    trajectory logging on: :func:`~hsuav_torch.sim.metrics.lyapunov_fit`) and the fraction of time each
    approximator's inputs spent outside [-1, 1]^n (``outside_omega_<loop>``);
    S = {"mean", "std", "p50", "p95", "max"} over the FEASIBLE environments that did not diverge.

    Feasibility (:mod:`hsuav_torch.sim.feasibility`): ``n_infeasible`` and ``infeasible`` (``[{"env", "reason"}]``)
    are the environments the screen found untrimmable over the scenario's commands; ``n_failures`` counts the
    controller failures, the divergences of feasible environments, ``n_diverged`` every divergence; ``feasibility``
    the screen's conditions, margin and resampled environments (``{"screened": false}`` without the screen);
    ``env_ids`` the environment index of each entry of ``per_env`` (what pairs the same vehicles across runs).
    """
    m = result.metrics
    diverged = m["diverged"] > 0.5
    feasible = m["feasible"] > 0.5 if "feasible" in m else torch.ones_like(diverged)
    valid = ~diverged & feasible
    screen = dict(result.info.get("feasibility", {"screened": False}))
    reasons = screen.pop("reasons", [])
    envs = [int(e) for e in result.info.get("env_ids", range(n_envs))]  # the environment index of each position
    channels = {}
    for c in result.info["channels"]:
        if c == "V":
            channels[c] = {"rms": batch_stats(m["V_rms"][valid]), "max_abs": batch_stats(m["V_max_abs"][valid])}
        else:
            channels[c] = {"rms_deg": batch_stats(m[f"{c}_rms_deg"][valid]),
                           "max_abs_deg": batch_stats(m[f"{c}_max_abs_deg"][valid])}
    control = {k: batch_stats(m[k][valid]) for k in ("effort_rms_deg", "rate_rms_deg_s", "saturation_fraction")}
    approximation = {k: batch_stats(m[k][valid]) for k in m if k.startswith(("delta", "n2_", "n3_"))}
    stability = {k: batch_stats(m[k][valid]) for k in m if k.startswith(("lyapunov", "outside_omega"))}
    infeasible = [{"env": envs[i], "reason": reasons[i]} for i in torch.nonzero(~feasible).flatten().tolist()]
    return {
        "n_envs": n_envs,
        "n_diverged": int(diverged.sum()),
        "n_infeasible": len(infeasible),
        "n_failures": int((diverged & feasible).sum()),
        "infeasible": infeasible,
        "feasibility": screen,
        "partial": bool(result.partial),
        "interrupted": bool(result.info.get("interrupted", False)),
        "wall_time_s": float(result.info["wall_time_s"]),
        "compile": dict(result.info.get("compile", {"how": "eager"})),  # how the fast path ran: compiled, loaded, ...
        "env_steps": int(result.info["env_steps"]),
        "t_end_s": float(result.info["t_end_s"]),
        "channels": channels,
        "control": control,
        "approximation": approximation,
        "stability": stability,
        "divergences": result.info["divergences"],
        "trim": result.info["trim"],
        "scenario_description": result.info["scenario"],
        "fit_range_exit_envs": int((result.info["fit_range_exit_steps"] > 0).sum()),
        "env_ids": envs,  # per_env's environment indices
        "per_env": {k: [None if not math.isfinite(x) else x for x in v.double().tolist()] for k, v in m.items()},
    }
