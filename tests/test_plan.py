"""The config is resolved once: a run's plan computes its grid, batch size, environment ids, scenario and
uncertainty family one time each, and nothing writes back into the config."""

from __future__ import annotations

import copy
import dataclasses
import sys
from collections import Counter

import pytest

from hsuav_torch.experiment import grid, instantiate, plan
from hsuav_torch.experiment.config import ExperimentConfig
from hsuav_torch.experiment.simulation import simulate

BUILDERS = {"grid": (grid, "parameter_grid"), "scenario": (instantiate, "build_scenario"),
            "uncertainty": (instantiate, "build_uncertainty"), "batch size": (plan, "run_batch_size"),
            "environment ids": (plan, "run_env_ids")}


def _count_builders(monkeypatch) -> Counter:
    """Wrap every module's binding of each builder (``from x import f`` binds it in each importer) with a counter."""
    calls: Counter = Counter()
    for what, (owner, name) in BUILDERS.items():
        original = getattr(owner, name)

        def counted(*args, _original=original, _what=what, **kw):
            calls[_what] += 1
            return _original(*args, **kw)

        for module in list(sys.modules.values()):
            if getattr(module, "__name__", "").startswith("hsuav_torch") and getattr(module, name, None) is original:
                monkeypatch.setattr(module, name, counted)
    return calls


@pytest.mark.parametrize("with_grid", [False, True])
def test_a_run_computes_each_part_of_its_plan_once(monkeypatch, with_grid: bool) -> None:
    cfg = ExperimentConfig()
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.compile, cfg.sim.log_dt = 0.01, 2, False, 0.0
    cfg.sim.env_ids = [3, 5]
    cfg.uncertainty.ranges = {"aero": 0.1}
    if with_grid:
        cfg.grid = {"controller.k2": [8.0, 11.0]}
    before = copy.deepcopy(cfg)
    calls = _count_builders(monkeypatch)
    result = simulate(cfg)
    assert dict(calls) == {what: 1 for what in BUILDERS}
    assert result.info["env_ids"] == ([3, 5, 3, 5] if with_grid else [3, 5])
    assert cfg == before  # nothing is written back into the config


def test_resampling_makes_a_new_plan_and_leaves_the_config_alone() -> None:
    cfg = ExperimentConfig()
    cfg.sim.batch_size = 2
    p = plan.resolve(cfg)
    moved = p.with_env_ids([7, 9])
    assert (moved.chosen_ids, list(moved.env_ids), p.chosen_ids, list(p.env_ids)) == ((7, 9), [7, 9], (), [0, 1])
    assert cfg.sim.env_ids == [] and moved.scenario is p.scenario
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.batch_size = 3  # type: ignore[misc]
