"""Faults: surface effectiveness, bias, stuck surfaces, sensor errors and moment gusts, per environment."""

from __future__ import annotations

import math
import warnings

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.experiment.config import ExperimentConfig
from hsuav_torch.sim.faults import FaultSpec, Faults
from hsuav_torch.sim.plant import ActuatedPlant


def _faults(**kw) -> Faults:
    return Faults(FaultSpec(**kw), 3, torch.float64, torch.device("cpu"), seed=0)


def test_loss_of_effectiveness_and_bias_change_what_the_airframe_feels(trim_default) -> None:
    f = _faults(onset_time=0.0, effectiveness={"left": 0.5}, bias_deg={"rudder": 2.0}, envs=[1])
    inputs = f.inputs(0.0, torch.zeros(3, 3, dtype=torch.float64))
    vehicle = H.WingedCone(batch_size=3)
    plant, clean = ActuatedPlant(vehicle, faults=f), ActuatedPlant(vehicle)
    u = trim_default.u.repeat(3, 1)
    s = plant.initial_state(trim_default.x.repeat(3, 1), u)
    ds, ds0 = (_flat(p.derivatives(s, H.named(H.ControlInput, u), inputs)) for p in (plant, clean))
    torch.testing.assert_close(ds[[0, 2]], ds0[[0, 2]], rtol=0, atol=0)  # other environments untouched
    dl, dr = (u[1, 0] + u[1, 1]).item(), (u[1, 0] - u[1, 1]).item()
    u_eff = torch.tensor([[0.5 * (0.5 * dl + dr), 0.5 * (0.5 * dl - dr), u[1, 2].item() + math.radians(2.0),
                           u[1, 3].item()]], dtype=torch.float64)
    torch.testing.assert_close(ds[1, :12], vehicle.select([1]).derivatives(H.stacked(s.vehicle)[1:2], u_eff)[0])


def _flat(s) -> torch.Tensor:
    """A PlantState (or its derivative) as one tensor [B, 17]."""
    return torch.cat((H.stacked(s.vehicle), H.stacked(s.actuators)), -1)


def test_stuck_surface_stops_at_onset() -> None:
    cfg = ExperimentConfig()
    cfg.sim.duration, cfg.sim.log_dt = 3.0, 0.02
    cfg.faults.onset_time, cfg.faults.stuck_surface, cfg.faults.stuck_at_deg = 1.0, "rudder", 1.0
    r = H.simulate(cfg)
    dr = r.signal("u", "delta_r")[:, 0]
    after = r.time > 1.05
    torch.testing.assert_close(dr[after], torch.full_like(dr[after], math.radians(1.0)))
    assert r.metrics["diverged"].item() == 0 or r.info["divergences"][0]["time_s"] > 1.0


def test_sensor_errors_are_seeded_and_biased() -> None:
    a, b = _faults(sensor_noise={"q": 0.1}, sensor_bias={"alpha": 0.5}), _faults(sensor_noise={"q": 0.1},
                                                                                 sensor_bias={"alpha": 0.5})
    x = torch.zeros(3, 12, dtype=torch.float64)
    ma, mb = a.measure(x), b.measure(x)
    assert torch.equal(ma, mb)
    torch.testing.assert_close(ma[:, 6], torch.full((3,), math.radians(0.5), dtype=torch.float64))
    assert ma[:, 10].abs().max() > 0 and torch.all(ma[:, [0, 3, 9]] == 0)
    assert torch.equal(a.measure(x), ma)  # the noise is a draw of (seed, environment, time, channel)
    n = torch.stack([_measure_at(a, x, k * 0.002)[:, 10] for k in range(2000)])
    assert n.std().item() == pytest.approx(math.radians(0.1), rel=0.05)
    assert abs(torch.corrcoef(n.T)[0, 1]) < 0.1  # independent across environments


def _measure_at(f: Faults, x: torch.Tensor, t: float) -> torch.Tensor:
    return f.measure(x, f.inputs(t, torch.zeros(x.shape[0], 3, dtype=x.dtype)).time)


def test_sensor_noise_of_an_environment_does_not_depend_on_the_batch() -> None:
    """Environment 2's noise at t is the same in a batch of 3 as alone (env_ids=[2]), and differs from environment 0's."""
    x3, x1 = torch.zeros(3, 12, dtype=torch.float64), torch.zeros(1, 12, dtype=torch.float64)
    batch = Faults(FaultSpec(sensor_noise={"q": 0.1, "alpha": 0.05}), 3, torch.float64, torch.device("cpu"), seed=4)
    alone = Faults(FaultSpec(sensor_noise={"q": 0.1, "alpha": 0.05}), 1, torch.float64, torch.device("cpu"), seed=4,
                   env_ids=[2])
    for t in (0.0, 0.002, 1.5):
        full, one = _measure_at(batch, x3, t), _measure_at(alone, x1, t)
        assert torch.equal(full[2], one[0]) and not torch.equal(full[0], full[2])


def test_gust_pulse_shape() -> None:
    f = _faults(moment_amplitude=[0.0, 1000.0, 0.0], moment_start=1.0, moment_length=2.0)
    assert f.disturbance(0.5)[0, 1].item() == 0.0
    assert f.disturbance(2.0)[0, 1].item() == pytest.approx(1000.0)
    assert f.disturbance(3.5)[0, 1].item() == 0.0
    assert _faults().disturbance(2.0) is None


def test_faults_affect_only_their_environments() -> None:
    cfg = ExperimentConfig()
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt = 2.0, 3, 0.0
    clean = H.simulate(cfg)
    cfg.faults.envs, cfg.faults.onset_time, cfg.faults.bias_deg = [2], 0.5, {"left": 2.0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        faulty = H.simulate(cfg)
    for name in ("alpha_rms_deg", "mu_rms_deg", "effort_rms_deg"):
        torch.testing.assert_close(faulty.metrics[name][:2], clean.metrics[name][:2], rtol=0, atol=0)
        assert faulty.metrics[name][2] != clean.metrics[name][2]


@pytest.mark.parametrize("key, value, expected", [("stuck_surface", "aileron", "surface"),
                                                  ("effectiveness", {"left": 1.5}, "[0.0, 1.0]"),
                                                  ("sensor_noise", {"theta": 0.1}, "state name"),
                                                  ("envs", [7], "environment index"),
                                                  ("moment_shape", "step", "'gust' or 'sine'")])
def test_bad_fault_config(key: str, value, expected: str) -> None:
    cfg = ExperimentConfig()
    setattr(cfg.faults, key, value)
    with pytest.raises(H.ConfigError, match=f"faults.{key}") as err:
        H.simulate(cfg)
    assert expected in str(err.value)
