"""Actuators: first-order lag, position and rate saturation, elevon mixing, second-order throttle."""

from __future__ import annotations

import math

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.integrators import rk4_step
from hsuav_torch.vehicle.actuators import Actuators


def _act(**kw) -> Actuators:
    return Actuators(H.ActuatorParams(**kw), H.vehicle.get_preset("light"))


def test_first_order_lag_response() -> None:
    act = _act(tau=0.05, max_rate_deg_s=1e6)
    xa = torch.zeros(1, 5, dtype=torch.float64)
    uc = torch.tensor([[math.radians(2.0), 0.0, 0.0, 0.0]], dtype=torch.float64)
    for _ in range(50):  # 0.05 s = one time constant
        xa = rk4_step(act.derivatives, xa, uc, 0.001)
    assert act.output(xa)[0, 0].item() == pytest.approx(math.radians(2.0) * (1 - math.exp(-1.0)), rel=1e-6)


def test_rate_and_position_saturation() -> None:
    act = _act(tau=0.01, max_rate_deg_s=100.0, max_deflection_deg=20.0)
    xa = torch.zeros(1, 5, dtype=torch.float64)
    uc = torch.tensor([[math.radians(30.0), 0.0, math.radians(-30.0), 0.0]], dtype=torch.float64)
    for _ in range(100):  # 0.1 s at 100 deg/s: 10 deg, rate-limited
        xa = rk4_step(act.derivatives, xa, uc, 0.001)
    assert math.degrees(xa[0, 0].item()) == pytest.approx(10.0, rel=1e-9)
    assert math.degrees(xa[0, 2].item()) == pytest.approx(-10.0, rel=1e-9)
    for _ in range(900):
        xa = rk4_step(act.derivatives, xa, uc, 0.001)
    assert math.degrees(xa[0, 0].item()) == pytest.approx(20.0, abs=1e-6)  # position limit
    assert bool(act.saturated(uc)[0, 0]) and bool(act.saturated(uc)[0, 2])


def test_each_elevon_saturates_on_its_own() -> None:
    act = _act()
    uc = torch.tensor([[math.radians(-15.0), math.radians(10.0), 0.0, 0.3]], dtype=torch.float64)
    xa = act.state_from_output(torch.zeros(1, 4, dtype=torch.float64))
    for _ in range(500):
        xa = rk4_step(act.derivatives, xa, uc, 0.002)
    # left = de + da = -5 deg, right = de - da = -25 deg -> clipped to -20 deg
    assert math.degrees(xa[0, 0].item()) == pytest.approx(-5.0, abs=1e-6)
    assert math.degrees(xa[0, 1].item()) == pytest.approx(-20.0, abs=1e-6)
    u = act.output(xa)
    assert math.degrees(u[0, 0].item()) == pytest.approx(-12.5, abs=1e-6)
    assert math.degrees(u[0, 1].item()) == pytest.approx(7.5, abs=1e-6)


def test_throttle_second_order_step() -> None:
    act = _act()
    v = act.vehicle
    xa = torch.zeros(1, 5, dtype=torch.float64)
    uc = torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=torch.float64)
    peak, dt = 0.0, 0.001
    for _ in range(3000):
        xa = rk4_step(act.derivatives, xa, uc, dt)
        peak = max(peak, xa[0, 3].item())
    overshoot = math.exp(-math.pi * v.engine_zeta / math.sqrt(1 - v.engine_zeta ** 2))
    assert peak == pytest.approx(1.0 + overshoot, rel=1e-4)
    assert xa[0, 3].item() == pytest.approx(1.0, abs=1e-4)
    uc[0, 3] = 5.0  # beyond throttle_max: the command is clipped
    for _ in range(5000):
        xa = rk4_step(act.derivatives, xa, uc, dt)
    assert act.output(xa)[0, 3].item() == pytest.approx(v.throttle_max, abs=1e-6)


def test_bad_actuator_params_name_the_key() -> None:
    with pytest.raises(H.ConfigError, match="actuator.tau"):
        H.ActuatorParams(tau=0.0)
