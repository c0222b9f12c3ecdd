"""Feasibility screening: untrimmable Monte-Carlo vehicles are flagged before the run, reported apart from the
controller failures, left out of the statistics and the objective, and resampled on request."""

from __future__ import annotations

import math

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.experiment import objective
from hsuav_torch.experiment.config import ObjectiveConfig
from hsuav_torch.sim.feasibility import screen
from hsuav_torch.sim.scenarios import get_scenario
from hsuav_torch.vehicle import UncertaintySpec, WingedCone, trim
from hsuav_torch.vehicle.trim import pitch_trim_elevon

D = math.radians
LIMIT = D(20.0)


def _screen(plant: WingedCone, scenario: str, margin: float = D(1.0), duration: float = 30.0):
    tr = trim(plant.nominal(1))
    return screen(plant, get_scenario(scenario), tr, duration, 15.0, 33_528.0, LIMIT, margin)


def test_the_envelope_scenario_needs_the_take_off_vehicle() -> None:
    """alpha 1.5-3 deg: the take-off vehicle trims it (elevon -14.1 deg at 3 deg), the light one does not (it needs
    -15.9 deg at 2 deg and -22.7 at 3, docs/plant.md#trim)."""
    assert bool(_screen(WingedCone("takeoff"), "envelope").feasible.all())
    f = _screen(WingedCone("light"), "envelope")
    assert f.n_infeasible == 1
    assert "elevon" in f.reasons[0] and "alpha = 3 deg" in f.reasons[0], f.reasons[0]


def test_the_verdict_matches_an_independent_pitch_trim() -> None:
    """Half the elevons' pitch power: the screen's elevon for the worst alpha equals pitch_trim_elevon's there, and
    the limit with the margin decides (margin 0: the same vehicle may pass)."""
    spec = UncertaintySpec(overrides={1: {"Cm_control": 0.5}, 2: {"Cm_control": 0.8}})
    p = WingedCone("light", 3, spec)
    f = _screen(p, "manoeuvre")
    tr = trim(p.nominal(1))
    alpha_hi = tr.alpha.item() + D(0.25)  # the manoeuvre's largest alpha command (its +0.25 deg step)
    need = pitch_trim_elevon(p, torch.tensor([alpha_hi]))[:, 0]
    assert f.feasible.tolist() == [bool(abs(v) <= D(19.0)) for v in need.tolist()] == [True, False, True]
    assert f"{math.degrees(float(need[1])):.3g} deg of elevon" in f.reasons[1]
    assert f.reasons[0] == f.reasons[2] == ""
    assert f.infeasible([10, 11, 12]) == [{"env": 11, "reason": f.reasons[1]}]


def test_flight_path_screen_checks_throttle_and_the_turn() -> None:
    """A vehicle with a tenth of the thrust cannot hold speed (throttle > 1.5); a climbing turn is checked at its
    bank and sideslip."""
    p = WingedCone("light", 2, UncertaintySpec(overrides={1: {"thrust": 0.1}}))
    f = screen(p, get_scenario("climb_turn", {"beta_steps_deg": [[18.0, 0.5], [22.0, 0.0]]}), trim(p.nominal(1)),
               40.0, 15.0, 33_528.0, LIMIT, D(1.0))
    assert f.feasible.tolist() == [True, False]
    assert "throttle" in f.reasons[1]
    assert any("bank 15" in c and "beta 0.5" in c for c in f.conditions), f.conditions


def test_margin_must_leave_travel() -> None:
    with pytest.raises(H.ConfigError, match="sim.feasibility.margin_deg"):
        _screen(WingedCone(), "manoeuvre", margin=D(25.0))
    with pytest.raises(H.ConfigError, match="sim.feasibility.infeasible"):
        H.simulate({"sim": {"duration": 0.01, "feasibility": {"infeasible": "drop"}}})


RUN = {"uncertainty": {"overrides": {"1": {"Cm_control": 0.5}}}, "approximator": {"name": "none"},
       "sim": {"batch_size": 3, "duration": 0.5, "log_dt": 0.0}}


def test_a_run_reports_infeasible_environments_apart(tmp_path) -> None:
    result = H.simulate(RUN)
    assert result.metrics["feasible"].tolist() == [1.0, 0.0, 1.0]
    assert result.info["feasibility"]["screened"] and "elevon" in result.info["feasibility"]["reasons"][1]
    from hsuav_torch.experiment.report import summarize
    s = summarize(result, 3)
    assert s["n_infeasible"] == 1 and s["infeasible"][0]["env"] == 1
    assert s["n_failures"] == 0
    # statistics over the feasible environments only
    alpha = result.metrics["alpha_rms_deg"]
    assert s["channels"]["alpha"]["rms_deg"]["mean"] == pytest.approx(float(alpha[[0, 2]].mean()))
    unscreened = H.simulate({**RUN, "sim": {**RUN["sim"], "feasibility": {"screen": False}}})
    assert "feasible" not in unscreened.metrics and not unscreened.info["feasibility"]["screened"]
    torch.testing.assert_close(unscreened.metrics["alpha_rms_deg"], alpha, rtol=0, atol=0)  # the screen changes no run


def test_the_objective_averages_feasible_environments() -> None:
    m = {"effort_rms_deg": torch.tensor([1.0, 2.0, 3.0]), "rate_rms_deg_s": torch.zeros(3),
         "alpha_rms_deg": torch.zeros(3), "diverged": torch.tensor([0.0, 1.0, 0.0]),
         "feasible": torch.tensor([1.0, 0.0, 1.0])}
    cfg = ObjectiveConfig(channels=["alpha"], effort_weight=1.0, rate_weight=0.0)
    out = objective.evaluate(m, cfg)
    assert out["value"] == pytest.approx(2.0) and out["n_envs"] == 2 and out["n_infeasible"] == 1
    assert out["n_diverged"] == 0  # the diverged vehicle was infeasible: no controller failure
    bound = objective.RunningBound.__new__(objective.RunningBound)
    bound.feasible = None
    bound.set_feasible(torch.tensor([False, False]))
    assert bool(bound.feasible.all())  # no feasible vehicle: J and its bound average them all


def test_resample_replaces_infeasible_vehicles_with_feasible_ones() -> None:
    """uncertainty=moderate, seed 0: environment 26 of 64 needs -19.7 deg of elevon at the manoeuvre's top alpha, the
    only one of environments 10-41 beyond 19 deg (a 1 deg margin).
    Resampling flies the next index past the batch in its place, and that vehicle is what env_ids=[its index] is.
    The screen reads the commands of the run's duration only: the alpha step is moved to t = 0."""
    cfg = {"uncertainty": {"ranges": {"aero": 0.2, "mass": 0.1, "inertia": 0.1}}, "approximator": {"name": "none"},
           "scenario": {"params": {"alpha_steps_deg": [[0.0, 0.25]]}},  # the top alpha within the short run
           "sim": {"batch_size": 32, "env_ids": list(range(10, 42)), "duration": 0.02, "log_dt": 0.0,
                   "approximation_metrics": False, "feasibility": {"infeasible": "resample", "margin_deg": 1.0}}}
    kept = H.simulate({**cfg, "sim": {**cfg["sim"], "feasibility": {"infeasible": "keep", "margin_deg": 1.0}}})
    assert kept.metrics["feasible"].tolist().count(0.0) == 1 and kept.metrics["feasible"][16] == 0.0  # env 26
    result = H.simulate(cfg)
    f = result.info["feasibility"]
    assert bool((result.metrics["feasible"] > 0.5).all())
    assert [r["env"] for r in f["resampled"]] == [26] and f["resampled"][0]["replaced_by"] >= 42
    new = f["resampled"][0]["replaced_by"]
    assert f["env_ids"][16] == new and result.info["env_ids"][16] == new
    alone = WingedCone("light", 1, UncertaintySpec({"aero": 0.2, "mass": 0.1, "inertia": 0.1}), 0, env_ids=[new])
    again = WingedCone("light", 32, UncertaintySpec({"aero": 0.2, "mass": 0.1, "inertia": 0.1}), 0,
                       env_ids=f["env_ids"])
    assert float(again.multipliers["Cm_control"][16]) == float(alone.multipliers["Cm_control"][0])


def test_divergences_say_whether_they_are_controller_failures() -> None:
    """An envelope of alpha <= 1.3 deg makes every vehicle 'diverge' at the manoeuvre's +0.25 deg step (trim 1.15
    deg): the feasible ones count as controller failures, the infeasible one does not, and its record says why."""
    cfg = {**RUN, "scenario": {"params": {"alpha_steps_deg": [[0.0, 0.25]]}},
           "sim": {**RUN["sim"], "duration": 1.5, "envelope": {"alpha_max_deg": 1.3}}}
    result = H.simulate(cfg)
    from hsuav_torch.experiment.report import summarize
    s = summarize(result, 3)
    records = {d["env"]: d for d in result.info["divergences"]}
    assert sorted(records) == [0, 1, 2] and s["n_diverged"] == 3 and s["n_failures"] == 2
    assert records[0]["feasible"] and records[2]["feasible"] and not records[1]["feasible"]
    assert "elevon" in records[1]["infeasible_reason"]
