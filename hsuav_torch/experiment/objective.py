"""The run's scalar objective (``objective`` in the config, :class:`~hsuav_torch.experiment.config.ObjectiveConfig`) and the
certain lower bound on it that prunes an Optuna trial while it flies.

The objective of a run of B environments (lower is better)::

    J   = (1/|F|) sum_{i in F} J_i        F: the feasible environments (all B without the feasibility screen, or if
                                            none is feasible; :mod:`hsuav_torch.sim.feasibility`)
    J_i = sum_{c in channels} RMS_c,i + effort_weight * effort_i + rate_weight * rate_i     (stayed in the envelope)
    J_i = divergence_value                                                                 (diverged)

with RMS_c,i the RMS tracking error of channel c of environment i (deg; metrics ``<c>_rms_deg``), effort_i the RMS
deflection of the three surfaces from trim (deg, ``effort_rms_deg``) and rate_i their RMS rate (deg/s,
``rate_rms_deg_s``), each over every controller period of the run (:class:`~hsuav_torch.sim.metrics.StreamingMetrics`).

The bound. The metrics are RMS values over the N = duration / controller.dt + 1 controller periods of a full run.
After k of them, the sums of squares S(k) of an environment still in the envelope can only grow, so
``sqrt(S(k) / N)`` bounds its final RMS from below, and ``J_i >= min(sum of those terms, divergence_value)``
whatever happens later (an environment that diverges later scores divergence_value); one that has diverged scores
divergence_value. :class:`RunningBound` sums the squares from the logged samples of every controller period
(``sim.log_dt = controller.dt``), with the same arithmetic as the metrics, so that at the end of a full run its bound
equals the run's J (``tests/test_tuning.py`` checks both). A diverged environment is recognised in the samples by its
frozen state: the closed loop holds it bit for bit from the period after its divergence on, while every other
environment moves (about 9 m per period at Mach 15).
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from .config import ObjectiveConfig
from .plan import RunPlan
from ..vehicle.state import STATE_NAMES

__all__ = ["per_environment", "feasible_mask", "evaluate", "RunningBound"]

RAD2DEG = 180.0 / math.pi
_STATE_INDEX = {n: i for i, n in enumerate(STATE_NAMES)}
_REFERENCE = {"alpha": 0, "beta": 1, "mu": 2}  # columns of x2d (the attitude reference)


def per_environment(metrics: dict[str, Tensor], cfg: ObjectiveConfig) -> Tensor:
    """J_i of every environment, [B] float64, from a run's per-environment metrics (:attr:`SimResult.metrics`)."""
    j = cfg.effort_weight * metrics["effort_rms_deg"].double() + cfg.rate_weight * metrics["rate_rms_deg_s"].double()
    for c in cfg.channels:
        j = j + metrics[f"{c}_rms_deg"].double()
    return torch.where(metrics["diverged"] > 0.5, torch.full_like(j, cfg.divergence_value), j)


def feasible_mask(metrics: dict[str, Tensor]) -> Tensor:
    """Bool [B]: the environments J is averaged over, the feasible ones (every one without the screen's
    ``feasible`` metric, or when none is feasible)."""
    d = metrics["diverged"]
    f = metrics["feasible"] > 0.5 if "feasible" in metrics else torch.ones_like(d, dtype=torch.bool)
    return f if bool(f.any()) else torch.ones_like(f)


def evaluate(metrics: dict[str, Tensor], cfg: ObjectiveConfig) -> dict[str, Any]:
    """metrics.json's ``objective`` of a run (or of a grid point, with its environments' metrics).

    Returns ``{"value": J, "tracking_deg", "effort_term", "rate_term"}`` (the means of the three parts over the
    feasible environments that stayed in the envelope; NaN when none did), ``"n_diverged"`` (controller failures:
    feasible environments that diverged), ``"n_envs"`` (feasible environments), ``"n_infeasible"`` and the definition
    (``channels``, ``effort_weight``, ``rate_weight``, ``divergence_value``)."""
    j = per_environment(metrics, cfg)
    feasible = feasible_mask(metrics)
    ok = (metrics["diverged"] <= 0.5) & feasible

    def mean(v: Tensor) -> float:
        return float(v[ok].double().mean()) if bool(ok.any()) else math.nan

    tracking = sum(metrics[f"{c}_rms_deg"].double() for c in cfg.channels)
    return {"value": float(j[feasible].mean()), "tracking_deg": mean(tracking),
            "effort_term": cfg.effort_weight * mean(metrics["effort_rms_deg"]),
            "rate_term": cfg.rate_weight * mean(metrics["rate_rms_deg_s"]),
            "n_diverged": int(((metrics["diverged"] > 0.5) & feasible).sum()), "n_envs": int(feasible.sum()),
            "n_infeasible": int((~feasible).sum()),
            "channels": list(cfg.channels), "effort_weight": cfg.effort_weight, "rate_weight": cfg.rate_weight,
            "divergence_value": cfg.divergence_value}


class RunningBound:
    """A certain lower bound on the objective J of a run in flight, from its samples of every controller period.

    Parameters
    ----------
    plan : the run's plan (``objective``, ``controller.dt``, the duration); ``sim.log_dt`` must equal
        ``controller.dt`` (checked by the config's validation when ``objective.prune`` is set).
    groups : the batch positions whose J to bound, e.g. ``[slice(0, B)]``, or one slice per grid point.

    Feed :meth:`update` with every sample (``on_sample(t, signals)`` of
    :func:`~hsuav_torch.experiment.simulation.simulate`); :meth:`bounds` gives the bound of every group.
    """

    def __init__(self, plan: RunPlan, groups: list[slice]) -> None:
        self.n_periods = plan.n_periods + 1  # the metrics' count of a full run
        self.cfg, self.dtc, self.groups = plan.objective, plan.controller.dt, groups
        self.samples = 0
        self.t = 0.0
        self._x_prev: Tensor | None = None
        self._u_prev: Tensor | None = None
        self._u_trim: Tensor | None = None
        self.sumsq: dict[str, Tensor] = {}
        self.effort_sumsq: Tensor | None = None
        self.rate_sumsq: Tensor | None = None
        self.diverged: Tensor | None = None
        self.feasible: Tensor | None = None  # bool [B] from the feasibility screen (None: every environment)

    def set_feasible(self, feasible: Tensor) -> None:
        """Average the bound over the feasible environments ``feasible`` (bool [B]) only, as J is (``on_screen`` of
        :func:`~hsuav_torch.experiment.simulation.simulate`)."""
        self.feasible = feasible if bool(feasible.any()) else torch.ones_like(feasible)

    def update(self, t: float, signals: dict[str, tuple[Tensor, tuple[str, ...]]]) -> None:
        """Add the sample of the controller period at ``t`` (s): the errors, surfaces and states of [B] environments,
        as :class:`~hsuav_torch.sim.metrics.StreamingMetrics` adds them."""
        x = signals["x"][0]
        u = signals["u"][0][:, :3]  # delta_e, delta_a, delta_r
        if self._x_prev is None:  # the first period: every environment at trim, the surfaces at their trim values
            z = torch.zeros(x.shape[0], dtype=torch.float64, device=x.device)
            self.sumsq = {c: z.clone() for c in self.cfg.channels}
            self.effort_sumsq, self.rate_sumsq = z.clone(), z.clone()
            self.diverged = torch.zeros(x.shape[0], dtype=torch.bool, device=x.device)
            self._u_trim = self._u_prev = u.clone()
        else:  # frozen since the previous period: diverged there (the loop holds its state bit for bit)
            self.diverged |= (x == self._x_prev).all(dim=1)
        live = (~self.diverged).double()
        for c in self.cfg.channels:
            if c in _REFERENCE:
                e = x[:, _STATE_INDEX[c]] - signals["x2d"][0][:, _REFERENCE[c]]
            else:  # gamma, chi: step 1's errors z1
                e = signals["z1"][0][:, ("gamma", "chi").index(c)]
            e = e.double().nan_to_num(0.0) * live
            self.sumsq[c] += e * e
        d = (u - self._u_trim).double().nan_to_num(0.0)
        r = ((u - self._u_prev) / self.dtc).double().nan_to_num(0.0)
        self.effort_sumsq += (d * d).sum(dim=1) * live
        self.rate_sumsq += (r * r).sum(dim=1) * live
        self._x_prev, self._u_prev = x.clone(), u.clone()
        self.samples += 1
        self.t = t

    def per_environment(self) -> Tensor:
        """The lower bound on every environment's J_i, [B] float64 (all zeros before the first sample)."""
        if self.diverged is None:
            return torch.zeros(0, dtype=torch.float64)
        o, n = self.cfg, float(self.n_periods)
        j = (o.effort_weight * torch.sqrt(self.effort_sumsq / (3 * n)) * RAD2DEG
             + o.rate_weight * torch.sqrt(self.rate_sumsq / (3 * n)) * RAD2DEG)
        for c in o.channels:
            j = j + torch.sqrt(self.sumsq[c] / n) * RAD2DEG
        return torch.where(self.diverged, torch.full_like(j, o.divergence_value), j.clamp(max=o.divergence_value))

    def bounds(self) -> list[float]:
        """The lower bound on the J of every group (a mean of per-environment bounds)."""
        j = self.per_environment()
        if not j.numel():
            return [0.0 for _ in self.groups]
        if self.feasible is None:
            return [float(j[g].mean()) for g in self.groups]
        # a group without a feasible environment averages all of them, as J does
        return [float(j[g][self.feasible[g]].mean()) if bool(self.feasible[g].any()) else float(j[g].mean())
                for g in self.groups]
