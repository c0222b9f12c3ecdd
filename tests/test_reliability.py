"""Divergence isolation, reproducibility and interruption."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.config import ExperimentConfig

ROOT = Path(__file__).resolve().parents[1]


def _cfg(overrides: dict | None = None, duration: float = 3.0) -> ExperimentConfig:
    cfg = ExperimentConfig()
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt = duration, 6, 0.05
    cfg.uncertainty.ranges = {"aero": 0.2, "mass": 0.1, "inertia": 0.1}
    cfg.uncertainty.overrides = overrides or {}
    return cfg


def test_diverging_environments_are_isolated() -> None:
    # Environments 1 and 4 keep 2 % of their pitch control power: statically unstable, they depart.
    bad = simulate_quiet(_cfg({"1": {"Cm_control": 0.02}, "4": {"Cm_control": 0.02}}))
    good = simulate_quiet(_cfg())
    div = bad.metrics["diverged"].bool()
    assert div.tolist() == [False, True, False, False, True, False]
    assert not good.metrics["diverged"].bool().any()
    keep = ~div
    for name, v in bad.metrics.items():
        if name in ("diverged", "divergence_time_s"):
            continue
        torch.testing.assert_close(v[keep], good.metrics[name][keep], rtol=1e-12, atol=0.0, msg=name)
    recs = {r["env"]: r for r in bad.info["divergences"]}
    assert set(recs) == {1, 4}
    for env in (1, 4):
        assert 0 < recs[env]["time_s"] <= 3.0 and recs[env]["reason"] and "alpha" in recs[env]["state"]
        assert torch.isfinite(bad.metrics["alpha_rms_deg"][env])
    # The frozen environments keep their last state; the others went on to the end.
    x = bad.signal("x")
    assert torch.equal(x[-1, 1], x[-2, 1]) and not torch.equal(x[-1, 0], x[-2, 0])


def simulate_quiet(cfg: ExperimentConfig) -> H.SimResult:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return H.simulate(cfg)


def test_same_config_and_seed_give_bit_identical_metrics() -> None:
    a, b = H.simulate(_cfg(duration=1.0)), H.simulate(_cfg(duration=1.0))
    for name in a.metrics:
        assert torch.equal(a.metrics[name].nan_to_num(-1.0), b.metrics[name].nan_to_num(-1.0)), name
    c = H.simulate(_seeded(1))
    assert not torch.equal(a.metrics["alpha_rms_deg"], c.metrics["alpha_rms_deg"])


def _seeded(seed: int) -> ExperimentConfig:
    cfg = _cfg(duration=1.0)
    cfg.seed = seed
    return cfg


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_run_writes_partial_outputs(tmp_path: Path, sig: int) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "hsuav_torch.run", "sim.duration=600", "sim.progress=false",
                             f"hydra.run.dir={tmp_path}"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 120
    while not (tmp_path / "config_resolved.json").exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(4.0)  # some simulated time
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode != 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["partial"] is True and 0 < m["t_end_s"] < 600
    assert (tmp_path / "figures" / "fig3_alpha.png").exists()
    assert list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))


def test_a_stop_request_ends_the_run_after_the_current_period() -> None:
    """What the SIGINT/SIGTERM handlers of the app do: a set stop event (here before the run starts) ends the run
    after its first controller period, partial, with the sample that was logged."""
    import threading

    stop = threading.Event()
    stop.set()
    cfg = _cfg(duration=3.0)
    cfg.sim.log_dt = 0.002
    r = H.simulate(cfg, stop=stop)
    assert r.partial and r.info["interrupted"] and r.info["controller_steps"] == 1
    assert r.info["t_end_s"] == pytest.approx(cfg.controller.dt) and r.time.numel() == 1


def test_envelope_is_configurable() -> None:
    cfg = _cfg(duration=3.0)
    cfg.sim.envelope.alpha_max_deg = 1.3  # the manoeuvre's +0.25 deg step at 2 s crosses it
    r = simulate_quiet(cfg)
    assert r.metrics["diverged"].all()
    assert {d["reason"] for d in r.info["divergences"]} == {"alpha outside envelope"}
    assert all(2.0 < d["time_s"] < 3.0 for d in r.info["divergences"])
