"""Keshmiri-Colgren-Mirmirani hypersonic analytic fits of the winged-cone aerodynamics.

Source: S. Keshmiri, R. Colgren, M. Mirmirani, "Development of an Aerodynamic Database for a
Generic Hypersonic Air Vehicle", AIAA 2005-6257, Section IV, hypersonic set (pp. 5-13), as
transcribed in ``docs/sources/winged_cone_data.md`` section 3 (checked there against all 243 printed
numbers and against two public codes). Conventions are those of NASA TM-102610 (Shaughnessy et al.
1990, pp. 7-10): alpha ``a`` in deg inside the fits, beta in rad, deflections ``d`` in deg, elevons
positive trailing edge up, rudder positive trailing edge left; the TM subscript ``de`` is the *left*
elevon and ``da`` the *right* elevon, with CY_de = -CY_da, Cl_de = -Cl_da, Cn_de = -Cn_da and the
other elevon increments equal functions of their own deflection.

The fits are kept below as the printed text, term for term, and parsed once at import into
monomial exponent tables; they are evaluated as one batched monomial-times-matrix product, and
their derivatives in ``a`` and ``d`` (for the controller's control-effectiveness matrix) follow
exactly from the same tables.
"""

from __future__ import annotations

import functools
import math
import re

import torch
from torch import Tensor

from .. import _checks
from ..errors import ArgumentError
from .. import _lowering

__all__ = [
    "aero_coefficients", "aero_groups", "control_increments", "control_derivative_columns",
    "evaluate_fits",
    "ALPHA_RANGE_DEG", "DELTA_MAX_DEG", "MACH_RANGE", "COEFFS",
]

RAD2DEG = 180.0 / math.pi
COEFFS = ("CL", "CD", "CY", "Cl", "Cm", "Cn")
# Validity range of the fits: the database grid (TM-102610 p. 8; AIAA 2005-6257 p. 3): alpha -1..12 deg,
# each surface +-20 deg; the hypersonic set is used from Mach 4 to 24 (winged_cone_data.md s. 3).
ALPHA_RANGE_DEG = (-1.0, 12.0)
DELTA_MAX_DEG = 20.0
MACH_RANGE = (4.0, 24.0)

# Functions of (a, M): the alpha/beta terms (CYb, Clb, Cnb per rad of beta) and the damping derivatives.
_BASIC = {
    "CLa": """-8.19E-02 +4.70E-02*M +1.86E-02*a -4.73E-04*a*M -9.19E-03*M^2 -1.52E-04*a^2 +5.99E-07*(a*M)^2
        +7.74E-04*M^3 +4.08E-06*a^3 -2.93E-05*M^4 -3.91E-07*a^4 +4.12E-07*M^5 +1.30E-08*a^5""",
    "CDa": """8.717E-02 -3.307E-02*M +3.179E-03*a -1.250E-04*a*M +5.036E-03*M^2 -1.100E-03*a^2 +1.405E-07*(a*M)^2
        -3.658E-04*M^3 +3.175E-04*a^3 +1.274E-05*M^4 -2.985E-05*a^4 -1.705E-07*M^5 +9.766E-07*a^5""",
    # The printed leading term is "+ * (-2.9253e-001)": its factor is missing; read as M
    # (winged_cone_data.md s. 3, footnote (*): -0.371/rad at Mach 15, as S1 Fig. 11).
    "CYb": """-2.9253E-01*M +2.8803E-03*a -2.8943E-04*a*M +5.4822E-02*M^2 +7.3535E-04*a^2 -4.6490E-09*(a*M^2)^2
        -2.0675E-08*(a^2*M)^2 +4.6205E-06*(a*M)^2 +2.6144E-11*(a^2*M^2)^2 -4.3203E-03*M^3 -3.7405E-04*a^3
        +1.5495E-04*M^4 +2.8183E-05*a^4 -2.0829E-06*M^5 -5.2083E-07*a^5""",
    "Clb": """-1.402E-01 +3.326E-02*M -7.590E-04*a +8.596E-06*a*M -3.794E-03*M^2 +2.354E-06*a^2 -1.044E-08*(a*M)^2
        +2.219E-04*M^3 -8.964E-18*a^3 -6.462E-06*M^4 +3.803E-19*a^4 +7.419E-08*M^5 -3.353E-21*a^5""",
    "Clr": """3.82E-01 -1.06E-01*M +1.94E-03*a -8.15E-05*a*M +1.45E-02*M^2 -9.76E-06*a^2 +4.49E-08*(a*M)^2
        -1.02E-03*M^3 -2.70E-07*a^3 +3.56E-05*M^4 +3.19E-08*a^4 -4.81E-07*M^5 -1.06E-09*a^5""",
    "Clp": """-2.99E-01 +7.47E-02*M +1.38E-03*a -8.78E-05*a*M -9.13E-03*M^2 -2.04E-04*a^2 -1.52E-07*(a*M)^2
        +5.73E-04*M^3 -3.86E-05*a^3 -1.79E-05*M^4 +4.21E-06*a^4 +2.20E-07*M^5 -1.15E-07*a^5""",
    "Cma": """-2.192E-02 +7.739E-03*M -2.260E-03*a +1.808E-04*a*M -8.849E-04*M^2 +2.616E-04*a^2 -2.880E-07*(a*M)^2
        +4.617E-05*M^3 -7.887E-05*a^3 -1.143E-06*M^4 +8.288E-06*a^4 +1.082E-08*M^5 -2.789E-07*a^5""",
    "Cmq": """-1.36E+00 +3.86E-01*M +7.85E-04*a +1.40E-04*a*M -5.42E-02*M^2 +2.36E-03*a^2 -1.95E-06*(a*M)^2
        +3.80E-03*M^3 -1.48E-03*a^3 -1.30E-04*M^4 +1.69E-04*a^4 +1.71E-06*M^5 -5.93E-06*a^5""",
    "Cnb": """6.9980E-04*a +5.9115E-02*M -7.5250E-05*a*M +2.5160E-04*a^2 -1.4824E-02*M^2 -2.1924E-07*(a*M)^2
        -1.0777E-04*a^3 +1.2692E-03*M^3 +1.0707E-08*(a*M)^3 +9.4989E-06*a^4 -4.7098E-05*M^4
        -5.5472E-11*(a*M)^4 -2.5953E-07*a^5 +6.4284E-07*M^5 +8.5863E-14*(a*M)^5""",
    "Cnp": """3.68E-01 -9.79E-02*M +7.61E-16*a +1.24E-02*M^2 -4.64E-16*a^2 -8.05E-04*M^3 +1.01E-16*a^3
        +2.57E-05*M^4 -9.18E-18*a^4 -3.20E-07*M^5 +2.96E-19*a^5""",
    "Cnr": """-2.41E+00 +5.96E-01*M -2.74E-03*a +2.09E-04*a*M -7.57E-02*M^2 +1.15E-03*a^2 -6.53E-08*(a*M)^2
        +4.90E-03*M^3 -3.87E-04*a^3 -1.57E-04*M^4 +3.60E-05*a^4 +1.96E-06*M^5 -1.18E-06*a^5""",
}
# Increments of one elevon, functions of (a, M, d): the TM "da" (right elevon) forms.
_ELEVON = {
    "CL": """-1.45E-05 +1.01E-04*a +7.10E-06*M -4.14E-04*d -3.51E-06*a*d +4.70E-06*a*M +8.72E-06*M*d
        -1.70E-07*a*M*d""",
    "CD": """4.5548E-04 +2.5411E-05*a -1.1436E-04*M -3.6417E-05*d -5.3015E-07*a*M*d +3.2187E-06*a^2
        +3.0140E-06*M^2 +6.9629E-06*d^2 +2.1026E-12*(a*M*d)^2""",
    "CY": """-1.02E-06 -1.12E-07*a +4.48E-07*M +2.27E-07*d +4.11E-09*a*M*d +2.82E-09*a^2 -2.36E-08*M^2
        -5.04E-08*d^2 +4.50E-14*(a*M*d)^2""",
    "Cl": """3.570E-04 -9.569E-05*a -3.598E-05*M +1.170E-04*d +2.794E-08*a*M*d +4.950E-06*a^2
        +1.411E-06*M^2 -1.160E-06*d^2 -4.641E-11*(a*M*d)^2""",
    "Cm": """-5.67E-05 -6.59E-05*a -1.51E-06*M +2.89E-04*d +4.48E-06*a*d -4.46E-06*a*M -5.87E-06*M*d
        +9.72E-08*a*M*d""",
    "Cn": """2.10E-04 +1.83E-05*a -3.56E-05*M -1.30E-05*d -8.93E-08*a*M*d -6.39E-07*a^2 +8.16E-07*M^2
        +1.97E-06*d^2 +1.41E-11*(a*M*d)^2""",
}
# Rudder increments, functions of (a, M, d) with d = dr. The rudder adds no lift (TM-102610 p. 8).
_RUDDER = {
    "CL": "0.0",
    "CD": """7.50E-04 -2.29E-05*a -9.69E-05*M -1.83E-06*d +9.13E-09*a*M*d +8.76E-07*a^2 +2.70E-06*M^2
        +1.9701E-06*d^2 -1.7702E-11*(a*M*d)^2""",
    "CY": "-1.43E-18 +4.86E-20*a +1.86E-19*M +3.84E-04*d -1.17E-05*a*d -1.07E-05*M*d +2.60E-07*a*M*d",
    "Cl": """-5.0103E-19 +6.2723E-20*a +2.3418E-20*M +1.1441E-04*d -2.6824E-06*a*d -3.4201E-21*a*M
        -3.5496E-06*M*d +5.5547E-08*a*M*d""",
    # Its Mach polynomial does not vanish at d = 0 (winged_cone_data.md s. 3.2); see AeroCorrections.
    "Cm": """-2.79E-05*a -5.89E-08*a^2 +1.58E-03*M^2 +6.42E-08*a^3 -6.69E-04*M^3 -2.10E-08*a^4 +1.05E-04*M^4
        +1.43E-07*d^4 +3.14E-09*a^5 -7.74E-06*M^5 -4.77E-22*d^5 -2.18E-10*a^6 +2.70E-07*M^6 -3.38E-10*d^6
        +5.74E-12*a^7 -3.58E-09*M^7 +2.63E-24*d^7""",
    "Cn": """2.85E-18 -3.59E-19*a -1.26E-19*M -5.28E-04*d +1.39E-05*a*d +1.57E-20*a*M +1.65E-05*M*d
        -3.13E-07*a*M*d""",
}
# Sign of the left elevon's increment relative to the right one's (TM: CY_de = -CY_da etc.).
_LEFT_SIGN = {"CL": 1.0, "CD": 1.0, "CY": -1.0, "Cl": -1.0, "Cm": 1.0, "Cn": -1.0}

_TERM = re.compile(r"^([+-]?\d+\.\d+(?:E[+-]\d+)?)(?:\*(.+))?$")
_VARS = {"a": 0, "M": 1, "d": 2}


def _factor_exponents(expr: str) -> list[int]:
    """Exponents (a, M, d) of a product such as ``a*M^2`` or ``(a^2*M)^2``."""
    exps = [0, 0, 0]
    depth, start, parts = 0, 0, []
    for i, ch in enumerate(expr + "*"):
        depth += ch == "("
        depth -= ch == ")"
        if ch == "*" and depth == 0:
            parts.append(expr[start:i])
            start = i + 1
    for part in parts:
        power = 1
        m = re.fullmatch(r"(.+)\^(\d+)", part)
        if m and (part.startswith("(") and m.group(1).endswith(")") or "(" not in part):
            part, power = m.group(1), int(m.group(2))
        inner = [0, 0, 0]
        if part.startswith("(") and part.endswith(")"):
            inner = _factor_exponents(part[1:-1])
        elif part in _VARS:
            inner[_VARS[part]] = 1
        else:
            raise ValueError(f"aero fit: cannot parse factor {part!r}")
        exps = [e + power * f for e, f in zip(exps, inner)]
    return exps


def _parse(text: str) -> dict[tuple[int, int, int], float]:
    """Monomial exponents (a, M, d) -> coefficient of a printed polynomial."""
    terms: dict[tuple[int, int, int], float] = {}
    for tok in text.split():
        m = _TERM.match(tok)
        if not m:
            raise ValueError(f"aero fit: cannot parse term {tok!r}")
        key = tuple(_factor_exponents(m.group(2))) if m.group(2) else (0, 0, 0)
        terms[key] = terms.get(key, 0.0) + float(m.group(1))
    return terms


class _PolySet:
    """Polynomials in n variables, evaluated together.

    ``polynomials`` is a list of dicts {exponent tuple (n variables): coefficient}, one per output. Eager
    code evaluates them as (monomials [..., n_mono]) @ (coefficients [n_mono, k]): a few large ops;
    :meth:`columns` lets :mod:`hsuav_torch._lowering` write them out term by term under ``torch.compile``.
    """

    def __init__(self, name: str, polynomials: list[dict[tuple[int, ...], float]], n_vars: int) -> None:
        self.name, self.n_vars, self.n_out = name, n_vars, len(polynomials)
        _lowering.register_polynomials(self)
        self.exps = sorted({e for poly in polynomials for e in poly})
        self.coef = [[poly.get(e, 0.0) for poly in polynomials] for e in self.exps]
        self.max_exp = max(max(e) for e in self.exps)
        self._cache: dict[tuple, tuple[Tensor, Tensor, Tensor]] = {}

    def differentiated(self, wrt: int | None) -> tuple[list[tuple[int, ...]], list[list[float]]]:
        """(exponents per monomial, coefficient rows [n_mono][k]) of the polynomials, or of their derivatives in
        variable number ``wrt``: d/dv prod v_i^e_i = e_v v^(e_v - 1) prod_(i != v) v_i^e_i (a monomial without v
        gets coefficient 0 and keeps its exponents)."""
        if wrt is None:
            return self.exps, self.coef
        exps = [e[:wrt] + (max(e[wrt] - 1, 0),) + e[wrt + 1:] for e in self.exps]
        return exps, [[c * e[wrt] for c in row] for e, row in zip(self.exps, self.coef)]

    def _tables(self, device: torch.device, dtype: torch.dtype, wrt: int | None) -> tuple[Tensor, Tensor, Tensor]:
        key = (device, dtype, wrt)
        if key not in self._cache:
            with torch.inference_mode(False):  # made in a run's inference mode, the tables still serve autograd
                self._cache[key] = self._new_tables(device, dtype, wrt)
        return self._cache[key]

    def _new_tables(self, device: torch.device, dtype: torch.dtype, wrt: int | None) -> tuple[Tensor, Tensor, Tensor]:
        """(flat gather index [n_mono, n_vars], coefficients [n_mono, n_out], exponents [max_exp + 1])."""
        exps_, coef_ = self.differentiated(wrt)
        idx = torch.tensor(exps_, dtype=torch.long)  # [n_mono, n_vars]
        coef = torch.tensor(coef_, dtype=torch.float64)
        # Flat gather index into the stacked power table [..., n_vars * (max_exp + 1)].
        flat = idx + torch.arange(self.n_vars).unsqueeze(0) * (self.max_exp + 1)
        exps = torch.arange(self.max_exp + 1, dtype=torch.float64)
        return flat.to(device), coef.to(device=device, dtype=dtype), exps.to(device=device, dtype=dtype)

    def columns(self, *variables: Tensor, wrt: int | None = None, cols: slice = slice(None)) -> list[Tensor]:
        """Values of the polynomials ``cols`` (or their derivatives in variable number ``wrt``), one tensor each, in
        the broadcast shape of ``variables`` (:func:`hsuav_torch._lowering.polynomial_columns`)."""
        return _lowering.polynomial_columns(self, variables, wrt, cols)

    def __call__(self, *variables: Tensor, wrt: int | None = None, cols: slice = slice(None)) -> Tensor:
        """Values [..., k] of the polynomials ``cols`` (or their derivatives in variable number ``wrt``), evaluated
        densely (a gather of monomials and a matrix product)."""
        variables = torch.broadcast_tensors(*variables)
        flat, coef, exps = self._tables(variables[0].device, variables[0].dtype, wrt)
        v = torch.stack(variables, dim=-1)  # [..., n_vars]
        powers = torch.pow(v.unsqueeze(-1), exps).flatten(-2)  # [..., n_vars * (max_exp + 1)]
        mono = powers[..., flat].prod(-1)  # [..., n_mono]
        return mono @ coef[:, cols]


def _columns() -> tuple[list[dict[tuple[int, ...], float]], tuple[str, ...]]:
    """Every fit as a column over the variables (a, M, d_left, d_right, d_rudder)."""
    def lift(terms: dict[tuple[int, int, int], float], slot: int | None, sign: float = 1.0):
        out = {}
        for (ea, em, ed), c in terms.items():
            e = [ea, em, 0, 0, 0]
            if slot is not None:
                e[slot] = ed
            elif ed:
                raise ValueError("aero fit: a basic term depends on the deflection")
            out[tuple(e)] = out.get(tuple(e), 0.0) + sign * c
        return out

    cols, names = [], []
    for name, text in _BASIC.items():
        cols.append(lift(_parse(text), None))
        names.append(name)
    for name in COEFFS:
        col: dict[tuple[int, ...], float] = {}
        for part in (lift(_parse(_ELEVON[name]), 2, _LEFT_SIGN[name]), lift(_parse(_ELEVON[name]), 3),
                     lift(_parse(_RUDDER[name]), 4)):
            for e, c in part.items():
                col[e] = col.get(e, 0.0) + c
        cols.append(col)
        names.append(f"{name}_control")
    # Cm_dr at zero rudder: its Mach/alpha polynomial alone (for the high-Mach artefact correction).
    cols.append({e: c for e, c in lift(_parse(_RUDDER["Cm"]), 4).items() if e[4] == 0})
    names.append("Cm_rudder_at_zero")
    return cols, tuple(names)


_COLUMNS, _NAMES = _columns()
_FITS = _PolySet("fits", _COLUMNS, 5)
_INDEX = {n: i for i, n in enumerate(_NAMES)}
_CONTROL = slice(_INDEX["CL_control"], _INDEX["Cn_control"] + 1)


def evaluate_fits(a: Tensor, M: Tensor, dl: Tensor, dr_elevon: Tensor, drud: Tensor, wrt: str | None = None
                  ) -> dict[str, Tensor]:
    """Every fit at once (a, deflections in deg): the basic and damping polynomials CLa, CDa, CYb, Clb, Clr,
    Clp, Cma, Cmq, Cnb, Cnp, Cnr, the summed control increments ``<C>_control`` for C in CL..Cn, and
    ``Cm_rudder_at_zero``. ``wrt`` in {"a", "d_left", "d_right", "d_rudder"} gives derivatives per deg."""
    slot = {None: None, "a": 0, "d_left": 2, "d_right": 3, "d_rudder": 4}[wrt]
    return dict(zip(_NAMES, _FITS.columns(a, M, dl, dr_elevon, drud, wrt=slot)))


def control_increments(a: Tensor, M: Tensor, dl: Tensor, dr_elevon: Tensor, drud: Tensor,
                       wrt: str | None = None) -> dict[str, Tensor]:
    """Deflection terms of TM-102610 p. 8, summed over both elevons and the rudder (fits' units).

    Parameters
    ----------
    a : Tensor, deg;  M : Tensor, Mach;  dl, dr_elevon, drud : Tensor, deg (left, right elevon, rudder)
    wrt : None; ``"a"`` for the derivative per deg of alpha; or ``"d"`` for the derivatives per deg of
        deflection of each surface

    Returns
    -------
    dict of Tensor keyed CL, CD, CY, Cl, Cm, Cn; with ``wrt="d"`` each value has a trailing
    dimension of 3 (left elevon, right elevon, rudder).
    """
    if wrt == "d":
        return {n: torch.stack(d, dim=-1) for n, d in control_derivative_columns(a, M, dl, dr_elevon, drud).items()}
    return dict(zip(COEFFS, _FITS.columns(a, M, dl, dr_elevon, drud, wrt=0 if wrt == "a" else None, cols=_CONTROL)))


def control_derivative_columns(a: Tensor, M: Tensor, dl: Tensor, dr_elevon: Tensor, drud: Tensor
                               ) -> dict[str, tuple[Tensor, Tensor, Tensor]]:
    """``control_increments(..., wrt="d")`` as columns: per coefficient CL..Cn, the derivatives per deg of
    deflection of the left elevon, the right elevon and the rudder, each shaped like ``a``."""
    parts = [_FITS.columns(a, M, dl, dr_elevon, drud, wrt=slot, cols=_CONTROL) for slot in (2, 3, 4)]
    return dict(zip(COEFFS, zip(*parts)))


def aero_groups(a: Tensor, M: Tensor, beta: Tensor, dl: Tensor, dr_elevon: Tensor, drud: Tensor
                ) -> dict[str, Tensor]:
    """Static coefficient groups in the fits' units: ``a``, deflections in deg, ``beta`` in rad.

    Returns
    -------
    dict of Tensor with keys ``<C>_basic`` and ``<C>_control`` for C in CL, CD, CY, Cl, Cm, Cn:
    the alpha (CL, CD, Cm) or beta (CY, Cl, Cn) term, and the sum of the deflection increments; plus
    the damping derivatives ``Clp, Clr, Cmq, Cnp, Cnr`` and ``Cm_rudder_at_zero``.
    """
    f = evaluate_fits(a, M, dl, dr_elevon, drud)
    out = {"CL_basic": f["CLa"], "CD_basic": f["CDa"], "CY_basic": f["CYb"] * beta, "Cl_basic": f["Clb"] * beta,
           "Cm_basic": f["Cma"], "Cn_basic": f["Cnb"] * beta}
    for name in COEFFS:
        out[f"{name}_control"] = f[f"{name}_control"]
    for name in ("Clp", "Clr", "Cmq", "Cnp", "Cnr", "Cm_rudder_at_zero"):
        out[name] = f[name]
    return out


def aero_coefficients(alpha: Tensor, beta: Tensor, mach: Tensor, delta_left: Tensor,
                      delta_right: Tensor, delta_rudder: Tensor) -> dict[str, Tensor]:
    """Static aerodynamic coefficients of the winged-cone about the moment reference centre.

    Keshmiri et al. (AIAA 2005-6257) hypersonic fits exactly as printed: no rate damping, no offset
    removal at zero deflection, no clipping to the validity range.

    Parameters
    ----------
    alpha, beta : Tensor, any broadcastable shape, rad
        Angle of attack and sideslip.
    mach : Tensor, broadcastable to alpha
        Mach number (the hypersonic set is meant for Mach 4-24).
    delta_left, delta_right : Tensor, rad
        Left and right elevon deflections, positive trailing edge up.
    delta_rudder : Tensor, rad
        Rudder deflection, positive trailing edge left.

    Returns
    -------
    dict of Tensor
        ``CL, CD, CY, Cl, Cm, Cn`` (dimensionless; moments about the mrc, Cl and Cn on span b,
        Cm on the mean aerodynamic chord), in the broadcast shape and dtype of the inputs.

    Raises
    ------
    ArgumentError
        An argument that is no real tensor or number, shapes that do not broadcast, or NaN or inf.
    """
    names = ("alpha", "beta", "mach", "delta_left", "delta_right", "delta_rudder")
    values = [_checks.real_tensor(n, v, "a real tensor or number") for n, v in
              zip(names, (alpha, beta, mach, delta_left, delta_right, delta_rudder))]
    try:
        torch.broadcast_shapes(*(v.shape for v in values))
    except RuntimeError:
        raise ArgumentError(", ".join(names), f"shapes {[tuple(v.shape) for v in values]}",
                            "shapes that broadcast together") from None
    for n, v in zip(names, values):
        _checks.finite(n, v)
    tensors = torch.broadcast_tensors(*values)
    dtype = functools.reduce(torch.promote_types, (t.dtype for t in tensors))
    if not dtype.is_floating_point:
        dtype = torch.get_default_dtype()
    al, be, ma, dl, dr, du = (t.to(dtype) for t in tensors)
    g = aero_groups(al * RAD2DEG, ma, be, dl * RAD2DEG, dr * RAD2DEG, du * RAD2DEG)
    return {name: g[f"{name}_basic"] + g[f"{name}_control"] for name in COEFFS}
