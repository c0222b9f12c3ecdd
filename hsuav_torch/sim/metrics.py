"""Per-environment summary metrics accumulated while running (memory O(B), independent of duration)."""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import Tensor

from .._lowering import add_all, small_sum
from ..columns import columns

__all__ = ["StreamingMetrics", "batch_stats", "lyapunov_fit", "LYAPUNOV_FIT", "DIVERGENCE_REASONS"]

RAD2DEG = 180.0 / math.pi
DIVERGENCE_REASONS = ("non-finite state", "alpha outside envelope", "beta outside envelope",
                      "body rate outside envelope", "Mach outside envelope", "altitude outside envelope")


def batch_stats(v: Tensor) -> dict[str, float]:
    """{"mean", "std", "p50", "p95", "max"} of a [B] tensor over its finite entries (NaN when none)."""
    v = v.double().flatten()
    v = v[torch.isfinite(v)]
    if v.numel() == 0:
        return {k: float("nan") for k in ("mean", "std", "p50", "p95", "max")}
    return {"mean": float(v.mean()), "std": float(v.std(unbiased=False)), "p50": float(v.quantile(0.5)),
            "p95": float(v.quantile(0.95)), "max": float(v.max())}


# The metrics lyapunov_fit computes from a run's logged samples (NaN for a run that logs none).
LYAPUNOV_FIT = ("lyapunov_decay_rate", "lyapunov_constant", "lyapunov_bound", "lyapunov_tail_max")


def lyapunov_fit(time: Tensor, v: Tensor) -> dict[str, Tensor]:
    """The ultimate bound of the composite Lyapunov value from its logged samples ``v`` [T, B] at ``time`` [T] (s).

    Over the second half of the run (after the transient), fits V_dot <= -kappa V + C per environment: kappa (1/s)
    by least squares of the finite-difference V_dot against V, then C as the smallest constant that makes the
    inequality hold at every sample with that kappa; C/kappa is then the bound that V approaches (NaN where
    kappa <= 0: no decay found, e.g. while the weights still grow; their reference in V is W* = 0). Returns [B] tensors
    ``lyapunov_decay_rate`` (kappa), ``lyapunov_constant`` (C, 1/s), ``lyapunov_bound`` (C/kappa) and
    ``lyapunov_tail_max`` (the largest V over the second half of the run, the bound observed after the transient).
    """
    late = time.double() >= 0.5 * float(time[-1]) if time.numel() else time.bool()
    time, v = time[late], v.double()[late]
    if v.shape[0] < 3:
        nan = torch.full(v.shape[1:], float("nan"), dtype=torch.float64)
        return {k: nan for k in LYAPUNOV_FIT}
    dt = (time[1:] - time[:-1]).double().unsqueeze(-1)
    vdot, vm = (v[1:] - v[:-1]) / dt, 0.5 * (v[1:] + v[:-1])
    centred = vm - vm.mean(0)
    kappa = -(centred * (vdot - vdot.mean(0))).sum(0) / centred.pow(2).sum(0).clamp(min=1e-300)
    const = (vdot + kappa * vm).amax(0)
    return {"lyapunov_decay_rate": kappa, "lyapunov_constant": const,
            "lyapunov_bound": torch.where(kappa > 0, const / kappa, torch.full_like(kappa, float("nan"))),
            "lyapunov_tail_max": v.amax(0)}


class StreamingMetrics:
    """RMS and max of tracking errors per channel, control effort and rate, saturation, divergence, as pure updates of
    their accumulators (a dict name -> tensor [B], float64: :meth:`initial`; the closed loop carries it).

    ``update`` is called once per controller period with errors [B] per channel (rad, or m/s for V),
    surface deflections relative to trim and their rates (rad, rad/s; [B] per surface, or [B, 3]) and the
    saturation flags [B]; ``update_stability`` and ``update_approximation`` add the theory's quantities. Each returns
    the new accumulators. Diverged environments (``acc["diverged"]``, set by :meth:`mark_diverged`) stop
    accumulating at their divergence time.

    Parameters
    ----------
    channels : the tracked channels (names of the errors ``update`` receives).
    batch_size : B.  device : where the accumulators live.
    approximation : whether the approximation metrics (|Delta_i|, |N_i - Delta_i|) are accumulated.
    loops : the loops whose approximation-set exits ``update_stability`` counts.
    """

    def __init__(self, channels: tuple[str, ...], batch_size: int, device: torch.device,
                 approximation: bool = False, loops: Sequence[str] = ()) -> None:
        self.channels, self.batch_size, self.device = tuple(channels), batch_size, device
        self.approximation, self.loops = bool(approximation), tuple(loops)

    def initial(self) -> dict[str, Tensor]:
        """The accumulators before the first period: sums of squares and maxima per channel (``sumsq_<c>``,
        ``maxabs_<c>``), of the effort, rate and saturation, the live periods (``count``), the Lyapunov value's max and
        last, the approximation-set exits per loop (``outside_<loop>``), per step i = 2, 3 the sums of |Delta_i|^2 and
        |N_i - Delta_i|^2 (``delta_sumsq_<i>``, ``error_sumsq_<i>``), and the divergence record (``diverged`` bool,
        ``divergence_time`` s, ``divergence_reason`` index)."""
        z = lambda: torch.zeros(self.batch_size, dtype=torch.float64, device=self.device)  # noqa: E731
        acc = {f"{kind}_{c}": z() for c in self.channels for kind in ("sumsq", "maxabs")}
        acc.update({k: z() for k in ("effort_sumsq", "rate_sumsq", "sat_count", "count", "lyapunov_max",
                                     "lyapunov_last")})
        acc.update({f"outside_{loop}": z() for loop in self.loops})
        if self.approximation:
            acc.update({f"{kind}_{i}": z() for i in ("2", "3") for kind in ("delta_sumsq", "error_sumsq")})
        acc["diverged"] = torch.zeros(self.batch_size, dtype=torch.bool, device=self.device)
        acc["divergence_time"] = torch.full((self.batch_size,), float("nan"), dtype=torch.float64, device=self.device)
        acc["divergence_reason"] = torch.full((self.batch_size,), -1, dtype=torch.long, device=self.device)
        return acc

    def update(self, acc: dict[str, Tensor], errors: dict[str, Tensor], effort: Tensor | Sequence[Tensor],
               rate: Tensor | Sequence[Tensor], saturated: Tensor) -> dict[str, Tensor]:
        acc = dict(acc)
        live = (~acc["diverged"]).double()
        for c in self.channels:
            e = errors[c].double().nan_to_num(0.0) * live
            acc[f"sumsq_{c}"] = acc[f"sumsq_{c}"] + e * e
            acc[f"maxabs_{c}"] = torch.maximum(acc[f"maxabs_{c}"], e.abs())
        acc["effort_sumsq"] = acc["effort_sumsq"] + add_all(
            v.double().nan_to_num(0.0).pow(2) for v in columns(effort)) * live
        acc["rate_sumsq"] = acc["rate_sumsq"] + add_all(v.double().nan_to_num(0.0).pow(2) for v in columns(rate)) * live
        acc["sat_count"] = acc["sat_count"] + saturated.double() * live
        acc["count"] = acc["count"] + live
        return acc

    def update_approximation(self, acc: dict[str, Tensor], steps: dict[str, tuple[Tensor, Tensor]]
                             ) -> dict[str, Tensor]:
        """Accumulate, per step i, |Delta_i|^2 and |N_i - Delta_i|^2 from ``steps``: i -> (N_i, Delta_i), each [B, n]
        (rad/s for step 2, rad/s^2 for step 3)."""
        acc = dict(acc)
        live = (~acc["diverged"]).double()
        for i, (n, delta) in steps.items():
            n, delta = n.detach(), delta.detach()  # an observer: never part of a differentiated cost
            acc[f"delta_sumsq_{i}"] = acc[f"delta_sumsq_{i}"] + small_sum(
                delta.double().nan_to_num(0.0).pow(2), -1) * live
            acc[f"error_sumsq_{i}"] = acc[f"error_sumsq_{i}"] + small_sum(
                (n - delta).double().nan_to_num(0.0).pow(2), -1) * live
        return acc

    def update_stability(self, acc: dict[str, Tensor], lyapunov: Tensor, outside: dict[str, Tensor]
                         ) -> dict[str, Tensor]:
        """The composite Lyapunov value [B] of this period, and per loop (of ``loops``) whether its approximator's
        scaled inputs lie outside the approximation set [-1, 1]^n (bool [B])."""
        acc = dict(acc)
        live = ~acc["diverged"]
        v = lyapunov.detach().double().nan_to_num(0.0)  # an observer: never part of a differentiated cost
        acc["lyapunov_max"] = torch.where(live, torch.maximum(acc["lyapunov_max"], v), acc["lyapunov_max"])
        acc["lyapunov_last"] = torch.where(live, v, acc["lyapunov_last"])
        for loop in self.loops:
            acc[f"outside_{loop}"] = acc[f"outside_{loop}"] + (outside[loop] & live).double()
        return acc

    def mark_diverged(self, acc: dict[str, Tensor], new: Tensor, t: float, reason: Tensor) -> dict[str, Tensor]:
        """The accumulators with environments ``new`` [B] bool recorded as diverged at time t (s) for ``reason`` [B]
        (index)."""
        acc = dict(acc)
        first = new & ~acc["diverged"]
        acc["divergence_time"] = torch.where(first, torch.full_like(acc["divergence_time"], t), acc["divergence_time"])
        acc["divergence_reason"] = torch.where(first, reason, acc["divergence_reason"])
        acc["diverged"] = acc["diverged"] | new
        return acc

    def per_env(self, acc: dict[str, Tensor]) -> dict[str, Tensor]:
        """Per-environment metrics [B] of the accumulators ``acc``: ``<channel>_rms_deg``, ``<channel>_max_abs_deg`` (V: m/s),
        ``effort_rms_deg``, ``rate_rms_deg_s`` (over the three surfaces), ``saturation_fraction``,
        ``diverged``, ``divergence_time_s``; with the approximation metrics, per step i = 2, 3: ``delta<i>_rms``
        (RMS over time of |Delta_i|, the lumped uncertainty: deg/s for step 2, deg/s^2 for step 3),
        ``n<i>_error_rms`` (of |N_i - Delta_i|, same units) and ``n<i>_error_ratio`` (their ratio: 1 for no
        approximator, 0 for a perfect one, above 1 for one that adds error); ``lyapunov_max``, ``lyapunov_final``
        (the composite Lyapunov value, :meth:`~hsuav_torch.control.dsc.DynamicSurfaceController.lyapunov`) and
        ``outside_omega_<loop>`` (the fraction of periods with the loop's scaled approximator inputs outside
        [-1, 1]^n, the set the input scaling and the RBF grids cover)."""
        n = acc["count"].clamp(min=1.0)
        out: dict[str, Tensor] = {}
        for c in self.channels:
            k = 1.0 if c == "V" else RAD2DEG
            unit = "" if c == "V" else "_deg"
            out[f"{c}_rms{unit}"] = torch.sqrt(acc[f"sumsq_{c}"] / n) * k
            out[f"{c}_max_abs{unit}"] = acc[f"maxabs_{c}"] * k
        out["effort_rms_deg"] = torch.sqrt(acc["effort_sumsq"] / (3 * n)) * RAD2DEG
        out["rate_rms_deg_s"] = torch.sqrt(acc["rate_sumsq"] / (3 * n)) * RAD2DEG
        out["saturation_fraction"] = acc["sat_count"] / n
        out["diverged"] = acc["diverged"].double()
        out["divergence_time_s"] = acc["divergence_time"]
        out["lyapunov_max"], out["lyapunov_final"] = acc["lyapunov_max"], acc["lyapunov_last"]
        for loop in self.loops:
            out[f"outside_omega_{loop}"] = acc[f"outside_{loop}"] / n
        for i in ("2", "3") if self.approximation else ():
            d, e = acc[f"delta_sumsq_{i}"], acc[f"error_sumsq_{i}"]
            unit = "deg_s" if i == "2" else "deg_s2"
            out[f"delta{i}_rms_{unit}"] = torch.sqrt(d / n) * RAD2DEG
            out[f"n{i}_error_rms_{unit}"] = torch.sqrt(e / n) * RAD2DEG
            out[f"n{i}_error_ratio"] = torch.sqrt(e / d)
        return {k: v.cpu() for k, v in out.items()}
