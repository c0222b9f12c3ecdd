"""Warnings that save a wasted sweep: a run that ends before anything happens, metrics that are pure round-off,
grid points or jobs of a sweep that come out identical.

Each check returns its messages (plain sentences); the app logs each once (``logging.warning``) and keeps them in
metrics.json's ``warnings``; the sweep's comparison of its jobs is
:class:`~hsuav_torch.experiment.callbacks.SweepWarnings`, at the end of a multirun.

Round-off. A run at trim that nothing disturbs keeps its tracking errors at the level of the arithmetic: flown for
1 s, the nominal vehicle's largest RMS angle error is 1.6e-17 deg in float64 and 8e-9 deg in float32, while the
manoeuvre's tracking errors are 1e-3 deg and more (docs/results.md). :func:`roundoff_level` puts the line at
1000 units in the last place of a 1-deg angle, between the two by 3 orders of magnitude or more in either dtype.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Mapping, Sequence

import torch

from ..sim.faults import FaultSpec
from ..sim.scenarios import Scenario
from ..vehicle import WingedCone, trim
from ..vehicle.trim import TrimResult

__all__ = ["roundoff_level", "nominal_trim", "short_run", "roundoff_metrics", "tracking_signature",
           "identical_groups", "identical_points"]

_DTYPES = {"float32": torch.float32, "float64": torch.float64}


def roundoff_level(dtype: str) -> float:
    """deg: an RMS angle error below this is round-off in a run of ``dtype`` (``"float32"``, ``"float64"``): 1000
    units in the last place of 1 deg (2.2e-13 deg in float64, 1.2e-4 deg in float32)."""
    return 1e3 * torch.finfo(_DTYPES[dtype]).eps


def _relative_tolerance(dtype: str) -> float:
    """Relative agreement of two metrics that differ by round-off only: the square root of ``dtype``'s epsilon
    (1.5e-8 in float64, 3.5e-4 in float32), far below what a change of gain, approximator or vehicle makes."""
    return math.sqrt(torch.finfo(_DTYPES[dtype]).eps)


@functools.lru_cache(maxsize=16)
def nominal_trim(preset: str, aero_corrections: bool, mach: float, altitude: float) -> TrimResult:
    """The trim of the nominal vehicle ``preset`` at ``mach`` and ``altitude`` (m), which a scenario's commands are
    given about (kept: a sweep's jobs in one process share it)."""
    return trim(WingedCone(preset, 1, aero_corrections=aero_corrections), mach=mach, altitude=altitude)


def short_run(scenario: Scenario, tr: TrimResult, duration: float, dtc: float, faults: FaultSpec,
              scenario_duration: float) -> list[str]:
    """Messages for a run of ``duration`` s (``sim.duration``) that ends before anything happens: before the first
    change of the scenario's commands (sampled every controller period ``dtc``, s) when no fault or disturbance acts
    before then either, or before a configured fault or disturbance starts. ``scenario_duration``: the scenario's
    own length (s), how far the commands' first change is looked for."""
    events = []  # (start, what, config key) of the faults and disturbances the config has
    if faults.effectiveness or faults.bias_deg or faults.stuck_surface:
        events.append((faults.onset_time, "the actuator faults", "faults.onset_time"))
    if any(v != 0 for v in faults.moment_amplitude):
        events.append((faults.moment_start, "the disturbance moment", "faults.moment_start"))
    change = scenario.first_change(tr, max(duration, scenario_duration), dtc)
    out = []
    if (change is None or change >= duration) and not any(start < duration for start, _, _ in events):
        when = (f"its commands never change in its {scenario_duration:g} s" if change is None else
                f"its first command change is at {change:g} s")
        out.append(f"the run ends at {duration:g} s (sim.duration) before anything happens in scenario "
                   f"{scenario.name!r}: {when}, so every environment holds the commands of t = 0 for the whole run "
                   "and its metrics say nothing about tracking")
    for start, what, key in events:
        if start >= duration:
            out.append(f"{what} start at {start:g} s ({key}), after the run's end at {duration:g} s (sim.duration): "
                       "the run never flies them")
    return out


def _number(v: Any) -> float | None:
    """A metric as a float, or None for a missing or non-finite one (metrics.json writes NaN as null)."""
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def roundoff_metrics(summary: Mapping[str, Any], channels: Sequence[str], dtype: str) -> list[str]:
    """A message when the RMS tracking error of every environment is round-off (:func:`roundoff_level`) in one of
    ``channels`` (the objective's), from metrics.json's ``channels`` block of ``summary``."""
    level = roundoff_level(dtype)
    found = []
    for c in channels:
        worst = _number(summary["channels"].get(c, {}).get("rms_deg", {}).get("max"))
        if worst is not None and worst < level:
            found.append(f"{c} RMS {worst:.2g} deg")
    if not found:
        return []
    return [f"the objective's tracking errors are pure round-off ({', '.join(found)} at most over the environments, "
            f"below {level:.2g} deg, the round-off level of {dtype}): nothing the objective measures was flown"]


def tracking_signature(summary: Mapping[str, Any]) -> dict[str, float | None]:
    """What two runs are compared by: every tracked angle's RMS and peak error (batch mean and maximum, deg) and the
    number of diverged environments, from metrics.json's content ``summary``."""
    out: dict[str, float | None] = {"n_diverged": float(summary["n_diverged"])}
    for c, block in summary["channels"].items():
        for name in ("rms_deg", "max_abs_deg"):
            for stat in ("mean", "max"):
                if name in block:
                    out[f"{c}.{name}.{stat}"] = _number(block[name][stat])
    return out


def _same(a: Mapping[str, float | None], b: Mapping[str, float | None], level: float, rtol: float) -> bool:
    if a.keys() != b.keys():
        return False
    for k, x in a.items():
        y = b[k]
        if x is None or y is None:
            if x is not y:
                return False
        elif abs(x - y) > max(level, rtol * max(abs(x), abs(y))):
            return False
    return True


def identical_groups(signatures: Sequence[Mapping[str, float | None]], dtype: str) -> list[list[int]]:
    """The groups (two or more, by index) of ``signatures`` (:func:`tracking_signature`) that agree to round-off: an
    error within :func:`roundoff_level` or a relative difference within the square root of ``dtype``'s epsilon."""
    level, rtol = roundoff_level(dtype), _relative_tolerance(dtype)
    groups: list[list[int]] = []
    for i, s in enumerate(signatures):
        for group in groups:
            if _same(signatures[group[0]], s, level, rtol):
                group.append(i)
                break
        else:
            groups.append([i])
    return [g for g in groups if len(g) > 1]


def identical_points(points: Sequence[Mapping[str, Any]], dtype: str) -> list[str]:
    """A message per group of grid points (metrics.json's ``grid.points``) whose metrics agree to round-off."""
    groups = identical_groups([tracking_signature(p) for p in points], dtype)
    return [f"grid points {', '.join(points[i]['label'] for i in g)} come out identical to round-off (every "
            "tracked angle's RMS and peak error): the values they differ in change nothing in this run"
            for g in groups]
