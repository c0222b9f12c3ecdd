"""A batched parameter grid: every point flies the same vehicles as a separate run with its values, in one batch."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import hsuav_torch as H
from hsuav_torch import compare
from hsuav_torch.experiment.config import ExperimentConfig
from hsuav_torch.errors import ConfigError
from hsuav_torch.experiment.app import run_experiment
from hsuav_torch.experiment.simulation import as_experiment_config
from hsuav_torch.experiment.grid import parameter_grid, point_config

B = 2
# A batch of several points and a run of one point agree to round-off, not bit for bit: their tensors take other
# vector paths (AVX2, float64: 2e-16 apart in x after 0.2 s, and apart by their own size in quantities that are
# round-off themselves, e.g. an unexcited beta's RMS, 1e-18 deg). Units: the metrics' (deg, deg/s, -), rad, m, m/s.
ROUND_OFF = {"rtol": 1e-10, "atol": 1e-12}


def _cfg(grid: dict, duration: float = 0.2) -> ExperimentConfig:
    cfg = ExperimentConfig()
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt = duration, B, 0.02
    cfg.uncertainty.ranges = {"aero": 0.2, "mass": 0.1, "inertia": 0.1}
    cfg.faults.sensor_noise = {"alpha": 0.01}  # per-environment noise: the same in every point
    cfg.grid = grid
    return cfg


def test_grid_points_equal_separate_runs_with_the_same_seed() -> None:
    """Per-point metrics, trajectories and adapted weights of one batched grid run against one run per point; the
    grid is given nested (as +grid.controller.k2=... builds it) and with dotted keys."""
    cfg = _cfg({"controller": {"k2": [8.0, 14.0]}, "approximator.loop3.gamma_w": [3.0, 10.0],
                "approximator.loop2.sigma_w": [0.01]})
    batched = H.simulate(cfg)
    grid = parameter_grid(cfg)
    assert grid.size == 4 and batched.metrics["alpha_rms_deg"].shape == (4 * B,)
    assert batched.signals["W3_env0"].shape[1] == 4  # environment 0 of each point
    alone = [H.simulate(point_config(cfg, p)) for p in grid.points]
    for g, run in enumerate(alone):
        rows = slice(g * B, (g + 1) * B)
        for name, v in run.metrics.items():
            torch.testing.assert_close(batched.metrics[name][rows], v, **ROUND_OFF, equal_nan=True, msg=name)
        torch.testing.assert_close(batched.signals["x"][:, rows], run.signals["x"], **ROUND_OFF)
        torch.testing.assert_close(batched.signals["W3_env0"][:, g], run.signals["W3_env0"][:, 0], **ROUND_OFF)
    # The values matter: the points differ from each other.
    assert len({round(float(r.metrics["alpha_rms_deg"].mean()), 12) for r in alone}) == 4


def test_a_grid_over_seeds_equals_separate_runs_of_each_seed() -> None:
    """Each point's own uncertainty draws, sensor noise and MLP initial weights (V_init) come from its seed."""
    cfg = _cfg({"seed": [0, 7], "controller.k3": [10.0, 13.0]})
    batched = H.simulate(cfg)
    grid = parameter_grid(cfg)
    assert [p["seed"] for p in grid.points] == [0, 0, 7, 7] and grid.overrides(2) == ["seed=7", "controller.k3=10"]
    for g, p in enumerate(grid.points):
        run = H.simulate(point_config(cfg, p))
        rows = slice(g * B, (g + 1) * B)
        for name, v in run.metrics.items():
            torch.testing.assert_close(batched.metrics[name][rows], v, **ROUND_OFF, equal_nan=True, msg=name)
        torch.testing.assert_close(batched.signals["V3_env0"][:, g], run.signals["V3_env0"][:, 0], **ROUND_OFF)
    # seeds 0 and 7 fly different vehicles at the same k3
    assert not torch.equal(batched.metrics["alpha_rms_deg"][:B], batched.metrics["alpha_rms_deg"][2 * B:3 * B])


@pytest.mark.parametrize("grid, key, expected", [
    ({"seed": [0, 1.5]}, "grid.seed", "integers in"),
    ({"controller.k9": [1.0]}, "grid.controller.k9", "a per-environment parameter"),
    ({"controller.dt": [0.001]}, "grid.controller.dt", "a per-environment parameter"),
    ({"approximator.loop3.gamma_v": [1.0, 2.0]}, "grid.approximator.loop3.gamma_v", "approximator RBF \\(kind 'rbf'"),
    ({"controller.k2": []}, "grid.controller.k2", "a non-empty list of numbers"),
    ({"controller.k2": 11}, "grid.controller.k2", "a list of numbers"),
    ({"controller.k2": ["a"]}, "grid.controller.k2", "a non-empty list of numbers"),
    ({"controller.k2": [8, 8]}, "grid.controller.k2", "distinct values"),
    ({"controller.k2": [8, -1]}, "grid.controller.k2", "positive"),
    ({"controller.tau2": [0.02, 0.0001]}, "grid.controller.tau2", ">= sim.dt"),
])
def test_bad_grids_fail_at_start_up_with_the_key(grid: dict, key: str, expected: str) -> None:
    cfg = _cfg(grid)
    cfg.approximator.loop3.kind = "rbf"
    with pytest.raises(ConfigError, match=expected) as err:
        as_experiment_config(cfg)
    assert err.value.key == key


def test_grid_run_writes_per_point_metrics_tensorboard_and_figures(tmp_path: Path) -> None:
    """metrics.json holds one summary per point, TensorBoard one run per point with its HParams, and compare
    reports the points as it reports the jobs of a sweep."""
    cfg = _cfg({"controller.k3": [10.0, 13.0]}, duration=0.1)
    cfg.logger.histograms = 2
    run_experiment(cfg, tmp_path)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["n_envs"] == 2 * B and m["grid"]["keys"] == ["controller.k3"] and m["grid"]["batch_size"] == B
    points = m["grid"]["points"]
    assert [p["values"] for p in points] == [{"controller.k3": 10.0}, {"controller.k3": 13.0}]
    assert [p["overrides"] for p in points] == [["controller.k3=10"], ["controller.k3=13"]]
    for p in points:
        assert p["n_envs"] == B and len(p["per_env"]["alpha_rms_deg"]) == B
        assert (tmp_path / "figures" / p["label"] / "fig7_W3.png").exists()
        acc = EventAccumulator(str(tmp_path / "tensorboard" / p["label"]))
        acc.Reload()
        assert "x/alpha" in acc.Tags()["scalars"] and "hparam/alpha_rms_deg_mean" in acc.Tags()["scalars"]
    assert m["per_env"]["alpha_rms_deg"] == points[0]["per_env"]["alpha_rms_deg"] + points[1]["per_env"]["alpha_rms_deg"]
    (tmp_path / ".hydra").mkdir()  # what compare looks for in a job directory
    runs, failures = compare.collect(tmp_path)
    assert not failures and [r["overrides"] for r in runs] == [{"controller.k3": "10"}, {"controller.k3": "13"}]
    keys, groups = compare.aggregate(runs)
    assert keys == ["controller.k3"] and set(groups) == {"controller.k3=10", "controller.k3=13"}
    assert groups["controller.k3=13"]["n_envs"] == B
