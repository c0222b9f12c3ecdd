"""The wind-axis plant against the independent body-axis formulation of tests/reference_body_axis.py."""

from __future__ import annotations

import math

import torch

import hsuav_torch as H
from hsuav_torch.integrators import rk4_step

from reference_body_axis import body_derivatives, body_to_wind, wind_to_body
from test_dynamics import _random_states


def test_wind_to_body_matches_test_vector(tv_state) -> None:
    x, _ = tv_state
    want = [0.0, 0.0, -3.3528e04, 4.5809667468e03, 8.0009811815e01, 1.5997088381e02, 9.6391766124e-01,
            7.7307013101e-02, 4.8497697507e-02, 2.5006867340e-01, 0.1, 0.05, -0.05]
    torch.testing.assert_close(wind_to_body(x)[0], torch.tensor(want, dtype=torch.float64), rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(body_to_wind(wind_to_body(x)), x, rtol=1e-12, atol=1e-12)


def test_body_derivatives_match_test_vector(tv_state) -> None:
    x, u = tv_state
    want = [3.9696517812e03, 2.2918795245e03, -8.0009811815e01, -1.0964491322e01, 2.4323110086e02,
            2.1558560359e02, 1.1739237422e-03, 4.0731723789e-02, 3.8534050528e-02, -2.4590151079e-02,
            -8.9817718875e-01, 3.9044824037e-01, -3.4346593333e-01]
    got = body_derivatives(H.WingedCone(aero_corrections=False), wind_to_body(x), u)[0]
    torch.testing.assert_close(got, torch.tensor(want, dtype=torch.float64), rtol=1e-8, atol=1e-10)


def test_derivatives_agree_at_random_states() -> None:
    plant = H.WingedCone(batch_size=64, uncertainty={"aero": 0.2, "mass": 0.1, "inertia": 0.1}, seed=5)
    x, u = _random_states(64, 11)
    xb = wind_to_body(x)
    _, mapped = torch.func.jvp(body_to_wind, (xb,), (body_derivatives(plant, xb, u),))
    direct = plant.derivatives(x, u)
    scale = direct.abs().amax(dim=0, keepdim=True).clamp(min=1e-300)
    assert float(((mapped - direct) / scale).abs().max()) < 1e-11


def test_trajectories_agree_before_departure(trim_default) -> None:
    """1 s from random near-trim states (the open-loop vehicle departs in pitch within 1-2 s)."""
    B = 16
    plant = H.WingedCone(batch_size=B, uncertainty={"aero": 0.1}, seed=6)
    g = torch.Generator().manual_seed(12)
    x = trim_default.x.repeat(B, 1)
    x[:, 4:9] += math.radians(0.5) * (torch.rand(B, 5, generator=g, dtype=torch.float64) - 0.5)
    x[:, 9:12] += 0.02 * (torch.rand(B, 3, generator=g, dtype=torch.float64) - 0.5)
    u = trim_default.u.repeat(B, 1)
    u[:, 1:3] += math.radians(1.0) * (torch.rand(B, 2, generator=g, dtype=torch.float64) - 0.5)
    xb = wind_to_body(x)
    for _ in range(500):  # 1 s at 2 ms
        x = rk4_step(plant.derivatives, x, u, 0.002)
        xb = rk4_step(lambda s, v: body_derivatives(plant, s, v), xb, u, 0.002)
    from_body = body_to_wind(xb)
    from_body[:, 5] = from_body[:, 5] + 2 * math.pi * torch.round((x[:, 5] - from_body[:, 5]) / (2 * math.pi))
    torch.testing.assert_close(from_body[:, 4:], x[:, 4:], rtol=0.0, atol=1e-8)  # angles (rad) and rates
    torch.testing.assert_close(from_body[:, :4], x[:, :4], rtol=1e-10, atol=1e-5)  # h, position (m), V
