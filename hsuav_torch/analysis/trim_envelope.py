"""The flight envelope that the elevons can trim: the moment-trim curve delta_e(alpha) and the trimmable alpha range.

With the c.g. aft of the moment reference centre (the ``light`` preset), lift is a nose-up moment, so every degree
of alpha costs elevon; where the pitch trim needs more than the surface limit, no controller can hold that alpha.
These functions compute, per environment (nominal, per preset or per uncertainty sample):

* :func:`elevon_curve`: the symmetric elevon that zeroes the pitching moment at given alphas (deg);
* :func:`trimmable_range`: the alpha interval where that elevon stays within the limit, on a grid over the fits'
  alpha range (deg).

``hsuav-analyze report=trim`` (:func:`hsuav_torch.analyze.trim_report`) tabulates them (docs/results.md, "Flight
envelope").
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ..vehicle import aero as _aero
from ..vehicle.dynamics import WingedCone
from ..vehicle.trim import pitch_trim_elevon

__all__ = ["elevon_curve", "trimmable_range", "TRIM_GRID_STEP_DEG"]

TRIM_GRID_STEP_DEG = 0.01
"""Spacing (deg) of the alpha grid on which :func:`trimmable_range` finds the interval's ends."""


def elevon_curve(plant: WingedCone, alpha_deg: list[float] | Tensor, mach: float = 15.0,
                 altitude: float = 33_528.0) -> Tensor:
    """The moment-trim elevon [B, n] (deg) of every environment of ``plant`` at the angles of attack ``alpha_deg``
    [n] (deg): wings level, no sideslip or rates, speed mach * a(altitude), unclipped fits
    (:func:`~hsuav_torch.vehicle.trim.pitch_trim_elevon`)."""
    alpha = torch.as_tensor(alpha_deg, dtype=torch.float64).deg2rad()
    return pitch_trim_elevon(plant, alpha, mach, altitude).rad2deg()


def trimmable_range(plant: WingedCone, limit_deg: float = _aero.DELTA_MAX_DEG, mach: float = 15.0,
                    altitude: float = 33_528.0, step_deg: float = TRIM_GRID_STEP_DEG) -> dict[str, Tensor]:
    """The alpha interval of every environment where the moment-trim elevon satisfies |delta_e| <= ``limit_deg``.

    Scans the fits' alpha range (:data:`~hsuav_torch.vehicle.aero.ALPHA_RANGE_DEG`) on a grid of ``step_deg``.
    Returns [B] tensors (deg): ``low``, ``high`` (NaN where no grid alpha trims), and ``contiguous`` (bool: every
    grid alpha between low and high trims too; the interval is otherwise only the hull of the trimmable set).
    """
    lo, hi = _aero.ALPHA_RANGE_DEG
    n = int(round((hi - lo) / step_deg)) + 1
    grid = torch.linspace(lo, hi, n, dtype=torch.float64)
    ok = elevon_curve(plant, grid, mach, altitude).abs() <= limit_deg            # [B, n]
    any_ok = ok.any(1)
    first = torch.where(any_ok, ok.to(torch.int8).argmax(1), 0)
    last = torch.where(any_ok, n - 1 - ok.flip(1).to(torch.int8).argmax(1), 0)
    nan = torch.full(any_ok.shape, math.nan, dtype=torch.float64)
    inside = (torch.arange(n) >= first[:, None]) & (torch.arange(n) <= last[:, None])
    return {"low": torch.where(any_ok, grid[first], nan), "high": torch.where(any_ok, grid[last], nan),
            "contiguous": any_ok & (ok | ~inside).all(1)}
