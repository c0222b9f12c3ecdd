"""Mass, inertia, geometry and engine data of the winged-cone, with sources.

Sources (tags as in ``docs/sources/winged_cone_data.md``): S1 = NASA TM-102610 (Shaughnessy et al. 1990),
S2 = AIAA 2005-6257 (Keshmiri et al.), S3 = Zhang Yaokun, HUST M.Sc. thesis 2020, Table 2.1.
Conversions: 1 ft = 0.3048 m, 1 slug ft^2 = 1.355818 kg m^2.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

from ..errors import ConfigError

__all__ = ["VehicleParams", "PRESETS", "get_preset"]

SLUG_FT2 = 1.355818  # kg m^2 per slug ft^2


@dataclass(frozen=True)
class VehicleParams:
    """Nominal physical parameters of one vehicle configuration (SI units).

    Attributes
    ----------
    mass : kg.  ixx, iyy, izz : kg m^2 (products of inertia are negligible, S1 p. 10).
    x_cg : m, distance from the moment reference centre to the c.g., positive aft (S1 p. 10).
    s_ref : m^2, reference area.  span : m.  chord : m, mean aerodynamic chord.
    engine_zeta, engine_omega : damping ratio and natural frequency (rad/s) of the second-order
        throttle (equivalence-ratio) dynamics.
    throttle_min, throttle_max : limits of the equivalence ratio phi.
    """

    name: str
    mass: float
    ixx: float
    iyy: float
    izz: float
    x_cg: float
    s_ref: float = 334.73  # 3603 ft^2, S1 Table I p. 16; S2 Table 1
    span: float = 18.288  # 60 ft, S1 Table I p. 16
    chord: float = 24.384  # 80 ft, S1 Table I p. 16
    # No source gives the engine's zeta, omega_n (winged_cone_data.md s. 5a, s. 11). Chosen: zeta = 0.7
    # for a well-damped, overshoot-free thrust response; omega_n = 5 rad/s keeps the speed loop one
    # decade below the attitude loops (k2 = 11, k3 = 13 1/s) and below the 20-50 rad/s actuators.
    engine_zeta: float = 0.7
    engine_omega: float = 5.0
    # The Wang-Stengel C_T fit changes slope at phi = 1; S1 Fig. 34 spans phi = 0..10. phi <= 1.5 keeps the
    # fit near the range its authors flew (trim phi ~ 0.25 at Mach 15) while leaving margin to accelerate.
    throttle_min: float = 0.0
    throttle_max: float = 1.5

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("name", "x_cg", "throttle_min"):
                continue
            if not (isinstance(v, (int, float)) and v > 0):
                raise ConfigError(f"vehicle.{f.name}", v, "a positive number")
        if not self.throttle_min < self.throttle_max:
            raise ConfigError("vehicle.throttle_max", self.throttle_max, f"> throttle_min={self.throttle_min}")

    def replace(self, **changes: float) -> "VehicleParams":
        """A copy with some fields changed (unknown names raise :class:`ConfigError`)."""
        names = {f.name for f in fields(self)}
        for k in changes:
            if k not in names:
                raise ConfigError(f"vehicle.{k}", changes[k], f"one of {sorted(names)}")
        return replace(self, **changes)


PRESETS: dict[str, VehicleParams] = {
    # Light end of the TM mass model (engine shutdown, 140,000 lb), the set of S3 Table 2.1 p. 14:
    # m0 = 63,500 kg, Jx = 637,234, Jy = Jz = 6,101,181 kg m^2 (470,000 / 4,500,000 slug ft^2),
    # x_cg = 4.467 m (14.66 ft) aft of the mrc; matches S1 Fig. 33 at 140,000 lb [F].
    "light": VehicleParams(name="light", mass=63_500.0, ixx=637_234.0, iyy=6_101_181.0,
                           izz=6_101_181.0, x_cg=4.467),
    # Take-off gross weight 300,000 lb = 136,078 kg (S1 pp. 6, 11; S2 p. 3). Inertias read off S1 Fig. 33
    # at 300,000 lb [F]: Ixx ~ 8.5-9.5e5, Iyy = Izz ~ 8.6-9.8e6 slug ft^2; mid readings 9.0e5 and 9.2e6.
    # x_cg = 2.85 m: GHV_open cg_inertia_variation.m at 136,078 kg [C], = 9.35 ft, matching Fig. 33 (~9.4 ft).
    "takeoff": VehicleParams(name="takeoff", mass=136_078.0, ixx=9.0e5 * SLUG_FT2,
                             iyy=9.2e6 * SLUG_FT2, izz=9.2e6 * SLUG_FT2, x_cg=2.85),
    # A documented departure from the data: the light vehicle with its c.g. moved to the mrc, which cuts its
    # pitch instability (+4.5 to +1.5 s^-1 at Mach 15, docs/analysis.md) and lets the paper-like larger-alpha
    # manoeuvres be trimmed.
    "light_cg_at_mrc": VehicleParams(name="light_cg_at_mrc", mass=63_500.0, ixx=637_234.0,
                                     iyy=6_101_181.0, izz=6_101_181.0, x_cg=0.0),
}


def get_preset(name: str) -> VehicleParams:
    """The vehicle preset called ``name`` (see :data:`PRESETS`)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError("vehicle.preset", name, f"one of {sorted(PRESETS)}") from None
