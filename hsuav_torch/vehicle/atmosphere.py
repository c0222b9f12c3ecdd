"""US Standard Atmosphere 1976, 0-86 km geometric altitude, as batched torch ops.

Source: U.S. Standard Atmosphere, 1976 (NOAA-S/T 76-1562, NASA-TM-X-74335), Part 1:
Table 4 (layer base geopotential heights and molecular-scale temperature gradients), eqs. 18-33
(hydrostatic pressure), eq. 42 (density), eq. 50 (speed of sound), Table 8 (M/M0 ratio 80-86 km).
Constants: g0 = 9.80665 m/s^2, r0 = 6,356,766 m, R* = 8314.32 J/(kmol K), M0 = 28.9644 kg/kmol,
gamma = 1.4 (all from the same document, section 1.2).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from .. import _checks
from .._lowering import segment_lookup
from ..errors import EnvelopeError

__all__ = ["atmosphere", "H_MIN", "H_MAX", "G0"]

G0 = 9.80665  # m/s^2, US-1976 sect. 1.2.1 (also the flat-Earth gravity of the plant)
R0 = 6_356_766.0  # m, effective Earth radius for geopotential altitude, US-1976 sect. 1.2.1
R_STAR = 8314.32  # J/(kmol K), US-1976 sect. 1.2.1
M0 = 28.9644  # kg/kmol, sea-level mean molecular weight, US-1976 Table 3
R_AIR = R_STAR / M0  # 287.05287 J/(kg K)
GAMMA = 1.4  # ratio of specific heats, US-1976 eq. 50

H_MIN = -5_000.0  # m, lowest geometric altitude tabulated by US-1976
H_MAX = 86_000.0  # m, top of the homogeneous (M = M0 up to 80 km) region modelled here

# Table 4: base geopotential altitude Hb (m) and molecular-scale temperature gradient Lb (K/m).
_HB = (0.0, 11_000.0, 20_000.0, 32_000.0, 47_000.0, 51_000.0, 71_000.0)
_LB = (-0.0065, 0.0, 0.001, 0.0028, 0.0, -0.0028, -0.0020)
_T0, _P0 = 288.15, 101_325.0  # K, Pa, sea level, US-1976 sect. 1.2.1


def _layer_bases() -> tuple[list[float], list[float]]:
    """Base temperature and pressure of every layer, integrated from sea level (US-1976 eqs. 23, 33a/b)."""
    tb, pb = [_T0], [_P0]
    for i in range(len(_HB) - 1):
        dh, lapse = _HB[i + 1] - _HB[i], _LB[i]
        t_next = tb[i] + lapse * dh
        if lapse == 0.0:
            p_next = pb[i] * math.exp(-G0 * dh / (R_AIR * tb[i]))
        else:
            p_next = pb[i] * (tb[i] / t_next) ** (G0 / (R_AIR * lapse))
        tb.append(t_next)
        pb.append(p_next)
    return tb, pb


_TB, _PB = (tuple(v) for v in _layer_bases())
# Table 8: ratio M/M0 of mean molecular weight, geometric altitude 80-86 km every 0.5 km.
_MRATIO_Z = tuple(80_000.0 + 500.0 * i for i in range(13))
_MRATIO = (1.0, 0.999996, 0.999988, 0.999969, 0.999938, 0.999904, 0.999864,
           0.999822, 0.999778, 0.999731, 0.999681, 0.999627, 0.999579)

def atmosphere(h: Tensor | float, check: bool = True) -> dict[str, Tensor]:
    """US-1976 standard atmosphere at geometric altitude ``h``.

    Parameters
    ----------
    h : Tensor or float, any shape, m
        Geometric altitude above mean sea level, within [-5 km, 86 km].
    check : bool
        Raise :class:`EnvelopeError` for altitudes outside [-5 km, 86 km] or not finite, and
        :class:`~hsuav_torch.errors.ArgumentError` for an ``h`` that is no real tensor or number (a host
        sync; the plant's hot path passes ``False`` and flags envelope exits itself).

    Returns
    -------
    dict of Tensor, each shaped like ``h``
        ``density`` (kg/m^3), ``temperature`` (kinetic, K), ``pressure`` (Pa),
        ``speed_of_sound`` (m/s).
    """
    if check:
        h = _checks.real_tensor("h", h, "a real tensor or number (m)", torch.get_default_dtype())
    h = torch.as_tensor(h, dtype=torch.get_default_dtype() if not torch.is_tensor(h) else None)
    if not h.is_floating_point():
        h = h.to(torch.get_default_dtype())
    if check:
        bad = (h < H_MIN) | (h > H_MAX) | ~torch.isfinite(h)
        if bool(bad.any()):
            raise EnvelopeError(
                f"atmosphere: altitude h={h[bad].flatten()[0].item():.6g} m outside the US-1976 range "
                f"[{H_MIN:.0f}, {H_MAX:.0f}] m")
    geop = R0 * h / (R0 + h)  # geopotential altitude, US-1976 eq. 18
    hb_i, lb_i, tb_i, pb_i = segment_lookup(geop, _HB[1:], _HB, _LB, _TB, _PB)
    t_m = tb_i + lb_i * (geop - hb_i)  # molecular-scale temperature, eq. 23
    isothermal = lb_i == 0.0
    safe_l = torch.where(isothermal, torch.ones_like(lb_i), lb_i)
    p_grad = pb_i * torch.pow(tb_i / t_m, G0 / (R_AIR * safe_l))  # eq. 33a
    p_iso = pb_i * torch.exp(-G0 * (geop - hb_i) / (R_AIR * tb_i))  # eq. 33b
    pressure = torch.where(isothermal, p_iso, p_grad)
    density = pressure / (R_AIR * t_m)  # eq. 42 with T_M, valid with M variable
    speed = torch.sqrt(GAMMA * R_AIR * t_m)  # eq. 50: gamma R* T / M = gamma R T_M
    # Kinetic temperature T = T_M M/M0 (eq. 21); M/M0 departs from 1 only above 80 km (Table 8).
    hc = h.clamp(min=_MRATIO_Z[0], max=_MRATIO_Z[-1])
    z_j, r_j, r_next = segment_lookup(hc, _MRATIO_Z[1:12], _MRATIO_Z, _MRATIO, _MRATIO[1:])  # 12 segments of 0.5 km
    ratio = r_j + (hc - z_j) / 500.0 * (r_next - r_j)
    return {"density": density, "temperature": t_m * ratio, "pressure": pressure, "speed_of_sound": speed}
