"""Structured uncertainty: every term adds exactly its documented form, draws are per environment, bad specs fail.

The expected increments are computed here from the formulas of STRUCTURED_ERRORS' docstrings and the fits
(hsuav_torch.vehicle.aero), not from the plant's code path.
"""

from __future__ import annotations

import math

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.vehicle import aero
from hsuav_torch.vehicle.dynamics import WingedCone
from hsuav_torch.vehicle.uncertainty import (ALPHA_REF_DEG, BUMP_ALPHA_DEG, BUMP_WIDTH_DEG, LOSS_ALPHA_DEG,
                                             LOSS_WIDTH_DEG, STRUCTURED_ERRORS, UncertaintySpec, sample_errors)

D = math.radians
ALPHAS_DEG = [0.5, 1.5, 2.5, 3.0, 3.4, 4.5]


def _state(alpha_deg: list[float], beta: float = 0.0, p: float = 0.0, q: float = 0.0, r: float = 0.0) -> torch.Tensor:
    n = len(alpha_deg)
    x = torch.zeros(n, 12, dtype=torch.float64)
    x[:, 0], x[:, 3] = 33_528.0, 4_500.0
    x[:, 6] = torch.tensor([D(a) for a in alpha_deg], dtype=torch.float64)
    x[:, 7], x[:, 9], x[:, 10], x[:, 11] = beta, p, q, r
    return x


def _coefficients(plant: WingedCone, x: torch.Tensor, u: torch.Tensor) -> dict[str, torch.Tensor]:
    return plant.forces_moments(x, u)


def _pair(name: str, amplitude: float, n: int) -> tuple[WingedCone, WingedCone]:
    """(a plant whose every environment has structured error ``name`` = ``amplitude``, the nominal plant)."""
    spec = UncertaintySpec(overrides={i: {name: amplitude} for i in range(n)})
    return WingedCone("takeoff", n, spec), WingedCone("takeoff", n)


@pytest.mark.parametrize("name, coeff, form", [
    ("dCm_alpha", "Cm", lambda a, b, pb, qc, rb: a - D(ALPHA_REF_DEG)),
    ("dCm_alpha2", "Cm", lambda a, b, pb, qc, rb: (a - D(ALPHA_REF_DEG)) ** 2),
    ("dCm_bump", "Cm", lambda a, b, pb, qc, rb: torch.exp(-((a - D(BUMP_ALPHA_DEG)) / D(BUMP_WIDTH_DEG)) ** 2)),
    ("dCm_q", "Cm", lambda a, b, pb, qc, rb: qc),
    ("dCl_beta", "Cl", lambda a, b, pb, qc, rb: b),
    ("dCn_beta", "Cn", lambda a, b, pb, qc, rb: b),
    ("dCn_r", "Cn", lambda a, b, pb, qc, rb: rb),
])
def test_additive_terms_add_their_documented_form(name: str, coeff: str, form) -> None:
    n = len(ALPHAS_DEG)
    e = 0.37
    plant, nominal = _pair(name, e, n)
    x = _state(ALPHAS_DEG, beta=D(0.7), p=0.02, q=0.03, r=-0.04)
    u = torch.tensor([[D(-10.0), D(1.0), D(2.0), 0.3]], dtype=torch.float64).expand(n, 4)
    got, ref = _coefficients(plant, x, u), _coefficients(nominal, x, u)
    V = x[:, 3]
    pb, qc, rb = x[:, 9] * 18.288 / (2 * V), x[:, 10] * 24.384 / (2 * V), x[:, 11] * 18.288 / (2 * V)
    expected = e * form(x[:, 6], x[:, 7], pb, qc, rb)
    torch.testing.assert_close(got[coeff] - ref[coeff], expected, rtol=1e-12, atol=1e-15)
    for other in ("CL", "CD", "CY", "Cl", "Cm", "Cn"):
        if other != coeff:
            torch.testing.assert_close(got[other], ref[other], rtol=0, atol=0)


def test_control_loss_scales_the_moment_control_increments_with_alpha() -> None:
    n = len(ALPHAS_DEG)
    loss = 0.3
    plant, nominal = _pair("control_loss", loss, n)
    x = _state(ALPHAS_DEG)
    u = torch.tensor([[D(-12.0), D(2.0), D(3.0), 0.3]], dtype=torch.float64).expand(n, 4)
    got, ref = _coefficients(plant, x, u), _coefficients(nominal, x, u)
    left, right, rudder = -10.0, -14.0, 3.0  # deg: de +- da
    a = x[:, 6] * 180 / math.pi
    inc = aero.control_increments(a, torch.full_like(a, ref["mach"][0].item()), torch.full_like(a, left),
                                  torch.full_like(a, right), torch.full_like(a, rudder))
    s = 0.5 * (1 + torch.tanh((x[:, 6] - D(LOSS_ALPHA_DEG)) / D(LOSS_WIDTH_DEG)))
    for c in ("Cl", "Cm", "Cn"):
        torch.testing.assert_close(got[c] - ref[c], -loss * s * inc[c], rtol=1e-9, atol=1e-15)
    for c in ("CL", "CD", "CY"):  # force increments are kept
        torch.testing.assert_close(got[c], ref[c], rtol=0, atol=0)
    assert float(s[0]) < 0.1 < 0.9 < float(s[-1])  # the loss grows from ~0 to ~all of it over the alpha range


def test_draws_are_per_environment_bounded_and_one_sided_where_documented() -> None:
    spec = UncertaintySpec(errors={k: 0.5 for k in STRUCTURED_ERRORS})
    big = sample_errors(spec, 64, seed=3)
    alone = sample_errors(spec, 1, seed=3, env_ids=[17])
    assert set(big) == set(STRUCTURED_ERRORS)
    for k, v in big.items():
        assert float(v[17]) == float(alone[k][0])  # the same vehicle in any batch
        assert float(v.abs().max()) <= 0.5
        if STRUCTURED_ERRORS[k].one_sided:
            assert float(v.min()) >= 0.0
        else:
            assert float(v.min()) < 0.0 < float(v.max())
    other = sample_errors(spec, 64, seed=4)
    assert not torch.equal(big["dCm_alpha"], other["dCm_alpha"])
    # the multipliers' draws do not move when structured errors are added to a spec
    with_errors = WingedCone("light", 8, UncertaintySpec({"aero": 0.2}, errors={"dCm_alpha": 0.02}), seed=1)
    without = WingedCone("light", 8, UncertaintySpec({"aero": 0.2}), seed=1)
    for k in without.multipliers:
        assert torch.equal(with_errors.multipliers[k], without.multipliers[k])
    assert without.errors == {}


def test_nominal_select_and_conversion_keep_what_they_should() -> None:
    p = WingedCone("takeoff", 6, UncertaintySpec(errors={"dCm_bump": 3e-4, "control_loss": 0.15}), seed=2)
    assert p.nominal().errors == {}
    sub = p.select(torch.tensor([4, 1]))
    assert torch.equal(sub.errors["dCm_bump"], p.errors["dCm_bump"][[4, 1]])
    f32 = p.converted(torch.float32)
    assert f32.errors["control_loss"].dtype == torch.float32 and p.errors["control_loss"].dtype == torch.float64
    # trim (which Newton-solves on a float64 copy) sees the errors: the bump moves the elevon trim at 3 deg
    from hsuav_torch.vehicle.trim import pitch_trim_elevon
    bumped = WingedCone("takeoff", 1, UncertaintySpec(overrides={0: {"dCm_bump": 3e-4}}))
    de = pitch_trim_elevon(bumped, torch.tensor([D(3.0)])) - pitch_trim_elevon(WingedCone("takeoff"), torch.tensor([D(3.0)]))
    assert abs(math.degrees(float(de))) > 0.3  # 3e-4 of Cm is ~0.7 deg of elevon (two elevons, 2.2e-4 / deg each)


@pytest.mark.parametrize("errors, key, expected", [
    ({"dCm_alfa": 0.1}, "uncertainty.errors.dCm_alfa", "a structured error in"),
    ({"dCm_alpha": -0.1}, "uncertainty.errors.dCm_alpha", "a finite amplitude >= 0 (1/rad)"),
    ({"dCm_alpha": math.inf}, "uncertainty.errors.dCm_alpha", "a finite amplitude"),
    ({"control_loss": 1.0}, "uncertainty.errors.control_loss", "an amplitude < 1"),
])
def test_bad_structured_errors_name_the_key(errors: dict, key: str, expected: str) -> None:
    with pytest.raises(H.ConfigError) as err:
        UncertaintySpec(errors=errors)
    assert err.value.key == key and expected in str(err.value)


def test_bad_structured_errors_fail_at_start_up_and_overrides_are_checked() -> None:
    with pytest.raises(H.ConfigError, match="uncertainty.errors.control_loss"):
        UncertaintySpec(errors={"control_loss": 0.4}, distribution="normal")  # 3 sigma would exceed 1
    with pytest.raises(H.ConfigError, match=r"uncertainty.overrides.2.control_loss"):
        UncertaintySpec(overrides={2: {"control_loss": 1.5}})
    with pytest.raises(H.ConfigError) as err:
        H.simulate({"uncertainty": {"errors": {"dCn_betta": 0.01}}, "sim": {"duration": 0.01}})
    assert err.value.key == "uncertainty.errors.dCn_betta"
