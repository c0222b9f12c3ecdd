"""Controller building blocks: b1 and its inverse, b2 and the lift slope against autodiff, filters."""

from __future__ import annotations

import math

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.columns import stack_rows
from hsuav_torch.control.dsc import b1_inverse_rows, b1_rows, throttle_for_thrust_coefficient
from hsuav_torch.control.filters import FirstOrderFilter, SecondOrderPrefilter
from hsuav_torch.vehicle.propulsion import thrust_coefficient

from test_dynamics import _random_states


def test_b1_is_the_kinematic_part_of_the_attitude_equations() -> None:
    plant = H.WingedCone(batch_size=16)
    x, u = _random_states(16, 3)
    dx = plant.derivatives(x, u)
    x0 = x.clone()
    x0[:, 9:12] = 0.0
    f2 = plant.derivatives(x0, u)[:, 6:9]  # x2_dot with zero rates (damping is moment, not x2)
    b1 = stack_rows(b1_rows(x[:, 6], x[:, 7]))
    torch.testing.assert_close(dx[:, 6:9], f2 + (b1 @ x[:, 9:12].unsqueeze(-1)).squeeze(-1), rtol=1e-12, atol=1e-14)
    eye = torch.eye(3, dtype=torch.float64).expand(16, 3, 3)
    torch.testing.assert_close(stack_rows(b1_inverse_rows(x[:, 6], x[:, 7])) @ b1, eye, rtol=0, atol=1e-14)
    torch.testing.assert_close(torch.linalg.det(b1), -1.0 / torch.cos(x[:, 7]))


@pytest.mark.parametrize("corrections", [True, False])
def test_control_effectiveness_matches_forward_autodiff(corrections: bool) -> None:
    plant = H.WingedCone(batch_size=12, uncertainty={"aero": 0.2, "x_cg": 0.1}, seed=1, aero_corrections=corrections)
    x, u = _random_states(12, 4)
    b2 = plant.control_effectiveness(x, u)

    def rates_dot(surfaces: torch.Tensor) -> torch.Tensor:
        return plant.derivatives(x, torch.cat((surfaces, u[:, 3:]), -1))[:, 9:12]

    cols = [torch.func.jvp(rates_dot, (u[:, :3],), (torch.eye(3, dtype=torch.float64)[j].expand(12, 3),))[1]
            for j in range(3)]
    torch.testing.assert_close(b2, torch.stack(cols, -1), rtol=1e-10, atol=1e-12)


def test_pitch_effectiveness_includes_cg_transfer() -> None:
    """docs/plant.md#control-effectiveness: at Mach 15 the x_cg transfer cuts elevon pitch power by about 25 %."""
    t = H.trim(H.WingedCone())
    with_cg = H.WingedCone().control_effectiveness(t.x, t.u)[0, 1, 0].item()
    plant0 = H.WingedCone()
    plant0.x_cg = torch.zeros_like(plant0.x_cg)
    no_cg = plant0.control_effectiveness(t.x, t.u)[0, 1, 0].item()
    assert with_cg > 0 and 0.65 < with_cg / no_cg < 0.85


def test_lift_slope_matches_autograd() -> None:
    plant = H.WingedCone(batch_size=8, uncertainty={"aero": 0.2}, seed=2)
    x, u = _random_states(8, 5)
    alpha = x[:, 6].clone().requires_grad_(True)
    mach = x[:, 3] / H.atmosphere(x[:, 0])["speed_of_sound"]
    cl, dcl = plant.lift_coefficient(alpha, mach, u)
    (grad,) = torch.autograd.grad(cl.sum(), alpha)
    torch.testing.assert_close(dcl, grad, rtol=1e-12, atol=1e-15)
    xx = x.clone()
    torch.testing.assert_close(cl.detach(), plant.coefficients(xx, u, mach)["CL"], rtol=1e-14, atol=0)


def test_throttle_inverse() -> None:
    phi = torch.linspace(0.0, 1.5, 31, dtype=torch.float64)
    torch.testing.assert_close(throttle_for_thrust_coefficient(thrust_coefficient(phi)), phi)


def test_first_order_filter_is_exact() -> None:
    f = FirstOrderFilter(0.05, 0.002)
    u = torch.ones(1, 1, dtype=torch.float64)
    x = torch.zeros(1, 1, dtype=torch.float64)
    assert f.rate(x, x).item() == 0.0
    for _ in range(25):
        x = f.step(x, u)
    assert x.item() == pytest.approx(1 - math.exp(-0.05 / 0.05), rel=1e-12)
    assert f.rate(x, u).item() == pytest.approx(math.exp(-1.0) / 0.05, rel=1e-12)
    cols = f.step((torch.zeros(2, dtype=torch.float64),) * 2, (torch.ones(2, dtype=torch.float64),) * 2)
    assert isinstance(cols, tuple) and cols[0][0].item() == pytest.approx(-math.expm1(-0.04), rel=1e-14)


def test_prefilter_critically_damped_step() -> None:
    w = 2.0
    p = SecondOrderPrefilter(w, 1.0, 0.002)
    x = v = torch.zeros(1, 2, dtype=torch.float64)
    c = torch.tensor([[1.0, -2.0]], dtype=torch.float64)
    for _ in range(500):  # 1 s
        x, v = p.step(x, v, c)
    t = 1.0
    step = 1 - (1 + w * t) * math.exp(-w * t)
    rate = w * w * t * math.exp(-w * t)
    torch.testing.assert_close(x, c * step, rtol=1e-12, atol=0)
    torch.testing.assert_close(v, c * rate, rtol=1e-12, atol=0)
