"""The wind-axis plant: test vectors, physics invariants, batching, precision, uncertainty, validity flags."""

from __future__ import annotations

import math
import warnings

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.integrators import rk4_step
from hsuav_torch.vehicle.uncertainty import AERO_GROUPS, UNCERTAIN_NAMES


def test_forces_and_derivatives_match_test_vectors(tv_state) -> None:
    x, u = tv_state
    plant = H.WingedCone(aero_corrections=False)
    fm = plant.forces_moments(x, u)
    want = [951969.8006165065, 226817.8548120884, -219196.4754182265, 289436.9915123948, -572349.0426986861,
            2409515.120613617, -2068228.091592329]
    got = [fm[k].item() for k in ("L", "D", "C", "T", "l", "m", "n")]
    # The state is printed to 10 digits, so agreement is ~1e-9 relative.
    assert got == pytest.approx(want, rel=2e-9)
    dx = plant.derivatives(x, u)[0].tolist()
    want_dx = [8.0009811815e01, 3.9696517812e03, 2.2918795245e03, 8.1150805453e-01, 1.2495738872e-03,
               -1.8475401663e-04, 4.7087320164e-02, 5.3060585316e-02, 9.8226761299e-02, -8.9817718875e-01,
               3.9044824037e-01, -3.4346593333e-01]
    assert dx == pytest.approx(want_dx, rel=1e-8)


def test_damped_coefficients_match_test_vectors(tv_state) -> None:
    x, u = tv_state
    x = x.clone()
    x[0, 6], x[0, 7] = math.radians(2.0), math.radians(1.0)
    plant = H.WingedCone(aero_corrections=False)
    c = plant.coefficients(x, u, torch.tensor([15.0], dtype=torch.float64))
    assert c["Cl"].item() == pytest.approx(-8.356180754886e-04, rel=1e-9)
    assert c["Cm"].item() == pytest.approx(-2.053867011237e-03, rel=1e-9)
    assert c["Cn"].item() == pytest.approx(-1.590031122885e-03, rel=1e-9)


def test_corrections_off_is_exactly_the_printed_fits(tv_state) -> None:
    x, u = tv_state
    x = x.clone()
    x[0, 9:] = 0.0  # no rate damping: the static coefficients of aero_coefficients
    plant = H.WingedCone(aero_corrections=False)
    mach = x[:, 3] / H.atmosphere(x[:, 0])["speed_of_sound"]
    c = plant.coefficients(x, u, mach)
    dl, dr = u[:, 0] + u[:, 1], u[:, 0] - u[:, 1]
    ref = H.aero_coefficients(x[:, 6], x[:, 7], mach, dl, dr, u[:, 2])
    for k in ref:
        assert torch.equal(c[k], ref[k]), k


def test_corrections_clip_and_remove_high_mach_rudder_artefact() -> None:
    on, off = H.WingedCone(), H.WingedCone(aero_corrections=False)
    x = torch.zeros(2, 12, dtype=torch.float64)
    x[:, 0], x[:, 3] = 33_528.0, 4584.0
    x[1, 6] = math.radians(15.0)  # beyond the fits' 12 deg
    u = torch.zeros(2, 4, dtype=torch.float64)
    mach = torch.tensor([20.0, 10.0], dtype=torch.float64)
    c_on, c_off = on.coefficients(x, u, mach), off.coefficients(x, u, mach)
    # Mach 20, nothing deflected: the printed Cm_dr Mach polynomial adds +9.6e-3 (winged_cone_data.md s. 3.2).
    assert c_off["Cm"][0].item() - c_on["Cm"][0].item() == pytest.approx(9.600e-3, rel=1e-3)
    x12 = x.clone()
    x12[1, 6] = math.radians(12.0)
    assert c_on["CL"][1].item() == pytest.approx(on.coefficients(x12, u, mach)["CL"][1].item(), rel=1e-14)
    assert c_off["CL"][1].item() != pytest.approx(c_on["CL"][1].item(), rel=1e-6)


def _zeroed(plant: H.WingedCone, names: tuple[str, ...]) -> H.WingedCone:
    for n in names:
        plant.multipliers[n] = torch.zeros_like(plant.multipliers[n])
    return plant


def _random_states(B: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    r = lambda lo, hi: lo + (hi - lo) * torch.rand(B, generator=g, dtype=torch.float64)  # noqa: E731
    d = math.radians
    x = torch.stack((r(25e3, 40e3), r(-1e3, 1e3), r(-1e3, 1e3), r(3000, 5500), r(d(-5), d(5)), r(-3, 3),
                     r(d(-1), d(8)), r(d(-3), d(3)), r(d(-30), d(30)), r(-0.3, 0.3), r(-0.3, 0.3), r(-0.3, 0.3)), -1)
    u = torch.stack((r(d(-15), d(5)), r(d(-5), d(5)), r(d(-10), d(10)), r(0.0, 1.4)), -1)
    return x, u


def test_ballistic_energy_is_conserved() -> None:
    plant = _zeroed(H.WingedCone(batch_size=5), AERO_GROUPS + ("thrust",))
    x, u = _random_states(5, 0)
    e0 = 0.5 * x[:, 3] ** 2 + plant.gravity * x[:, 0]
    for _ in range(500):  # 20 s
        x = rk4_step(plant.derivatives, x, u, 0.04)
    e1 = 0.5 * x[:, 3] ** 2 + plant.gravity * x[:, 0]
    torch.testing.assert_close(e1, e0, rtol=1e-11, atol=0.0)


def test_torque_free_energy_and_angular_momentum() -> None:
    plant = _zeroed(H.WingedCone(batch_size=5), tuple(g for g in AERO_GROUPS if g[:2] in ("Cl", "Cm", "Cn")))
    plant.x_cg = torch.zeros_like(plant.x_cg)
    x, u = _random_states(5, 1)
    inertia = torch.stack((plant.ixx, plant.iyy, plant.izz), -1)

    def invariants(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        w = x[:, 9:12]
        return 0.5 * (inertia * w * w).sum(-1), (inertia * w).norm(dim=-1)

    t0, h0 = invariants(x)
    for _ in range(500):  # 5 s
        x = rk4_step(plant.derivatives, x, u, 0.01)
    t1, h1 = invariants(x)
    torch.testing.assert_close(t1, t0, rtol=1e-10, atol=0.0)
    torch.testing.assert_close(h1, h0, rtol=1e-10, atol=0.0)
    assert (x[:, 9:12] - _random_states(5, 1)[0][:, 9:12]).abs().max() > 1e-3  # the rates did evolve


def test_batched_equals_single() -> None:
    B = 6
    plant = H.WingedCone(batch_size=B, uncertainty={"aero": 0.2, "mass": 0.1, "inertia": 0.1}, seed=3)
    x0, u = _random_states(B, 2)
    x = x0.clone()
    for _ in range(100):
        x = plant.step(x, u, 0.002, warn=False)
    for i in range(B):
        single = plant.select([i])
        xi = x0[i:i + 1].clone()
        for _ in range(100):
            xi = single.step(xi, u[i:i + 1], 0.002, warn=False)
        torch.testing.assert_close(xi, x[i:i + 1], rtol=1e-13, atol=1e-12)


def test_float32_agrees_with_float64(trim_default) -> None:
    p64 = H.WingedCone(batch_size=3, uncertainty={"aero": 0.1}, seed=4)
    p32 = H.WingedCone(batch_size=3, uncertainty={"aero": 0.1}, seed=4, dtype=torch.float32)
    x = trim_default.x.repeat(3, 1)
    x[:, 7] = torch.tensor([0.0, 0.002, -0.002], dtype=torch.float64)
    u = trim_default.u.repeat(3, 1)
    x32, x64 = x.float(), x.clone()
    for _ in range(250):  # 0.5 s, before the open-loop departure
        x64 = p64.step(x64, u, 0.002, warn=False)
        x32 = p32.step(x32, u.float(), 0.002, warn=False)
    assert x32.dtype == torch.float32
    torch.testing.assert_close(x32[:, 4:].double(), x64[:, 4:], rtol=0.0, atol=2e-5)  # angles, rates
    torch.testing.assert_close(x32[:, :4].double(), x64[:, :4], rtol=2e-6, atol=0.05)  # h, position, V


def test_uncertainty_is_seeded_and_independent_per_name() -> None:
    a = H.WingedCone(batch_size=64, uncertainty={"aero": 0.2, "mass": 0.1}, seed=7)
    b = H.WingedCone(batch_size=64, uncertainty={"aero": 0.2, "mass": 0.1}, seed=7)
    c = H.WingedCone(batch_size=64, uncertainty={"aero": 0.2, "mass": 0.05}, seed=7)
    for n in UNCERTAIN_NAMES:
        assert torch.equal(a.multipliers[n], b.multipliers[n])
    assert torch.equal(a.multipliers["CL_basic"], c.multipliers["CL_basic"])
    k = a.multipliers["CL_basic"]
    assert float(k.min()) >= 0.8 and float(k.max()) <= 1.2 and float(k.std()) > 0.05
    assert torch.equal(a.multipliers["ixx"], torch.ones(64, dtype=torch.float64))
    assert a.mass.std() > 0 and torch.allclose(a.mass, 63_500.0 * a.multipliers["mass"])


def test_uncertainty_spec_errors_name_the_key() -> None:
    with pytest.raises(H.ConfigError, match="uncertainty.ranges.CL_bogus"):
        H.WingedCone(uncertainty={"CL_bogus": 0.1})
    with pytest.raises(H.ConfigError, match="uncertainty.ranges.aero"):
        H.WingedCone(uncertainty={"aero": 1.5})
    with pytest.raises(H.ConfigError, match="sim.batch_size"):
        H.WingedCone(batch_size=0)
    with pytest.raises(H.ConfigError, match="vehicle.preset"):
        H.WingedCone("heavy")


def test_validity_exit_warns_once_and_counts_per_environment(trim_default) -> None:
    plant = H.WingedCone(batch_size=3)
    x = trim_default.x.repeat(3, 1)
    u = trim_default.u.repeat(3, 1)
    u[1, 0] = math.radians(-25.0)  # environment 1 beyond the +-20 deg database
    x[2, 6] = math.radians(13.0)  # environment 2 beyond alpha = 12 deg
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        for _ in range(3):
            plant.step(x, u, 0.001)
    assert len([w for w in rec if "validity range" in str(w.message)]) == 1
    assert plant.validity_exits.tolist() == [0, 3, 3]


def test_open_loop_departs_in_pitch(trim_default) -> None:
    """The default vehicle is statically unstable in pitch (c.g. 4.47 m aft of the mrc): alpha diverges."""
    plant = H.WingedCone()
    x = trim_default.x.clone()
    x[0, 6] += math.radians(0.01)
    for _ in range(1000):
        x = plant.step(x, trim_default.u, 0.002, warn=False)
    assert abs(math.degrees(x[0, 6].item() - trim_default.alpha.item())) > 0.5
