"""Closed loop: Monte-Carlo robustness with every approximator, and the paper's flight-path scenario."""

from __future__ import annotations

import math

import pytest
import torch

from hsuav_torch.experiment.config import ExperimentConfig
from hsuav_torch.experiment.simulation import simulate

MODERATE = {"aero": 0.2, "mass": 0.1, "inertia": 0.1}


# The manoeuvre's events (alpha steps up and down, a bank turn and its reversal, the alpha sine) in 10 s instead of
# the default 20 s, each with 2-3 s to settle: the Monte-Carlo runs are the suite's longest (eager, a compile does not
# pay for 5,000 periods at B = 32 on the 2-core machine).
SHORT_MANOEUVRE = {"alpha_steps_deg": [[1.0, 0.25], [5.0, -0.25], [8.0, 0.0]], "sine_start": 8.0, "sine_period": 2.5,
                   "mu_steps_deg": [[2.0, 15.0], [6.0, -15.0], [9.0, 0.0]]}


def _cfg(kind: str, scenario: str = "manoeuvre", duration: float = 20.0, batch: int = 32, log_dt: float = 0.0,
         uncertainty: dict | None = None) -> ExperimentConfig:
    cfg = ExperimentConfig()
    cfg.scenario.name = scenario
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt = duration, batch, log_dt
    cfg.sim.compile = "false"  # the eager reference path (the fast path equals it: test_fast_path), no compile in CI
    # No lumped-uncertainty diagnostics (a further plant evaluation per period, ~15 % of an eager period): nothing
    # here reads them, and they do not act on the loop (tests/test_approximation_quality.py tests them).
    cfg.sim.approximation_metrics = False
    cfg.uncertainty.ranges = dict(MODERATE if uncertainty is None else uncertainty)
    gains = {"rbf": (1.0, 4.0, 10.0), "rbf_full": (1.0, 4.0, 10.0), "mlp": (1.0, 10.0, 10.0), "bias": (1.0, 4.0, 10.0),
             "none": (1.0, 1.0, 1.0)}
    for loop, g in zip(("loop1", "loop2", "loop3"), gains[kind]):
        getattr(cfg.approximator, loop).kind = kind
        getattr(cfg.approximator, loop).gamma_w = g
    cfg.approximator.name = kind
    return cfg


@pytest.fixture
def monte_carlo(shared_cache):
    """Metrics of 32 uncertain environments (+-20 % aero, +-10 % mass and inertia, seed 0), attitude mode, the
    manoeuvre in 10 s (SHORT_MANOEUVRE), per approximator; each simulated once per session however the tests are
    distributed."""

    def run(kind: str):
        cfg = _cfg(kind, duration=10.0)
        cfg.scenario.params = dict(SHORT_MANOEUVRE)
        return simulate(cfg).metrics

    return lambda kind: shared_cache(f"monte_carlo_short_{kind}", lambda: run(kind))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["bias", "mlp", "none", "rbf", "rbf_full"])  # the catalog's: tests/test_catalog.py
def test_monte_carlo_stays_bounded(monte_carlo, kind: str) -> None:
    """Every vehicle the feasibility screen passes (pitch-trimmable over the commands with 3 deg of the 20 deg of
    elevon left for the transients, the default sim.feasibility.margin_deg) stays inside tight bounds. Seed 0's 32
    draws hold three it flags: environment 26 (Cm_control x 0.84, Cm_basic x 1.10) needs 19.7 deg of elevon to hold
    the +0.25 deg step and departs with every approximator; 12 and 19 need 18.3 and 17.9 deg and, in the 20-s
    manoeuvre, depart without approximation (none) and with the fully tuned RBF. Measured on the others (10-s
    manoeuvre): max |alpha error| 0.04-0.09 deg, |mu error| 0.32-0.40 deg, |beta| 0.008-0.016 deg."""
    m = monte_carlo(kind)
    ok = m["feasible"] > 0.5
    assert (~ok).nonzero().flatten().tolist() == [12, 19, 26]
    assert m["diverged"][ok].sum().item() == 0
    assert float(m["alpha_max_abs_deg"][ok].max()) < 0.5  # commands step by 0.25 deg
    assert float(m["mu_max_abs_deg"][ok].max()) < 2.0  # bank reversals of 30 deg
    assert float(m["beta_max_abs_deg"][ok].max()) < 0.2
    assert torch.isfinite(m["alpha_rms_deg"]).all()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["mlp", "rbf"])
def test_neural_approximators_reduce_alpha_error(monte_carlo, kind: str) -> None:
    """On the feasible vehicles the adapting MLP and RBF leave at most a quarter of the nominal DSC's mean RMS alpha
    error (measured, 10-s manoeuvre: 0.0029 and 0.0039 against 0.0297 deg; docs/results.md, 20 s over 3 seeds:
    0.0021 and 0.0028 against 0.030 deg); frozen weights (ablation=no_adaptation) leave 0.80 and 0.83 of it."""
    ok = monte_carlo(kind)["feasible"] > 0.5
    assert monte_carlo(kind)["alpha_rms_deg"][ok].mean() < 0.25 * monte_carlo("none")["alpha_rms_deg"][ok].mean()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["mlp", "rbf"])
def test_adaptation_is_what_reduces_the_error(kind: str) -> None:
    """Against the same approximator with its adaptive law switched off (weights frozen at their initial values,
    robust terms on: ``ablation=no_adaptation``), adapting must at least halve the mean RMS alpha error (measured:
    MLP 0.0051 against 0.0208 deg, RBF 0.0060 against 0.0210; the adaptive bias 0.0083). Fails if ``adapt`` does
    nothing: then both runs are the same (the frozen MLP's weights W start at zero, so it flies as ``none`` plus
    the robust terms)."""
    cfg = _cfg(kind, duration=3.0, batch=8)
    adapting = simulate(cfg).metrics["alpha_rms_deg"]
    for loop in ("loop1", "loop2", "loop3"):
        getattr(cfg.approximator, loop).adapt = False
    frozen = simulate(cfg).metrics["alpha_rms_deg"]
    assert adapting.mean() < 0.5 * frozen.mean()


@pytest.mark.slow
def test_paper_scenario_tracks_gamma() -> None:
    """The gamma ramp to 1 deg (4 moderate vehicles, seed 0, 30 s) ends within 0.005 deg of the command with a gamma
    RMS below 0.01 deg on every vehicle: measured 0.0005-0.002 deg and 0.0037-0.0057 deg. Tolerances a controller
    without step 1's approximator does not meet: with loop1 off the same vehicles end 0.003-0.016 deg off with an RMS
    up to 0.021 deg (a lift error leaves a path bias that steps 2-3 cannot remove, docs/controller.md#step-1-flight-path)."""
    r = simulate(_cfg("mlp", scenario="paper", duration=30.0, batch=4, log_dt=0.1))
    assert r.metrics["diverged"].sum().item() == 0
    gamma = r.signal("x", "gamma")[-1]
    assert torch.allclose(gamma, torch.full_like(gamma, math.radians(1.0)), atol=math.radians(0.005))
    assert float(r.metrics["gamma_rms_deg"].max()) < 0.01


def test_single_environment_nominal_run_is_accurate() -> None:
    r = simulate(_cfg("mlp", duration=4.0, batch=1, log_dt=0.02, uncertainty={}))
    assert r.metrics["alpha_max_abs_deg"].item() < 0.05
    assert r.signals["x"].shape[1] == 1 and r.time[-1].item() == pytest.approx(4.0)
    for name in ("x", "u", "u_cmd", "x2d", "x3d", "z2", "z3", "N2", "N3", "lyapunov", "W3_env0"):
        assert name in r.signals and torch.isfinite(r.signals[name]).all(), name
