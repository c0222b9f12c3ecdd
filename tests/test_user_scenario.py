"""A scenario defined outside the package, selected by ``scenario._target_``, flies with no edit to hsuav_torch;
a bad one fails at start-up with the key that selects it."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import hsuav_torch as H
from conftest import ROOT, examples_env
from hsuav_torch.errors import ConfigError
from hsuav_torch.experiment.config import ExperimentConfig
from hsuav_torch.experiment.simulation import as_experiment_config
from hsuav_torch.sim.scenarios import Scenario

TARGET = "pitch_doublet.pitch_doublet"



def _cfg(target: str = TARGET, name: str = "pitch_doublet", **params: object) -> ExperimentConfig:
    cfg = ExperimentConfig()
    cfg.scenario._target_, cfg.scenario.name, cfg.scenario.params = target, name, dict(params)
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt = 3.0, 1, 0.02
    return cfg


def test_user_scenario_commands_are_flown(on_path: None) -> None:
    """The commanded alpha of the run is the example's doublet about the trim: +0.2 deg from 0.5 s, -0.2 deg from
    1.5 s, back at 2.5 s (the prefilter's input, x2c's alpha), and the vehicle follows it."""
    r = H.simulate(_cfg(amplitude_deg=0.2, start=0.5, width=1.0))
    t, alpha_c = r.time, r.signal("x2c", "alpha")[:, 0]
    trim_alpha = float(H.trim(H.WingedCone()).alpha[0])
    for lo, hi, d in ((0.02, 0.48, 0.0), (0.52, 1.48, 0.2), (1.52, 2.48, -0.2), (2.52, 3.0, 0.0)):
        sel = (t > lo) & (t < hi)
        assert torch.allclose(alpha_c[sel], torch.full_like(alpha_c[sel], trim_alpha + math.radians(d)), atol=1e-12)
    alpha = r.signal("x", "alpha")[:, 0]  # it flew the doublet, behind the prefilter (2 rad/s)
    up, down = float(alpha[(t > 1.4) & (t < 1.5)].mean()), float(alpha[(t > 2.4) & (t < 2.5)].mean())
    assert up > trim_alpha + math.radians(0.05) and down < up - math.radians(0.1)


def test_user_scenario_from_the_command_line(tmp_path: Path) -> None:
    env = examples_env()
    proc = subprocess.run([sys.executable, "-m", "hsuav_torch.run", f"scenario._target_={TARGET}",
                           "scenario.name=pitch_doublet", "+scenario.params.width=0.1", "sim.duration=0.3",
                           "logger=none", f"hydra.run.dir={tmp_path}"], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["config"]["scenario"]["_target_"] == TARGET and m["scenario"] == "pitch_doublet"
    assert m["n_diverged"] == 0


def missing_commands() -> Scenario:
    """A scenario whose commands lack mu_c (attitude mode)."""
    return Scenario("bad", "attitude", "lacks mu_c", lambda t, tr: {"alpha_c": 0.0, "beta_c": 0.0, "V_c": 1.0})


def nan_command() -> Scenario:
    return Scenario("bad", "attitude", "NaN alpha", lambda t, tr: {"alpha_c": math.nan, "beta_c": 0.0, "mu_c": 0.0,
                                                                   "V_c": 1.0})


@pytest.mark.parametrize("target, name, params, key, words", [
    ("no_such_module.scenario", "mine", {}, "scenario._target_", "importable"),
    ("builtins.dict", "mine", {}, "scenario._target_", "returning a hsuav_torch.sim.scenarios.Scenario"),
    (TARGET, "mine", {"amplitude": 0.1}, "scenario.params", "keywords of pitch_doublet.pitch_doublet"),
    (TARGET, "mine", {"amplitude_deg": 2.0}, "scenario.params.amplitude_deg", "<= 0.5"),
    (TARGET, "manoeuvre", {}, "scenario.name", "a name of its own"),
    (f"{__name__}.missing_commands", "mine", {}, "scenario._target_", "mu_c"),
    (f"{__name__}.nan_command", "mine", {}, "scenario._target_", "finite commands"),
])
def test_a_bad_user_scenario_names_its_key(on_path: None, target, name, params, key, words) -> None:
    with pytest.raises(ConfigError) as err:
        H.simulate(as_experiment_config(_cfg(target, name, **params)))
    assert err.value.key == key and words in str(err.value)
