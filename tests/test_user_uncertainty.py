"""An uncertainty family defined outside the package, selected by ``uncertainty._target_``, draws the vehicles of a
run with no edit to hsuav_torch; a bad one fails at start-up naming its key."""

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
from hsuav_torch.experiment.plan import resolve
from hsuav_torch.experiment.simulation import as_experiment_config, build

TARGET = "correlated_moments.CorrelatedMoments"
MODERATE = {"aero": 0.2, "mass": 0.1, "inertia": 0.1}


def _cfg(target: str = TARGET, **params: object) -> ExperimentConfig:
    cfg = ExperimentConfig()
    cfg.uncertainty.ranges, cfg.uncertainty._target_, cfg.uncertainty.params = dict(MODERATE), target, dict(params)
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt = 0.1, 64, 0.0
    return cfg


def test_user_family_draws_the_vehicles(on_path: None) -> None:
    """The run's vehicles have the family's multipliers: Cm_control by the documented formula from the package's
    own draws of the same seed and environments, every other multiplier unchanged; the correlation shows."""
    vehicle, *_ = build(resolve(_cfg(rho=0.8)))
    plain = H.WingedCone("light", 64, H.UncertaintySpec(MODERATE), seed=0)
    xb = (plain.multipliers["Cm_basic"] - 1) / 0.2
    xc = (plain.multipliers["Cm_control"] - 1) / 0.2
    want = 1 + 0.2 * (-0.8 * xb + math.sqrt(1 - 0.64) * xc)
    torch.testing.assert_close(vehicle.multipliers["Cm_control"], want, rtol=0, atol=1e-15)
    for name, m in plain.multipliers.items():
        if name != "Cm_control":
            assert torch.equal(vehicle.multipliers[name], m), name
    corr = torch.corrcoef(torch.stack((vehicle.multipliers["Cm_basic"], vehicle.multipliers["Cm_control"])))[0, 1]
    assert corr < -0.6  # plain draws: independent
    assert H.simulate(as_experiment_config(_cfg(rho=0.8))).metrics["alpha_rms_deg"].shape == (64,)


def test_user_family_from_the_command_line(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "hsuav_torch.run", "uncertainty=moderate",
                           f"uncertainty._target_={TARGET}", "+uncertainty.params.rho=0.5", "sim.duration=0.1",
                           "sim.batch_size=2", "logger=none", f"hydra.run.dir={tmp_path}"], cwd=ROOT,
                          env=examples_env(), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["config"]["uncertainty"]["_target_"] == TARGET and m["config"]["uncertainty"]["params"] == {"rho": 0.5}


class Broken(H.UncertaintySpec):
    """A family whose draws lack a multiplier."""

    def draw_multipliers(self, *args, **kw):
        m = super().draw_multipliers(*args, **kw)
        del m["mass"]
        return m


@pytest.mark.parametrize("target, params, key, words", [
    ("no_such_module.Family", {}, "uncertainty._target_", "importable"),
    ("collections.OrderedDict", {}, "uncertainty._target_", "a subclass of hsuav_torch.UncertaintySpec"),
    (TARGET, {"rh0": 0.5}, "uncertainty.params", "keywords of correlated_moments.CorrelatedMoments"),
    (TARGET, {"rho": 2.0}, "uncertainty.params.rho", "in [-1, 1]"),
    (f"{__name__}.Broken", {}, "uncertainty", "draws of every multiplier"),
    ("", {"rho": 0.5}, "uncertainty.params", "without uncertainty._target_"),
])
def test_a_bad_user_family_names_its_key(on_path: None, target, params, key, words) -> None:
    with pytest.raises(ConfigError) as err:
        build(resolve(_cfg(target, **params)))
    assert err.value.key == key and words in str(err.value)
