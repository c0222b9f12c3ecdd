"""Scenario parameters: defaults unchanged, and every bad ``scenario.params`` rejected naming the key."""

from __future__ import annotations

import math
from dataclasses import fields
from types import SimpleNamespace

import pytest
import torch
from omegaconf import OmegaConf

import hsuav_torch as H
from hsuav_torch.sim.scenarios import SCENARIOS, get_scenario, parse_params

ALPHA_TRIM, V_TRIM = 0.02, 4500.0  # rad, m/s: a stand-in trim, commands are offsets from it
TRIM = SimpleNamespace(alpha=torch.tensor([ALPHA_TRIM], dtype=torch.float64),
                       x=torch.tensor([[0.0, 0, 0, V_TRIM, 0, 0, ALPHA_TRIM, 0, 0, 0, 0, 0]], dtype=torch.float64))


def _deg(cmd: dict[str, float]) -> dict[str, float]:
    return {k: (v if k == "V_c" else math.degrees(v)) for k, v in cmd.items()}


# Hand-computed from the scenario definitions before the params schema existed (degrees, V in m/s).
TRIM_DEG = math.degrees(ALPHA_TRIM)
DEFAULTS = [
    ("manoeuvre", 0.0, {"alpha_c": TRIM_DEG, "beta_c": 0.0, "mu_c": 0.0, "V_c": V_TRIM}),
    ("manoeuvre", 3.0, {"alpha_c": TRIM_DEG + 0.25, "beta_c": 0.0, "mu_c": 0.0, "V_c": V_TRIM}),
    ("manoeuvre", 4.0, {"alpha_c": TRIM_DEG + 0.25, "beta_c": 0.0, "mu_c": 15.0, "V_c": V_TRIM}),
    ("manoeuvre", 10.0, {"alpha_c": TRIM_DEG - 0.25, "beta_c": 0.0, "mu_c": 15.0, "V_c": V_TRIM}),
    ("manoeuvre", 12.0, {"alpha_c": TRIM_DEG - 0.25, "beta_c": 0.0, "mu_c": -15.0, "V_c": V_TRIM}),
    ("manoeuvre", 19.25, {"alpha_c": TRIM_DEG + 0.15, "beta_c": 0.0, "mu_c": -15.0, "V_c": V_TRIM}),
    ("manoeuvre", 20.0, {"alpha_c": TRIM_DEG + 0.15 * math.sin(2 * math.pi * 2.0 / 5.0), "beta_c": 0.0,
                         "mu_c": 15.0, "V_c": V_TRIM}),
    ("manoeuvre", 26.0, {"alpha_c": TRIM_DEG + 0.15 * math.sin(2 * math.pi * 8.0 / 5.0), "beta_c": 0.0,
                         "mu_c": 0.0, "V_c": V_TRIM}),
    ("paper", 2.0, {"gamma_c": 0.0, "chi_c": 0.0, "beta_c": 0.0, "V_c": V_TRIM}),
    ("paper", 9.5, {"gamma_c": 0.5, "chi_c": 0.0, "beta_c": 0.0, "V_c": V_TRIM}),
    ("paper", 17.0, {"gamma_c": 1.0, "chi_c": 0.0, "beta_c": 0.0, "V_c": V_TRIM}),
    ("paper", 30.0, {"gamma_c": 1.0, "chi_c": 0.0, "beta_c": 0.0, "V_c": V_TRIM}),
    ("turn", 1.0, {"gamma_c": 0.0, "chi_c": 0.0, "beta_c": 0.0, "V_c": V_TRIM}),
    ("turn", 17.0, {"gamma_c": 0.0, "chi_c": 0.5, "beta_c": 0.0, "V_c": V_TRIM}),
    ("turn", 32.0, {"gamma_c": 0.0, "chi_c": 1.0, "beta_c": 0.0, "V_c": V_TRIM}),
    # envelope: absolute alpha 1.5 (2 s), 3.0 (7 s), 2.25 (12 s) deg, sine 0.75 deg / 6 s from 22 s, beta doublet
    # 0.5 / -0.5 deg at 3 / 5 s, bank 10 / -10 / 0 deg at 13 / 17 / 21 s
    ("envelope", 1.0, {"alpha_c": TRIM_DEG, "beta_c": 0.0, "mu_c": 0.0, "V_c": V_TRIM}),
    ("envelope", 2.0, {"alpha_c": 1.5, "beta_c": 0.0, "mu_c": 0.0, "V_c": V_TRIM}),
    ("envelope", 3.5, {"alpha_c": 1.5, "beta_c": 0.5, "mu_c": 0.0, "V_c": V_TRIM}),
    ("envelope", 5.5, {"alpha_c": 1.5, "beta_c": -0.5, "mu_c": 0.0, "V_c": V_TRIM}),
    ("envelope", 9.0, {"alpha_c": 3.0, "beta_c": 0.0, "mu_c": 0.0, "V_c": V_TRIM}),
    ("envelope", 14.0, {"alpha_c": 2.25, "beta_c": 0.0, "mu_c": 10.0, "V_c": V_TRIM}),
    ("envelope", 18.0, {"alpha_c": 2.25, "beta_c": 0.0, "mu_c": -10.0, "V_c": V_TRIM}),
    ("envelope", 23.5, {"alpha_c": 3.0, "beta_c": 0.0, "mu_c": 0.0, "V_c": V_TRIM}),
    ("envelope", 29.0, {"alpha_c": 2.25 + 0.75 * math.sin(2 * math.pi * 7.0 / 6.0), "beta_c": 0.0, "mu_c": 0.0,
                        "V_c": V_TRIM}),
    # climb_turn: gamma 0 -> 0.75 deg over 2-14 s, chi 0 -> 1 deg over 5-35 s, beta 0
    ("climb_turn", 8.0, {"gamma_c": 0.375, "chi_c": 0.1, "beta_c": 0.0, "V_c": V_TRIM}),
    ("climb_turn", 20.0, {"gamma_c": 0.75, "chi_c": 0.5, "beta_c": 0.0, "V_c": V_TRIM}),
    ("climb_turn", 23.0, {"gamma_c": 0.75, "chi_c": 0.6, "beta_c": 0.0, "V_c": V_TRIM}),
    ("climb_turn", 40.0, {"gamma_c": 0.75, "chi_c": 1.0, "beta_c": 0.0, "V_c": V_TRIM}),
]


@pytest.mark.parametrize("name, t, expected", DEFAULTS, ids=[f"{n}@{t}" for n, t, _ in DEFAULTS])
def test_default_commands_unchanged(name: str, t: float, expected: dict[str, float]) -> None:
    got = _deg(get_scenario(name, {}).commands(t, TRIM))
    assert got.keys() == expected.keys()
    for k, v in expected.items():
        assert got[k] == pytest.approx(v, abs=1e-9), k


def test_default_params_unchanged() -> None:
    assert vars(parse_params("manoeuvre", None)) == {
        "alpha_steps_deg": [[2.0, 0.25], [10.0, -0.25], [18.0, 0.0]], "alpha_sine_deg": 0.15, "sine_period": 5.0,
        "mu_steps_deg": [[4.0, 15.0], [12.0, -15.0], [20.0, 15.0], [26.0, 0.0]], "beta_steps_deg": [],
        "sine_start": 18.0}
    assert vars(parse_params("paper", {})) == {"gamma_final_deg": 1.0, "ramp_start": 2.0, "ramp_end": 17.0}
    assert vars(parse_params("turn", {})) == {"chi_final_deg": 1.0, "ramp_start": 2.0, "ramp_end": 32.0}


def test_params_change_the_commands() -> None:
    s = get_scenario("manoeuvre", {"alpha_steps_deg": [[1, 0.1]], "sine_period": 2, "alpha_sine_deg": 0.2})
    assert _deg(s.commands(18.5, TRIM))["alpha_c"] == pytest.approx(TRIM_DEG + 0.1 + 0.2, abs=1e-9)
    p = get_scenario("paper", {"gamma_final_deg": -0.5, "ramp_start": 0.0, "ramp_end": 5.0})
    assert _deg(p.commands(2.5, TRIM))["gamma_c"] == pytest.approx(-0.25, abs=1e-12)


def test_omegaconf_containers_and_ints_are_accepted() -> None:
    params = OmegaConf.create({"mu_steps_deg": [[1, 10], [3, 0]], "sine_period": 4})
    p = parse_params("manoeuvre", params)
    assert p.mu_steps_deg == [[1.0, 10.0], [3.0, 0.0]] and p.sine_period == 4.0


def _rejects(name: str, params: dict, key: str, expected: str) -> H.ConfigError:
    with pytest.raises(H.ConfigError) as err:
        get_scenario(name, params)
    msg = str(err.value)
    assert err.value.key == key, msg
    assert expected in msg, msg
    with pytest.raises(H.ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        parse_params(name, params)
    return err.value


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_unknown_parameter_names_the_scenario_and_its_parameters(name: str) -> None:
    err = _rejects(name, {"sine_perod": 3.0}, "scenario.params.sine_perod", f"parameters of scenario '{name}'")
    known = sorted(f.name for f in fields(SCENARIOS[name].params))
    assert err.expected == f"one of the parameters of scenario '{name}': {known}"
    assert err.value == 3.0


WRONG_TYPES = [
    ("manoeuvre", {"sine_period": "abc"}, "scenario.params.sine_period", "a finite number (s)"),
    ("manoeuvre", {"alpha_sine_deg": True}, "scenario.params.alpha_sine_deg", "a finite number (deg)"),
    ("paper", {"gamma_final_deg": "abc"}, "scenario.params.gamma_final_deg", "a finite number (deg)"),
    ("turn", {"ramp_end": [30.0]}, "scenario.params.ramp_end", "a finite number (s)"),
    ("manoeuvre", {"alpha_steps_deg": 5}, "scenario.params.alpha_steps_deg", "a list of [t (s), value (deg)] pairs"),
    ("manoeuvre", {"mu_steps_deg": "[[4, 15]]"}, "scenario.params.mu_steps_deg", "a list of [t (s), value (deg)]"),
    ("manoeuvre", {"alpha_steps_deg": [2.0, 0.25]}, "scenario.params.alpha_steps_deg[0]", "a [t (s), value (deg)]"),
    ("manoeuvre", {"alpha_steps_deg": [[2.0]]}, "scenario.params.alpha_steps_deg[0]", "a [t (s), value (deg)] pair"),
    ("manoeuvre", {"mu_steps_deg": [[1.0, 2.0], [3.0, 4.0, 5.0]]}, "scenario.params.mu_steps_deg[1]", "pair"),
    ("manoeuvre", {"alpha_steps_deg": [[2.0, "x"]]}, "scenario.params.alpha_steps_deg[0][1]", "a finite number (deg)"),
    ("manoeuvre", {"alpha_steps_deg": [[None, 0.1]]}, "scenario.params.alpha_steps_deg[0][0]", "a finite number (s)"),
    ("manoeuvre", [["sine_period", 5.0]], "scenario.params", "a mapping"),
    ("envelope", {"beta_steps_deg": [[3.0, 0.5], [2.0, 0.0]]}, "scenario.params.beta_steps_deg[1][0]",
     "step times non-decreasing"),
    ("envelope", {"sine_start": -1.0}, "scenario.params.sine_start", "a time >= 0 s"),
    ("climb_turn", {"chi_ramp": [5.0]}, "scenario.params.chi_ramp", "a [t0, t1] pair"),
    ("climb_turn", {"gamma_ramp": [5.0, 5.0]}, "scenario.params.gamma_ramp[1]", "a time > gamma_ramp[0] = 5 s"),
]


@pytest.mark.parametrize("name, params, key, expected", WRONG_TYPES, ids=[k for _, _, k, _ in WRONG_TYPES])
def test_wrong_type_is_rejected_naming_the_key(name: str, params, key: str, expected: str) -> None:
    _rejects(name, params, key, expected)


BAD_VALUES = [
    ("manoeuvre", {"sine_period": 0}, "scenario.params.sine_period", "a number > 0 (s)"),
    ("manoeuvre", {"sine_period": -5.0}, "scenario.params.sine_period", "a number > 0 (s)"),
    ("manoeuvre", {"sine_period": math.inf}, "scenario.params.sine_period", "finite"),
    ("manoeuvre", {"alpha_sine_deg": math.nan}, "scenario.params.alpha_sine_deg", "finite"),
    ("manoeuvre", {"alpha_steps_deg": [[-1.0, 0.1]]}, "scenario.params.alpha_steps_deg[0][0]", "a time >= 0 s"),
    ("manoeuvre", {"mu_steps_deg": [[4.0, 15.0], [2.0, 0.0]]}, "scenario.params.mu_steps_deg[1][0]",
     "previous step's 4 s (step times non-decreasing)"),
    ("manoeuvre", {"mu_steps_deg": [[4.0, math.inf]]}, "scenario.params.mu_steps_deg[0][1]", "finite"),
    ("paper", {"ramp_end": 2.0}, "scenario.params.ramp_end", "a time > scenario.params.ramp_start = 2 s"),
    ("paper", {"ramp_start": 20.0}, "scenario.params.ramp_end", "a time > scenario.params.ramp_start = 20 s"),
    ("paper", {"ramp_start": -1.0}, "scenario.params.ramp_start", "a time >= 0 s"),
    ("paper", {"gamma_final_deg": math.nan}, "scenario.params.gamma_final_deg", "finite"),
    ("turn", {"ramp_start": 10.0, "ramp_end": 5.0}, "scenario.params.ramp_end", "> scenario.params.ramp_start"),
    ("turn", {"chi_final_deg": -math.inf}, "scenario.params.chi_final_deg", "finite"),
]


@pytest.mark.parametrize("name, params, key, expected", BAD_VALUES, ids=[f"{n}:{p}" for n, p, _, _ in BAD_VALUES])
def test_bad_value_is_rejected_naming_the_key(name: str, params: dict, key: str, expected: str) -> None:
    _rejects(name, params, key, expected)


def test_equal_step_times_are_allowed() -> None:
    s = get_scenario("manoeuvre", {"mu_steps_deg": [[4.0, 15.0], [4.0, 5.0]]})
    assert _deg(s.commands(4.0, TRIM))["mu_c"] == pytest.approx(5.0)


def test_unknown_scenario_names_scenario_name() -> None:
    with pytest.raises(H.ConfigError, match="scenario.name") as err:
        parse_params("loop", {})
    assert err.value.key == "scenario.name"


def test_bad_params_fail_at_start_up() -> None:
    with pytest.raises(H.ConfigError, match="scenario.params.sine_period"):
        H.simulate({"scenario": {"params": {"sine_period": 0.0}}, "sim": {"duration": 0.01}})
