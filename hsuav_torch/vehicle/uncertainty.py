"""Per-environment multiplicative parameter uncertainty, sampled from a seeded distribution.

Every physical parameter and every aerodynamic coefficient group carries a multiplier
``k = 1 + r * xi`` per environment, with ``r`` the relative half-range (uniform) or standard
deviation (normal, truncated at 3 sigma). ``xi`` is a counter-based draw (:mod:`hsuav_torch.counter_rng`),
a function of (seed, environment index, parameter name) alone: environment i is the same vehicle in a
batch of any size, alone (``env_ids=[i]``) or on any device. One batch is then a Monte-Carlo set; the
nominal model (all k = 1) is what the controller knows. Every multiplier is > 0 (r < 1 uniform, r < 1/3
normal), except where ``overrides`` set one to 0 on purpose (a lost control surface).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from typing import Sequence

import torch
from torch import Tensor

from ..counter_rng import environment_indices, normal, seed_key, uniform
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
# A zero or negative multiplier of these is no vehicle (division by the mass or an inertia).
_POSITIVE = ("mass", "ixx", "iyy", "izz")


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
                if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                    raise ConfigError(f"uncertainty.overrides.{env}.{name}", v, "a finite multiplier >= 0")
                if v == 0 and set(ALIASES.get(name, (name,))) & set(_POSITIVE):
                    raise ConfigError(f"uncertainty.overrides.{env}.{name}", v,
                                      f"a multiplier > 0 (a zero {name} is no vehicle)")
        if self.distribution not in ("uniform", "normal"):
            raise ConfigError("uncertainty.distribution", self.distribution, "'uniform' or 'normal'")
        for k, v in self.ranges.items():
            if k not in UNCERTAIN_NAMES and k not in ALIASES:
                raise ConfigError(f"uncertainty.ranges.{k}", v,
                                  f"a name in {list(UNCERTAIN_NAMES)} or an alias in {list(ALIASES)}")
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or not 0.0 <= v < 1.0:
                raise ConfigError(f"uncertainty.ranges.{k}", v, "a number in [0, 1)")
            if self.distribution == "normal" and v >= 1.0 / 3.0:
                raise ConfigError(f"uncertainty.ranges.{k}", v, "a standard deviation < 1/3 with distribution 'normal' "
                                  "(draws are truncated at 3 sigma; a larger one gives multipliers <= 0)")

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


def sample_multipliers(spec: UncertaintySpec | None, batch_size: int, seed: int | Sequence[int],
                       device: torch.device | str | None = None, dtype: torch.dtype = torch.float64,
                       env_ids: Sequence[int] | None = None) -> dict[str, Tensor]:
    """Draw one multiplier per environment for every name of :data:`UNCERTAIN_NAMES`.

    Parameters
    ----------
    spec : UncertaintySpec or None (None: every multiplier is 1)
    batch_size : int, B >= 1
    seed : int in [0, 2**63) (or B of them, one per environment), with the environment index and the parameter name
        the only inputs of a draw.
    env_ids : the B environment indices (default 0 .. B - 1). ``overrides`` are keyed by environment index; with
        explicit ``env_ids`` the overrides of the other environments of the set are left out (a rerun of one
        environment keeps the set's overrides), without them an index >= B is an error.

    Returns
    -------
    dict of str to Tensor [B]
        Multipliers in the order of :data:`UNCERTAIN_NAMES`. The draw of (environment, name) does not
        depend on the batch size, the other environments, the other names' ranges, the device or the dtype.
    """
    if batch_size < 1:
        raise ConfigError("sim.batch_size", batch_size, "an integer >= 1")
    ids = environment_indices(batch_size, env_ids)
    if ids.shape != (batch_size,):
        raise ConfigError("sim.env_ids", ids.tolist(), f"{batch_size} environment indices, one per environment")
    ranges = spec.expanded() if spec is not None else dict.fromkeys(UNCERTAIN_NAMES, 0.0)
    key = seed_key(seed)
    out = {}
    for name in UNCERTAIN_NAMES:
        stream = zlib.crc32(name.encode())  # a stable key per name: adding a name changes no other draw
        if spec is not None and spec.distribution == "normal":
            xi = normal(key, ids, stream).clamp(-3.0, 3.0)
        else:
            xi = 2.0 * uniform(key, ids, stream) - 1.0
        out[name] = (1.0 + ranges[name] * xi).to(device=device, dtype=dtype)
    position = {int(e): i for i, e in enumerate(ids.tolist())}
    for env, values in (spec.overrides.items() if spec is not None else ()):
        if env not in position:
            if env_ids is not None and env >= 0:
                continue  # another environment of the Monte-Carlo set than the ones this run flies
            raise ConfigError(f"uncertainty.overrides.{env}", values, f"an environment index in [0, {batch_size})")
        for name, v in values.items():
            for target in ALIASES.get(name, (name,)):
                out[target][position[env]] = v
    return out
