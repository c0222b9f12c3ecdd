"""The run's objective, its pruning bound, and gain tuning with Hydra's Optuna sweeper (``+tune=gains``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from hsuav_torch.experiment.config import ExperimentConfig
from hsuav_torch.experiment.plan import resolve
from hsuav_torch.experiment.validation import validate
from hsuav_torch.errors import ConfigError, MissingDependencyError
from hsuav_torch.experiment import app, tuning
from hsuav_torch.experiment.objective import RunningBound, evaluate, per_environment
from hsuav_torch.experiment.simulation import simulate

ROOT = Path(__file__).resolve().parents[1]
# A step in alpha and in bank at t = 0, so that 0.3 s of flight has tracking errors and surface rates.
STEPS = {"alpha_steps_deg": [[0.0, 0.25]], "mu_steps_deg": [[0.0, 10.0]]}


def _cfg(B: int = 2, duration: float = 0.3, **objective) -> ExperimentConfig:
    cfg = ExperimentConfig()
    cfg.sim.batch_size, cfg.sim.duration, cfg.sim.log_dt = B, duration, cfg.controller.dt
    cfg.scenario.params = dict(STEPS)
    for k, v in objective.items():
        setattr(cfg.objective, k, v)
    return cfg


def test_objective_is_the_documented_formula() -> None:
    # J_i = sum of the channels' RMS + w_e effort + w_r rate, divergence_value for a diverged environment; J = mean.
    m = {k: torch.tensor(v, dtype=torch.float64) for k, v in (
        ("alpha_rms_deg", [0.01, 0.02, 5.0]), ("mu_rms_deg", [0.1, 0.2, 9.0]), ("effort_rms_deg", [1.0, 2.0, 3.0]),
        ("rate_rms_deg_s", [10.0, 20.0, 30.0]), ("diverged", [0.0, 0.0, 1.0]))}
    cfg = ExperimentConfig().objective
    cfg.channels, cfg.effort_weight, cfg.rate_weight, cfg.divergence_value = ["alpha", "mu"], 0.01, 0.001, 500.0
    expected = [0.01 + 0.1 + 0.01 * 1.0 + 0.001 * 10.0, 0.02 + 0.2 + 0.01 * 2.0 + 0.001 * 20.0, 500.0]
    assert per_environment(m, cfg).tolist() == pytest.approx(expected, rel=1e-12)
    out = evaluate(m, cfg)
    assert out["value"] == pytest.approx(sum(expected) / 3, rel=1e-12)
    assert out["tracking_deg"] == pytest.approx((0.11 + 0.22) / 2) and out["rate_term"] == pytest.approx(0.015)
    assert out["n_diverged"] == 1 and out["n_envs"] == 3
    cfg.channels = ["alpha"]  # the default: alpha alone
    assert per_environment(m, cfg)[0] == pytest.approx(0.01 + 0.01 + 0.01)


def test_running_bound_bounds_the_objective_and_reaches_it() -> None:
    # Environment 1 diverges early (a static pitch moment 100 times its nominal value), environment 0 flies on: the
    # bound never exceeds the final J, per environment and for the batch, and equals it at the end of the run.
    cfg = _cfg(effort_weight=0.01)
    cfg.uncertainty.overrides = {"1": {"Cm_basic": 100.0}}
    bound, seen = RunningBound(resolve(cfg), [slice(None), slice(0, 1)]), []

    def on_sample(t, signals):
        bound.update(t, signals)
        seen.append(bound.per_environment().clone())

    result = simulate(cfg, on_sample=on_sample)
    assert result.metrics["diverged"].tolist() == [0.0, 1.0]
    j = per_environment(result.metrics, cfg.objective)
    assert j[1] == cfg.objective.divergence_value and 0 < j[0] < 1
    assert len(seen) == round(0.3 / cfg.controller.dt) + 1  # every controller period
    assert all(bool((s <= j * (1 + 1e-12)).all()) for s in seen)
    assert seen[len(seen) // 2][0] < 0.99 * j[0]  # a bound, not the value, halfway
    assert torch.allclose(seen[-1], j, rtol=1e-12, atol=0)
    assert bound.bounds() == pytest.approx([float(j.mean()), float(j[0])], rel=1e-12)


class _FakeStudy:
    """What run_experiment asks of a study (tuning.Study), with a given best value."""

    params = ()

    def __init__(self, best: float | None) -> None:
        self.best, self.recorded = best, None

    def own_trial(self, cfg):
        return type("T", (), {"params": {"controller.k2": cfg.controller.k2}})()

    def check_setting(self, cfg, tuned) -> None:
        assert tuned == ("controller.k2",)

    def best_value(self):
        return self.best

    def record(self, trial, attrs) -> None:
        self.recorded = attrs


def test_pruned_run_stops_early_with_a_certain_bound(tmp_path: Path) -> None:
    # k2 = 60 scores ~3x the paper's gains here: against a best of the paper's J, the run is pruned well before its
    # end, and its value (the bound) lies between that best and what the full run scores.
    cfg = _cfg(B=1, prune=True)
    cfg.controller.k2 = 60.0
    full = evaluate(simulate(cfg).metrics, cfg.objective)["value"]
    paper = _cfg(B=1)
    best = evaluate(simulate(paper).metrics, paper.objective)["value"]
    assert full > 2 * best
    study = _FakeStudy(best)
    summary = app.run_experiment(cfg, tmp_path / "pruned", study=study)
    o = summary["objective"]
    assert o["pruned"]["best_at_start"] == best and best < o["value"] <= full * (1 + 1e-12)
    assert o["pruned"]["at_s"] < 0.15 and summary["partial"] and not summary["interrupted"]
    assert json.loads((tmp_path / "pruned" / "metrics.json").read_text())["objective"]["value"] == o["value"]
    assert study.recorded["pruned"] is True and study.recorded["best_at_start"] == best
    # Against a best it cannot beat... it flies to the end, and its value is the full run's J.
    summary = app.run_experiment(cfg, tmp_path / "full", study=_FakeStudy(full * 2))
    assert "pruned" not in summary["objective"] and not summary["partial"]
    assert summary["objective"]["value"] == pytest.approx(full, rel=1e-12)


def test_objective_config_errors_name_the_key() -> None:
    cfg = _cfg()
    cfg.objective.channels = ["gamma"]  # flight-path mode only; the manoeuvre flies attitude mode
    with pytest.raises(ConfigError, match=r"objective\.channels.*attitude mode"):
        validate(cfg)
    cfg = _cfg(rate_weight=-1.0)
    with pytest.raises(ConfigError, match=r"objective\.rate_weight"):
        validate(cfg)
    cfg = _cfg(prune=True)
    cfg.sim.log_dt = 0.02
    with pytest.raises(ConfigError, match=r"sim\.log_dt=0\.02.*objective\.prune"):
        validate(cfg)


def test_missing_sweeper_plugin_names_the_pip_command(monkeypatch, capsys) -> None:
    real = tuning.importlib.util.find_spec
    monkeypatch.setattr(tuning.importlib.util, "find_spec",
                        lambda name, *a: None if name.startswith("hydra_plugins.hydra_optuna") else real(name, *a))
    tuning.check_dependencies(["uncertainty=moderate"])  # not a tuning run: nothing is checked
    with pytest.raises(MissingDependencyError, match=r"hydra-optuna-sweeper.*pip install -e \.\[tune\]"):
        tuning.check_dependencies(["+tune=gains"])
    monkeypatch.setattr(sys, "argv", ["hsuav-run", "+tune=gains", "sim.batch_size=8"])
    with pytest.raises(SystemExit) as exit_:
        app.main()
    assert exit_.value.code == 1
    err = capsys.readouterr().err
    assert "MissingDependencyError: +tune=gains needs the optional dependency 'hydra-optuna-sweeper'" in err
    assert "pip install -e .[tune]" in err


SMALL = ["sim.batch_size=1", "sim.duration=0.3", "+scenario.params.alpha_steps_deg=[[0.0,0.25]]",
         "+scenario.params.mu_steps_deg=[[0.0,10.0]]"]


def _tune(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hsuav_torch.run", "+tune=gains", *SMALL, *args,
                           f"hydra.sweeper.storage=sqlite:///{tmp_path}/db/optuna.db",
                           f"hydra.sweep.dir={tmp_path}/sweep{len(list(tmp_path.glob('sweep*')))}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_optuna_sweep_stores_resumes_prunes_and_refuses_another_setting(tmp_path: Path) -> None:
    optuna = pytest.importorskip("optuna")
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper")
    # 1: a trial of the paper's gains (a one-point interval is a tuned parameter); the study lands in SQLite.
    paper = ("controller.k2=interval(11.0,11.0)", "controller.k3=interval(13.0,13.0)")
    proc = _tune(tmp_path, "hydra.sweeper.n_trials=1", *paper)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # 2: resumed with k2 = 60 (about 3x the objective): pruned against trial 0's value.
    proc = _tune(tmp_path, "hydra.sweeper.n_trials=1", "controller.k2=interval(60.0,60.0)", paper[1])
    assert proc.returncode == 0, proc.stderr[-3000:]
    study = optuna.load_study(study_name="gains", storage=f"sqlite:///{tmp_path}/db/optuna.db")
    t0, t1 = study.trials
    assert [t.state.name for t in (t0, t1)] == ["COMPLETE", "COMPLETE"] and t0.params["controller.k2"] == 11.0
    m0 = json.loads((Path(t0.user_attrs["run_dir"]) / "metrics.json").read_text())
    assert t0.value == m0["objective"]["value"] and t0.user_attrs["pruned"] is False and not m0["partial"]
    m1 = json.loads((Path(t1.user_attrs["run_dir"]) / "metrics.json").read_text())
    assert t1.user_attrs["pruned"] is True and m1["objective"]["pruned"]["best_at_start"] == t0.value
    assert t1.value == m1["objective"]["value"] > t0.value and t1.user_attrs["pruned_at_s"] < 0.3
    assert study.best_trial.number == 0
    # 3: another duration is another setting: the job fails, naming the study, and the study is unchanged.
    proc = _tune(tmp_path, "hydra.sweeper.n_trials=1", *paper, "sim.duration=0.2")
    assert proc.returncode == 1
    assert "hydra.sweeper.study_name" in proc.stderr and "sim.duration" in proc.stderr
    assert [t.state.name for t in optuna.load_study(study_name="gains", storage=study._storage).trials] == [
        "COMPLETE", "COMPLETE", "FAIL"]
    # The report of the study: its best trial, its pruned trial, the files.
    from hsuav_torch import study as report

    assert report.main(["report", f"{tmp_path}/db/optuna.db", "--out", str(tmp_path / "report")]) == 0
    md = (tmp_path / "report" / "study.md").read_text()
    assert "**Best**: trial 0" in md and "1 of the complete ones pruned" in md
    assert all((tmp_path / "report" / f).stat().st_size > 1000 for f in ("history.png", "params.png"))
    table = report.heldout_table([Path(t0.user_attrs["run_dir"]), Path(t1.user_attrs["run_dir"])])
    assert f"{t0.value:.6g}" in table and "k2 = 60" in table
