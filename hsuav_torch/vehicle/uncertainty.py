"""Per-environment parameter uncertainty, sampled from a seeded distribution: multipliers and structured errors.

Multipliers. Every physical parameter and every aerodynamic coefficient group carries a multiplier
``k = 1 + r * xi`` per environment, with ``r`` the relative half-range (uniform) or standard
deviation (normal, truncated at 3 sigma). Every multiplier is > 0 (r < 1 uniform, r < 1/3 normal),
except where ``overrides`` set one to 0 on purpose (a lost control surface). Near one flight condition
a multiplier is a constant plus a small linear term of the lumped uncertainty: any adaptive bias cancels it.

Structured errors (:data:`STRUCTURED_ERRORS`). Terms the nominal model does not contain at all, whose
size depends on the flight condition, so that the lumped uncertainty Delta(x) changes shape along a run
that spans the envelope: stability- and damping-derivative errors (Cm_alpha, Cm_q, Cl_beta, Cn_beta,
Cn_r), smooth nonlinear pitching-moment terms in alpha (a curvature and a local bump) and a loss of
control power that grows with alpha. Each has an amplitude ``e = r * xi`` per environment (``r`` in the
term's own unit; one-sided terms ``e = r * |xi|`` with xi uniform in [-1, 1] or normal, truncated at 3).

Every draw ``xi`` is counter-based (:mod:`hsuav_torch.counter_rng`), a function of (seed, environment
index, name) alone: environment i is the same vehicle in a batch of any size, alone (``env_ids=[i]``) or
on any device. One batch is then a Monte-Carlo set; the nominal model (all k = 1, no structured error) is
what the controller knows.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

import torch
from torch import Tensor

from ..counter_rng import environment_indices, normal, seed_key, uniform
from ..errors import ConfigError

__all__ = ["AERO_GROUPS", "PHYSICAL_PARAMS", "UNCERTAIN_NAMES", "ALIASES", "STRUCTURED_ERRORS", "StructuredError",
           "UncertaintySpec", "sample_multipliers", "sample_errors", "coefficient_errors"]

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


class StructuredError(NamedTuple):
    """One structured error term of the true plant: its amplitude's unit, its form and why it is plausible."""

    unit: str
    form: str
    why: str
    one_sided: bool = False


# Reference points of the alpha-dependent terms (deg). Ours, not from a source: they sit inside the alpha range
# the envelope scenario flies (1.5-3.0 deg on the take-off vehicle at Mach 15, conf/scenario/envelope.yaml).
ALPHA_REF_DEG = 2.5  # the linear and quadratic terms vanish here (about the take-off vehicle's level trim, 2.58)
BUMP_ALPHA_DEG, BUMP_WIDTH_DEG = 3.0, 0.4  # centre and 1/e half-width of the local pitching-moment bump
LOSS_ALPHA_DEG, LOSS_WIDTH_DEG = 3.0, 1.0  # midpoint and width of the control-power loss's rise with alpha

# Scales for choosing amplitudes, from the fits (hsuav_torch.vehicle.aero) at Mach 15: Cm_alpha about the mrc
# 0.023/rad at 2.6 deg, about the c.g. with the lift transfer x_cg/cbar * CL_alpha (CL_alpha = 0.66/rad) 0.10/rad
# for the take-off vehicle and 0.14/rad for the light one; one elevon gives 2.2e-4 of Cm per deg; Cm_q = -0.22,
# Cl_beta = -0.018/rad, Cn_beta = -0.062/rad, Cn_r = -0.42 (per unit rate * length / 2V).
STRUCTURED_ERRORS: dict[str, StructuredError] = {
    "dCm_alpha": StructuredError(
        "1/rad", "dCm = e (alpha - alpha_ref)",
        "pitch-stiffness error: the c.g.-referenced Cm_alpha of a slender hypersonic body is a small difference "
        "of large terms (it changes sign between 2 and 4.5 deg about the mrc), so its error is large in relative "
        "terms and changes the short-period shape, not its scale"),
    "dCm_alpha2": StructuredError(
        "1/rad^2", "dCm = e (alpha - alpha_ref)^2",
        "curvature of Cm(alpha) the quintic fits miss (they fit a sparse Mach/alpha grid); the nominal model "
        "has the wrong slope everywhere but at alpha_ref"),
    "dCm_bump": StructuredError(
        "-", "dCm = e exp(-((alpha - alpha_b) / w)^2)",
        "a local nonlinearity (e.g. shock-shock or shock-boundary-layer interaction on the elevons turning on "
        "over a narrow alpha band) that no constant and no linear term reproduces"),
    "dCm_q": StructuredError(
        "-", "dCm = e q cbar / (2 V)",
        "pitch-damping error (damping derivatives are the least certain data of the database); small at Mach 15 "
        "where cbar / 2V ~ 2.7e-3 s"),
    "dCl_beta": StructuredError(
        "1/rad", "dCl = e beta", "dihedral-effect error: zero in symmetric flight, felt only with sideslip"),
    "dCn_beta": StructuredError(
        "1/rad", "dCn = e beta",
        "directional-stability error: the vertical tail of a hypersonic vehicle loses effectiveness in the "
        "forebody's wake, which the fits average out"),
    "dCn_r": StructuredError(
        "-", "dCn = e r b / (2 V)", "yaw-damping error; small at Mach 15 where b / 2V ~ 2e-3 s"),
    "control_loss": StructuredError(
        "-", "Cl, Cm, Cn control increments * (1 - e s(alpha)), s = (1 + tanh((alpha - alpha_l) / w_l)) / 2",
        "control power lost progressively with alpha (rudder shielded by the forebody, elevon flow separation "
        "ahead of the hinge line): the nominal control-effectiveness matrix b2 is then wrong by an amount that "
        "depends on the flight condition; force increments are kept", one_sided=True),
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
    errors : dict of str to float
        Amplitude (uniform half-range, or normal standard deviation) of each structured error term of
        :data:`STRUCTURED_ERRORS`, in the term's unit, e.g. ``{"dCm_alpha": 0.03, "control_loss": 0.3}``.
    overrides : dict of int to dict of str to float
        Multipliers or structured-error amplitudes set explicitly for given environments after the draw, e.g.
        ``{3: {"Cm_control": 0.1}}`` (names or aliases) or ``{3: {"dCm_bump": 5e-4}}``; the other environments
        keep their draws.
    """

    ranges: dict[str, float] = field(default_factory=dict)
    distribution: str = "uniform"
    overrides: dict[int, dict[str, float]] = field(default_factory=dict)
    errors: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.overrides = {int(k): dict(v) for k, v in self.overrides.items()}
        self.errors = dict(self.errors)
        for env, values in self.overrides.items():
            for name, v in values.items():
                key = f"uncertainty.overrides.{env}.{name}"
                if name in STRUCTURED_ERRORS:
                    if not _checks_real(v) or (name == "control_loss" and not 0 <= v < 1):
                        raise ConfigError(key, v, "a finite amplitude" + (" in [0, 1)" if name == "control_loss"
                                                                          else f" ({STRUCTURED_ERRORS[name].unit})"))
                    continue
                if name not in UNCERTAIN_NAMES and name not in ALIASES:
                    raise ConfigError(key, v, f"a name in {list(UNCERTAIN_NAMES)}, an alias in {list(ALIASES)} "
                                      f"or a structured error in {list(STRUCTURED_ERRORS)}")
                if not _checks_real(v) or v < 0:
                    raise ConfigError(key, v, "a finite multiplier >= 0")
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
        for k, v in self.errors.items():
            key = f"uncertainty.errors.{k}"
            if k not in STRUCTURED_ERRORS:
                raise ConfigError(key, v, f"a structured error in {list(STRUCTURED_ERRORS)}")
            if not _checks_real(v) or v < 0:
                raise ConfigError(key, v, f"a finite amplitude >= 0 ({STRUCTURED_ERRORS[k].unit})")
            if k == "control_loss" and v * (3.0 if self.distribution == "normal" else 1.0) >= 1.0:
                raise ConfigError(key, v, "an amplitude < 1" + (" / 3 with distribution 'normal' (draws are truncated "
                                  "at 3 sigma)" if self.distribution == "normal" else "") + ": a loss of 1 or more "
                                  "leaves no control power or reverses it")

    def draw_multipliers(self, batch_size: int, seed: int | Sequence[int], device: torch.device | str | None = None,
                         dtype: torch.dtype = torch.float64, env_ids: Sequence[int] | None = None
                         ) -> dict[str, Tensor]:
        """The multiplier [B] of every name of :data:`UNCERTAIN_NAMES` for each environment
        (:func:`sample_multipliers` with this spec). An uncertainty family of one's own (a subclass, selected by
        ``uncertainty._target_``) overrides it; its draws must stay a function of (seed, environment index) alone,
        e.g. a transform of these."""
        return sample_multipliers(self, batch_size, seed, device, dtype, env_ids)

    def draw_errors(self, batch_size: int, seed: int | Sequence[int], device: torch.device | str | None = None,
                    dtype: torch.dtype = torch.float64, env_ids: Sequence[int] | None = None) -> dict[str, Tensor]:
        """The amplitude [B] of each structured error term (:func:`sample_errors` with this spec); overridable as
        :meth:`draw_multipliers`."""
        return sample_errors(self, batch_size, seed, device, dtype, env_ids)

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


def _checks_real(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _draws(batch_size: int, seed: int | Sequence[int], env_ids: Sequence[int] | None) -> tuple[Tensor, Tensor]:
    """(environment indices [B], seed key) of a draw, checked."""
    if batch_size < 1:
        raise ConfigError("sim.batch_size", batch_size, "an integer >= 1")
    ids = environment_indices(batch_size, env_ids)
    if ids.shape != (batch_size,):
        raise ConfigError("sim.env_ids", ids.tolist(), f"{batch_size} environment indices, one per environment")
    return ids, seed_key(seed)


def _xi(spec: UncertaintySpec | None, key: Tensor, ids: Tensor, stream_name: str) -> Tensor:
    """The standard draw [B] of ``stream_name``: uniform in [-1, 1], or normal truncated at +-3."""
    stream = zlib.crc32(stream_name.encode())  # a stable key per name: adding a name changes no other draw
    if spec is not None and spec.distribution == "normal":
        return normal(key, ids, stream).clamp(-3.0, 3.0)
    return 2.0 * uniform(key, ids, stream) - 1.0


def _override(out: dict[str, Tensor], spec: UncertaintySpec | None, ids: Tensor, batch_size: int,
              env_ids: Sequence[int] | None, names: Sequence[str]) -> None:
    """Set, in place, the values ``spec.overrides`` give the environments ``ids`` for the keys of ``out`` (``names``
    and the aliases that expand to them)."""
    position = {int(e): i for i, e in enumerate(ids.tolist())}
    for env, values in (spec.overrides.items() if spec is not None else ()):
        if env not in position:
            if env_ids is not None and env >= 0:
                continue  # another environment of the Monte-Carlo set than the ones this run flies
            raise ConfigError(f"uncertainty.overrides.{env}", values, f"an environment index in [0, {batch_size})")
        for name, v in values.items():
            for target in ALIASES.get(name, (name,)):
                if target in names:
                    out[target][position[env]] = v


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
    ids, key = _draws(batch_size, seed, env_ids)
    ranges = spec.expanded() if spec is not None else dict.fromkeys(UNCERTAIN_NAMES, 0.0)
    out = {name: (1.0 + ranges[name] * _xi(spec, key, ids, name)).to(device=device, dtype=dtype)
           for name in UNCERTAIN_NAMES}
    _override(out, spec, ids, batch_size, env_ids, UNCERTAIN_NAMES)
    return out


def sample_errors(spec: UncertaintySpec | None, batch_size: int, seed: int | Sequence[int],
                  device: torch.device | str | None = None, dtype: torch.dtype = torch.float64,
                  env_ids: Sequence[int] | None = None) -> dict[str, Tensor]:
    """Draw the amplitude [B] of every structured error that ``spec`` gives a range or an override.

    Arguments as :func:`sample_multipliers`. Returns a dict from names of :data:`STRUCTURED_ERRORS` to Tensor [B]
    (amplitude in the term's unit), empty without structured errors: the plant then computes none of them. The
    draw of (environment, name) depends on nothing else, as for the multipliers, and on a stream of its own."""
    ids, key = _draws(batch_size, seed, env_ids)
    if spec is None:
        return {}
    named_ = set(spec.errors) | {n for values in spec.overrides.values() for n in values if n in STRUCTURED_ERRORS}
    out = {}
    for name in STRUCTURED_ERRORS:
        if name in named_:
            xi = _xi(spec, key, ids, f"structured:{name}")
            amp = spec.errors.get(name, 0.0) * (xi.abs() if STRUCTURED_ERRORS[name].one_sided else xi)
            out[name] = amp.to(device=device, dtype=dtype)
    _override(out, spec, ids, batch_size, env_ids, tuple(out))
    return out


def coefficient_errors(errors: dict[str, Tensor], alpha: Tensor, beta: Tensor, pb: Tensor, qc: Tensor, rb: Tensor
                       ) -> tuple[dict[str, Tensor], Tensor | None]:
    """The structured errors' effect on the moment coefficients (each term's form in :data:`STRUCTURED_ERRORS`).

    Parameters
    ----------
    errors : amplitudes [B] by name (:func:`sample_errors`); alpha, beta : [B], rad
    pb, qc, rb : [B], the non-dimensional rates p b / 2V, q cbar / 2V, r b / 2V

    Returns
    -------
    (additive errors {"Cl", "Cm", "Cn"} -> Tensor [B], only the coefficients some term changes;
     the factor [B] on the Cl, Cm, Cn control increments, or None without ``control_loss``)
    """
    da = alpha - math.radians(ALPHA_REF_DEG)
    terms = {
        "dCm_alpha": ("Cm", lambda: da), "dCm_alpha2": ("Cm", lambda: da * da),
        "dCm_bump": ("Cm", lambda: torch.exp(-((alpha - math.radians(BUMP_ALPHA_DEG))
                                               / math.radians(BUMP_WIDTH_DEG)) ** 2)),
        "dCm_q": ("Cm", lambda: qc), "dCl_beta": ("Cl", lambda: beta), "dCn_beta": ("Cn", lambda: beta),
        "dCn_r": ("Cn", lambda: rb),
    }
    out: dict[str, Tensor] = {}
    for name, (coeff, shape) in terms.items():
        if name in errors:
            term = errors[name] * shape()
            out[coeff] = out[coeff] + term if coeff in out else term
    factor = None
    if "control_loss" in errors:
        s = 0.5 * (1.0 + torch.tanh((alpha - math.radians(LOSS_ALPHA_DEG)) / math.radians(LOSS_WIDTH_DEG)))
        factor = 1.0 - errors["control_loss"] * s
    return out, factor
