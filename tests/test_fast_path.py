"""The compiled fast path flies the same trajectory as the eager path; memory does not grow with duration."""

from __future__ import annotations

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.config import ExperimentConfig


def _cfg(compile_: bool, duration: float = 0.2, log_dt: float = 0.01) -> ExperimentConfig:
    cfg = ExperimentConfig()
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt, cfg.sim.compile = duration, 4, log_dt, compile_
    cfg.uncertainty.ranges = {"aero": 0.2, "mass": 0.1, "inertia": 0.1}
    return cfg


@pytest.mark.slow
def test_compiled_path_equals_eager_path() -> None:
    eager, fast = H.simulate(_cfg(False)), H.simulate(_cfg(True))
    torch.testing.assert_close(fast.signal("x"), eager.signal("x"), rtol=1e-10, atol=1e-12)
    for name in ("alpha_rms_deg", "mu_rms_deg", "effort_rms_deg"):
        torch.testing.assert_close(fast.metrics[name], eager.metrics[name], rtol=1e-8, atol=1e-14)


def test_without_logging_only_per_environment_state_is_kept() -> None:
    short, long = H.simulate(_cfg(False, 0.1, 0.0)), H.simulate(_cfg(False, 0.4, 0.0))
    for r in (short, long):
        assert r.signals == {} and r.time.numel() == 0
        assert all(v.shape == (4,) for v in r.metrics.values())
    assert long.info["env_steps"] == 4 * short.info["env_steps"]
