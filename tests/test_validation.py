"""Bad input fails at start-up with a message naming the key, the value and the allowed range."""

from __future__ import annotations

import math

import pytest

import hsuav_torch as H
from hsuav_torch.experiment.config import ExperimentConfig


def _set(cfg: ExperimentConfig, path: str, value) -> None:
    *parents, leaf = path.split(".")
    node = cfg
    for p in parents:
        node = getattr(node, p)
    setattr(node, leaf, value)


CASES = [
    ("sim.dt", 0.0, "positive"),
    ("sim.dt", -1.0, "positive"),
    ("controller.dt", 0.003, "multiple of sim.dt"),
    ("controller.tau2", 0.001, ">= sim.dt"),
    ("controller.tau3", 0.0005, ">= sim.dt"),
    ("controller.k2", -1.0, "positive"),
    ("controller.k3", math.nan, "finite"),
    ("controller.k1", math.inf, "finite"),
    ("controller.alpha_max_deg", -2.0, "> controller.alpha_min_deg"),
    ("controller.newton_iterations", 0, "integer >= 1"),
    ("sim.batch_size", 0, "integer >= 1"),
    ("sim.device", "tpu", "'cpu' or 'cuda"),
    ("sim.dtype", "float16", "'float32' or 'float64'"),
    ("sim.integrator", "rk45", "one of"),
    ("sim.log_dt", -1.0, ">= 0"),
    ("sim.duration", math.inf, "finite"),
    ("scenario.name", "loop", "one of"),
    ("scenario.mach", 30.0, "[4, 24]"),
    ("scenario.altitude", 1e6, "[0, 80000]"),
    ("scenario.params", {"alpha_steps_deg": [[2.0, 3.0]]}, "flight envelope"),
    ("scenario.params", {"mu_steps_deg": [[1.0, 60.0]]}, "flight envelope"),
    ("approximator.loop3.kind", "foo", "one of"),
    ("approximator.loop2.gamma_w", 0.0, "positive"),
    ("approximator.loop2.modification", "sigma2", "one of"),
    ("approximator.loop2.inputs", ["alpha", "bogus"], "feature names"),
    ("approximator.loop2.scales", [0.1], "one per input"),
    ("approximator.loop3.hidden", 0, "integer >= 1"),
    ("approximator.loop1.sigma_w", -0.1, ">= 0"),
    ("actuator.tau", 0.0, "positive"),
    ("actuator.max_rate_deg_s", -5.0, "positive"),
    ("uncertainty.ranges", {"aero": 1.5}, "[0, 1)"),
    ("uncertainty.ranges", {"foo": 0.1}, "a name in"),
    ("uncertainty.distribution", "cauchy", "'uniform' or 'normal'"),
    ("uncertainty.overrides", {"99": {"mass": 1.0}}, "environment index"),
    ("uncertainty.overrides", {"0": {"mass": -1.0}}, "multiplier >= 0"),
    ("vehicle.preset", "heavy", "one of"),
    ("logger.histograms", 0, "integer >= 1"),
    ("logger.figure_processes", -1, "integer >= 0"),
    ("logger.figure_format", "bmp", "one of png"),
    ("logger.figure_dpi", -3.0, "dots per inch"),
    ("logger.figure_style", "/no/such/style.mplstyle", "matplotlib style name"),
    ("sim.progress_interval_s", 0.0, "positive finite"),
    ("sim.envelope.alpha_max_deg", -5.0, "positive"),
    ("sim.envelope.mach_max", 1.0, "> sim.envelope.mach_min"),
    ("seed", 2**64, "[0, 2**63)"),
    ("seed", -1, "[0, 2**63)"),
    ("sim.log_dt", 0.003, "multiple of controller.dt"),
    ("sim.duration", 1.0001, "multiple of controller.dt"),
    ("uncertainty.overrides", {"0": {"mass": 0.0}}, "multiplier > 0"),
    ("uncertainty.overrides", {"0": {"inertia": 0.0}}, "multiplier > 0"),
    ("actuator.max_deflection_deg", 90.0, "<= 20 deg"),
    ("scenario.params", {"sine_period": 0}, "> 0"),
    ("scenario.params", {"alpha_sine_deg": "abc"}, "finite number"),
    ("scenario.params", {"alpha_steps_deg": 5}, "list of [t (s), value (deg)] pairs"),
    ("scenario.params", {"sine_perod": 2.0}, "one of the parameters of scenario 'manoeuvre'"),
]


@pytest.mark.parametrize("key, value, expected", CASES, ids=[f"{k}={v}" for k, v, _ in CASES])
def test_bad_value_is_rejected_with_key_value_and_range(key: str, value, expected: str) -> None:
    cfg = ExperimentConfig()
    _set(cfg, key, value)
    with pytest.raises(H.ConfigError) as err:
        H.simulate(cfg)
    msg = str(err.value)
    assert err.value.key.startswith(key), msg
    assert expected in msg, msg
    assert "invalid config value" in msg


def test_wrong_type_in_a_dict_config_names_the_key() -> None:
    with pytest.raises(H.ConfigError, match="controller.k2"):
        H.simulate({"controller": {"k2": "abc"}})
    with pytest.raises(H.ConfigError, match="controller.k22"):
        H.simulate({"controller": {"k22": 1.0}})


def test_normal_draws_must_keep_multipliers_positive() -> None:
    cfg = ExperimentConfig()
    cfg.uncertainty.distribution, cfg.uncertainty.ranges = "normal", {"mass": 0.4}
    with pytest.raises(H.ConfigError, match="< 1/3 with distribution 'normal'"):
        H.simulate(cfg)


def test_env_ids_must_be_distinct_indices() -> None:
    cfg = ExperimentConfig()
    cfg.sim.env_ids, cfg.sim.batch_size = [3, 3], 2
    with pytest.raises(H.ConfigError, match="distinct environment indices"):
        H.simulate(cfg)
    cfg.sim.env_ids = [3, 4, 5]
    with pytest.raises(H.ConfigError, match=r"sim.batch_size=2: expected len\(sim.env_ids\) = 3"):
        H.simulate(cfg)


def test_cuda_requested_without_a_device() -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present")
    cfg = ExperimentConfig()
    cfg.sim.device = "cuda"
    with pytest.raises(H.ConfigError, match="sim.device.*available"):
        H.simulate(cfg)


def test_the_default_config_is_the_schemas_defaults() -> None:
    """The schema's dataclasses (and the core's ControllerParams, ActuatorParams, Envelope, FaultSpec that it uses)
    hold the defaults; the default option of every config group shows them: composing config.yaml with no override
    gives ExperimentConfig() exactly, so that the yaml cannot drift from the values a Python user gets."""
    from dataclasses import asdict

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from hsuav_torch.experiment.app import CONF_DIR

    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        composed = OmegaConf.to_container(compose("config"), resolve=True)
    assert composed == asdict(ExperimentConfig())


@pytest.mark.parametrize("kind", ["rbf", "rbf_full", "mlp", "bias", "none"])
def test_an_approximators_defaults_are_the_schemas(kind: str) -> None:
    """Every constructor argument of a built-in approximator (its class's and, through ``**kwargs``, its bases')
    that the loop's schema also names has the default of ``LoopApproximatorConfig()``: a class built directly and a
    loop configured with the schema's defaults are the same approximator (the default config's loops 1 and 3 then
    set a few gains of their own, config.py)."""
    from dataclasses import fields

    from hsuav_torch.approximators import APPROXIMATORS
    from hsuav_torch.experiment.config import LoopApproximatorConfig
    from hsuav_torch.experiment.instantiate import keyword_parameters

    schema = {f.name: getattr(LoopApproximatorConfig(), f.name) for f in fields(LoopApproximatorConfig)}
    checked = set()
    for name, p in keyword_parameters(APPROXIMATORS[kind]).items():
        if name in schema and p.default is not p.empty:
            assert p.default == schema[name], (name, p.default, schema[name])
            checked.add(name)
    assert {"gamma_w", "sigma_w", "eta", "c0", "robust", "modification", "normalize"} <= checked
