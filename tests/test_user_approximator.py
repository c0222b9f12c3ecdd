"""An approximator class defined outside the package, selected by ``_target_``, flies with no edit to hsuav_torch."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import hsuav_torch as H
from conftest import ROOT, examples_env
from hsuav_torch.experiment.config import ExperimentConfig
from hsuav_torch.errors import ConfigError
from hsuav_torch.experiment.plan import resolve
from hsuav_torch.experiment.simulation import as_experiment_config, build

TARGET = "linear_in_features.LinearInFeatures"



def _cfg(**loop3: object) -> ExperimentConfig:
    cfg = ExperimentConfig()
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt = 0.3, 2, 0.02
    cfg.uncertainty.ranges = {"aero": 0.2}
    for k, v in loop3.items():
        setattr(cfg.approximator.loop3, k, v)
    return cfg


def test_user_approximator_by_target_adapts_in_the_loop(on_path: None) -> None:
    cfg = as_experiment_config(_cfg(_target_=TARGET, gamma_w=4.0, params={"bias": False}))
    _, _, ctrl, _, _ = build(resolve(cfg))
    net = ctrl.approx["loop3"]
    assert type(net).__name__ == "LinearInFeatures" and type(net).__module__ == "linear_in_features"
    assert net.bias is False and net.W.shape == (2, 3, 3) and torch.all(net.gamma_w == 4.0)  # config keys reach it
    result = H.simulate(cfg)
    w = result.signals["W3_env0"]
    assert w.shape[-1] == 3 * 3 and w[0].abs().max() == 0 and w[-1].abs().max() > 0  # adapted from zero
    assert result.signals["N3"][-1].abs().max() > 0


def test_user_approximator_from_the_command_line(tmp_path: Path) -> None:
    env = examples_env()
    proc = subprocess.run([sys.executable, "-m", "hsuav_torch.run", f"approximator.loop3._target_={TARGET}",
                           "sim.duration=0.2", "logger=none", f"hydra.run.dir={tmp_path}"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["config"]["approximator"]["loop3"]["_target_"] == TARGET and m["n_diverged"] == 0


@pytest.mark.parametrize("loop3, key, expected", [
    ({"_target_": "no_such_module.Approx"}, "approximator.loop3._target_", "an importable class"),
    ({"_target_": "collections.OrderedDict"}, "approximator.loop3._target_", "a subclass of"),
    ({"_target_": TARGET, "params": {"biass": True}}, "approximator.loop3.params.biass", "a keyword of LinearInFeatures"),
    ({"kind": "mlp", "params": {"hiden": 4}}, "approximator.loop3.params.hiden", "a keyword of MLP"),
])
def test_bad_targets_fail_at_start_up(on_path: None, loop3: dict, key: str, expected: str) -> None:
    with pytest.raises(ConfigError, match=expected) as err:
        as_experiment_config(_cfg(**loop3))
    assert err.value.key == key


def test_a_constructor_error_names_the_loop_key(on_path: None, monkeypatch) -> None:
    """Validation lives in the constructors: an error raised there is reported with the loop's key."""
    cfg = as_experiment_config(_cfg(_target_=TARGET))
    import linear_in_features

    def reject(self, *args, **kw):
        raise ConfigError("approximator.bias", "x", "a bool")

    monkeypatch.setattr(linear_in_features.LinearInFeatures, "__init__", reject)
    with pytest.raises(ConfigError) as err:
        build(resolve(cfg))
    assert err.value.key == "approximator.loop3.bias"


def test_a_constructor_error_on_a_params_key_names_it_under_params() -> None:
    """A bad value set under approximator.<loop>.params is reported with that key, where the user set it."""
    cfg = _cfg(kind="mlp", params={"init_gain": -1.0})
    with pytest.raises(ConfigError) as err:
        build(resolve(cfg))
    assert err.value.key == "approximator.loop3.params.init_gain"
