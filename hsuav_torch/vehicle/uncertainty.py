"""Per-environment multiplicative parameter uncertainty, sampled from a seeded distribution.

Every physical parameter and every aerodynamic coefficient group carries a multiplier
``k = 1 + r * xi`` per environment, with ``r`` the relative half-range (uniform) or standard
deviation (normal) and ``xi`` drawn from a ``torch.Generator`` seeded by ``seed``. One batch is
then a Monte-Carlo set; the nominal model (all k = 1) is what the controller knows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from ..errors import ConfigError

__all__ = ["AERO_GROUPS", "PHYSICAL_PARAMS", "UNCERTAIN_NAMES", "ALIASES", "UncertaintySpec", "sample_multipliers"]

# Coefficient groups of the plant: the static alpha/beta term, the control increments, and the rate damping.
AERO_GROUPS = (
    "CL_basic", "CL_control", "CD_basic", "CD_control", "CY_basic", "CY_control",
    "Cl_basic", "Cl_control", "Cl_damping", "Cm_basic", "Cm_control", "Cm_damping",
    "Cn_basic", "Cn_control", "Cn_damping",
)
PHYSICAL_PARAMS = ("mass", "ixx", "iyy", "izz", "x_cg", "thrust")
UNCERTAIN_NAMES = AERO_GROUPS + PHYSICAL_PARAMS
# Shorthands accepted in a spec; an explicit name given beside its alias wins.
ALIASES = {
    "aero": AERO_GROUPS,
    "inertia": ("ixx", "iyy", "izz"),
    "forces": ("CL_basic", "CL_control", "CD_basic", "CD_control", "CY_basic", "CY_control"),
    "moments": tuple(g for g in AERO_GROUPS if g[:2] in ("Cl", "Cm", "Cn")),
}


@dataclass
class UncertaintySpec:
    """Relative uncertainty of plant parameters.

    Attributes
    ----------
    ranges : dict of str to float
        Relative half-range (``uniform``) or standard deviation (``normal``) per name of
        :data:`UNCERTAIN_NAMES` or alias of :data:`ALIASES`; e.g. ``{"aero": 0.2, "mass": 0.1,
        "inertia": 0.1}`` is +-20 % on every aerodynamic group and +-10 % on mass and inertia.
    distribution : ``"uniform"`` or ``"normal"`` (normal draws are truncated at 3 sigma).
    overrides : dict of int to dict of str to float
        Multipliers set explicitly for given environments after the draw, e.g. ``{3: {"Cm_control": 0.1}}``
        (names or aliases); the other environments keep their draws.
    """

    ranges: dict[str, float] = field(default_factory=dict)
    distribution: str = "uniform"
    overrides: dict[int, dict[str, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.overrides = {int(k): dict(v) for k, v in self.overrides.items()}
        for env, values in self.overrides.items():
            for name, v in values.items():
                if name not in UNCERTAIN_NAMES and name not in ALIASES:
                    raise ConfigError(f"uncertainty.overrides.{env}.{name}", v,
                                      f"a name in {list(UNCERTAIN_NAMES)} or an alias in {list(ALIASES)}")
                if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                    raise ConfigError(f"uncertainty.overrides.{env}.{name}", v, "a finite multiplier >= 0")
        if self.distribution not in ("uniform", "normal"):
            raise ConfigError("uncertainty.distribution", self.distribution, "'uniform' or 'normal'")
        for k, v in self.ranges.items():
            if k not in UNCERTAIN_NAMES and k not in ALIASES:
                raise ConfigError(f"uncertainty.ranges.{k}", v,
                                  f"a name in {list(UNCERTAIN_NAMES)} or an alias in {list(ALIASES)}")
            if not isinstance(v, (int, float)) or not math.isfinite(v) or not 0.0 <= v < 1.0:
                raise ConfigError(f"uncertainty.ranges.{k}", v, "a number in [0, 1)")

    def expanded(self) -> dict[str, float]:
        """Relative range per name of :data:`UNCERTAIN_NAMES` (aliases resolved, explicit names win)."""
        out = dict.fromkeys(UNCERTAIN_NAMES, 0.0)
        for k, v in self.ranges.items():
            for name in ALIASES.get(k, ()):
                out[name] = float(v)
        for k, v in self.ranges.items():
            if k in out:
                out[k] = float(v)
        return out


def sample_multipliers(spec: UncertaintySpec | None, batch_size: int, seed: int,
                       device: torch.device | str | None = None, dtype: torch.dtype = torch.float64
                       ) -> dict[str, Tensor]:
    """Draw one multiplier per environment for every name of :data:`UNCERTAIN_NAMES`.

    Parameters
    ----------
    spec : UncertaintySpec or None (None: every multiplier is 1)
    batch_size : int, B >= 1
    seed : int, seeds a CPU ``torch.Generator``; draws do not depend on device or dtype.

    Returns
    -------
    dict of str to Tensor [B]
        Multipliers in the order of :data:`UNCERTAIN_NAMES`; the draws of one name do not change
        when the range of another changes.
    """
    if batch_size < 1:
        raise ConfigError("sim.batch_size", batch_size, "an integer >= 1")
    ranges = spec.expanded() if spec is not None else dict.fromkeys(UNCERTAIN_NAMES, 0.0)
    gen = torch.Generator().manual_seed(int(seed))
    out = {}
    for name in UNCERTAIN_NAMES:
        if spec is not None and spec.distribution == "normal":
            xi = torch.randn(batch_size, generator=gen, dtype=torch.float64).clamp(-3.0, 3.0)
        else:
            xi = 2.0 * torch.rand(batch_size, generator=gen, dtype=torch.float64) - 1.0
        out[name] = (1.0 + ranges[name] * xi).to(device=device, dtype=dtype)
    for env, values in (spec.overrides.items() if spec is not None else ()):
        if not 0 <= env < batch_size:
            raise ConfigError(f"uncertainty.overrides.{env}", values, f"an environment index in [0, {batch_size})")
        for name, v in values.items():
            for target in ALIASES.get(name, (name,)):
                out[target][env] = v
    return out
