"""Trim: the Mach 15 / 33.5 km point of the test vectors, turning flight, presets and failures."""

from __future__ import annotations

import math

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.vehicle.trim import turn_body_rates


def test_level_trim_matches_test_vectors() -> None:
    # docs/sources/test_vectors.md (fits as printed, flat Earth): alpha 1.1540 deg, de -9.4862 deg, phi 0.25447.
    t = H.trim(H.WingedCone(aero_corrections=False), mach=15.0, altitude=33_528.0)
    assert math.degrees(t.alpha.item()) == pytest.approx(1.1540, abs=1e-4)
    assert math.degrees(t.delta_e.item()) == pytest.approx(-9.4862, abs=1e-4)
    assert t.throttle.item() == pytest.approx(0.25447, abs=1e-5)
    assert t.x[0, 3].item() == pytest.approx(4584.457, abs=1e-3)
    assert t.max_residual() < 1e-8
    assert abs(t.delta_a.item()) < 1e-12 and abs(t.delta_r.item()) < 1e-12


def test_default_plant_trim_within_reported_range(trim_default) -> None:
    # winged_cone_data.md s. 8: alpha 0.81-1.15 deg and delta -6.7 to -9.4 deg for the light vehicle
    # (round- to flat-Earth); docs/plant.md#trim: alpha ~ 1.15 deg, de ~ -9.5 deg, phi ~ 0.25.
    assert 0.81 <= math.degrees(trim_default.alpha.item()) <= 1.16
    assert -9.5 <= math.degrees(trim_default.delta_e.item()) <= -6.7
    assert set(trim_default.residuals) == {"V_dot", "gamma_dot", "chi_dot", "alpha_dot", "beta_dot", "mu_dot",
                                           "p_dot", "q_dot", "r_dot"}
    for name, r in trim_default.residuals.items():
        assert r.abs().max().item() < 1e-8, name


def test_trimmed_state_is_steady(trim_default) -> None:
    plant = H.WingedCone()
    x = trim_default.x
    for _ in range(50):
        x = plant.step(x, trim_default.u, 0.002)
    assert abs(x[0, 6].item() - trim_default.alpha.item()) < 1e-9
    assert abs(x[0, 3].item() - trim_default.x[0, 3].item()) < 1e-8


def test_trim_delta_e_against_alpha() -> None:
    """test_vectors.md: de = -15.9 deg at alpha = 2 deg: trimming a steady pull-up that needs alpha = 2 deg."""
    plant = H.WingedCone(aero_corrections=False)
    lo = H.trim(plant)
    # A climb needs the same lift; so instead compare the elevon-to-alpha slope with a heavier vehicle,
    # for which level flight needs alpha near 2 deg: de must lie between -15.9 at 2 deg and -22.7 at 3 deg.
    heavy = H.WingedCone(plant.vehicle.replace(mass=63_500.0 * 1.78, name="light_heavier"), aero_corrections=False)
    t = H.trim(heavy)
    a = math.degrees(t.alpha.item())
    assert 1.9 < a < 2.2
    de = math.degrees(t.delta_e.item())
    # Linear interpolation of the test-vector trim line through (1.154, -9.486) and (2, -15.9).
    slope = (-15.9 + 9.486) / (2.0 - 1.154)
    assert de == pytest.approx(-9.486 + slope * (a - math.degrees(lo.alpha.item())), abs=0.3)


def test_turning_trim_is_coordinated_and_steady() -> None:
    bank = math.radians(20.0)
    plant = H.WingedCone()
    t = H.trim(plant, bank=bank)
    assert t.max_residual() < 1e-8
    V = t.x[0, 3].item()
    # Level coordinated turn: turn rate ~ g tan(mu) / V; docs/plant.md#manoeuvre-limits: ~0.045 deg/s at 20 deg of bank.
    assert math.degrees(t.turn_rate.item()) == pytest.approx(math.degrees(9.80665 * math.tan(bank) / V), rel=0.02)
    assert math.degrees(t.turn_rate.item()) == pytest.approx(0.045, abs=0.002)
    rates = turn_body_rates(t.alpha, torch.zeros(1, dtype=torch.float64), torch.zeros(1, dtype=torch.float64),
                            torch.tensor([bank], dtype=torch.float64), t.turn_rate)
    torch.testing.assert_close(t.x[:, 9:12], rates)
    x = t.x
    for _ in range(100):
        x = plant.step(x, t.u, 0.002)
    assert abs(x[0, 8].item() - bank) < 1e-8 and abs(x[0, 4].item()) < 1e-9
    assert x[0, 5].item() == pytest.approx(0.2 * t.turn_rate.item(), rel=1e-6)


def test_takeoff_preset_matches_reported_trim() -> None:
    # winged_cone_data.md s. 8, flat Earth, 136,078 kg, x_cg 2.85 m: alpha = 2.57 deg, delta = -12.5 deg.
    t = H.trim(H.WingedCone("takeoff"))
    assert math.degrees(t.alpha.item()) == pytest.approx(2.57, abs=0.01)
    assert math.degrees(t.delta_e.item()) == pytest.approx(-12.5, abs=0.05)
    assert t.max_residual() < 1e-8


def test_batched_trim_with_uncertainty() -> None:
    plant = H.WingedCone(batch_size=8, uncertainty={"aero": 0.1, "mass": 0.05}, seed=2)
    t = H.trim(plant)
    assert t.alpha.shape == (8,) and t.max_residual() < 1e-8
    assert float(t.alpha.std()) > 0
    single = H.trim(plant.select([5]))
    assert single.alpha.item() == pytest.approx(t.alpha[5].item(), rel=1e-10)


def test_trim_outside_validity_raises() -> None:
    # 2.8 times the mass needs alpha ~ 3 deg and about 23 deg of elevon: beyond the +-20 deg of the fits.
    plant = H.WingedCone(H.VehicleParams(name="x", mass=2.8 * 63_500.0, ixx=637_234.0, iyy=6_101_181.0,
                                         izz=6_101_181.0, x_cg=4.467))
    with pytest.raises(H.TrimError, match="delta_left"):
        H.trim(plant)


def test_trim_that_cannot_converge_raises() -> None:
    with pytest.raises(H.TrimError, match="did not converge"):
        H.trim(H.WingedCone(), mach=15.0, altitude=80_000.0, max_iter=10)


@pytest.mark.parametrize("kwargs, key", [({"bank": 2.0}, "trim.bank"), ({"mach": -1.0}, "trim.mach"),
                                         ({"gamma": float("nan")}, "trim.gamma")])
def test_trim_bad_input(kwargs: dict, key: str) -> None:
    with pytest.raises(H.ConfigError, match=key):
        H.trim(**kwargs)
