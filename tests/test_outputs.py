"""Run directories: stale outputs removed, unwritable ones refused up front, every file written atomically."""

from __future__ import annotations

import copy
import json
import math
import os
import pickle
from pathlib import Path

import matplotlib.pyplot as plt
import pytest
from omegaconf import OmegaConf

import hsuav_torch as H
from hsuav_torch.experiment.config import ExperimentConfig
from hsuav_torch.experiment import outputs
from hsuav_torch.experiment.app import JobError, run_experiment, write_outputs
from hsuav_torch.experiment.outputs import OutputError, prepare_run_dir, strict_json, write_atomic, write_json
from hsuav_torch.experiment.simulation import as_experiment_config


def test_errors_cross_process_boundaries() -> None:
    """A parallel launcher pickles a failed job's exception back to the sweep: every error must rebuild."""
    for err in (H.ConfigError("sim.dt", -1.0, "a positive finite number"), H.ArgumentError("u", "5 columns", "4"),
                H.TrimError("no"), OutputError("cannot write x"), JobError("ConfigError: invalid ...")):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err) and str(back) == str(err)
    back = pickle.loads(pickle.dumps(H.ConfigError("k", 1, "x")))
    assert (back.key, back.value, back.expected) == ("k", 1, "x")


def test_strict_json_has_null_for_missing_numbers(tmp_path: Path) -> None:
    obj = {"mean": math.nan, "max": math.inf, "ok": 1.5, "per_env": [1.0, math.nan], "n": 3}
    assert strict_json(obj) == {"mean": None, "max": None, "ok": 1.5, "per_env": [1.0, None], "n": 3}
    text = write_json(tmp_path / "m.json", obj).read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))["mean"] is None


def test_an_interrupted_write_keeps_the_previous_file(tmp_path: Path) -> None:
    path = tmp_path / "metrics.json"
    path.write_text('{"old": true}')

    def half_then_interrupt(tmp: Path) -> None:
        tmp.write_text('{"new": ')
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_atomic(path, half_then_interrupt)
    assert json.loads(path.read_text()) == {"old": True}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]  # no temporary file left


def test_a_new_run_removes_the_outputs_of_an_earlier_one(tmp_path: Path) -> None:
    for name in outputs.RUN_OUTPUTS:
        if "." in name:
            (tmp_path / name).write_text("{}")
        else:
            (tmp_path / name).mkdir()
            (tmp_path / name / "old").write_text("x")
    (tmp_path / ".hydra").mkdir()
    (tmp_path / "app.log").write_text("log")
    removed = prepare_run_dir(tmp_path)
    assert sorted(removed) == sorted(outputs.RUN_OUTPUTS)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".hydra", "app.log"]  # Hydra's own files stay


@pytest.mark.parametrize("case", ["file_in_the_way", "directory_named_metrics_json"])
def test_an_unwritable_run_directory_fails_before_simulating(tmp_path: Path, case: str) -> None:
    if case == "file_in_the_way":
        (tmp_path / "f").write_text("")
        out = tmp_path / "f" / "run"
    else:
        out = tmp_path / "run"
        (out / "metrics.json").mkdir(parents=True)
    with pytest.raises(OutputError, match="cannot write"):
        run_experiment(ExperimentConfig(), out)  # a 30 s run: the error must come before it starts


def test_unknown_key_added_with_plus_is_refused() -> None:
    """Hydra's ``+sim.durration=5`` adds the key to the structured config; OmegaConf would then drop it silently."""
    from hydra import compose, initialize_config_dir

    from hsuav_torch.experiment.app import CONF_DIR

    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        cfg = compose("config", overrides=["+sim.durration=5"])
    assert OmegaConf.select(cfg, "sim.durration") == 5
    with pytest.raises(H.ConfigError, match=r"sim\.durration=5.*no such key") as err:
        as_experiment_config(cfg)
    assert err.value.key == "sim.durration"


@pytest.fixture(scope="module")
def short_result():
    cfg = ExperimentConfig()
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt = 0.1, 2, 0.01
    cfg = as_experiment_config(cfg)
    return cfg, H.simulate(cfg)


def _files_are_valid(out: Path) -> list[str]:
    """The names of the files under ``out``; fails on any temporary file, invalid JSON or unreadable PNG."""
    names = []
    for p in sorted(out.rglob("*")):
        if p.is_dir():
            continue
        assert ".tmp-" not in p.name, p
        if p.suffix == ".json":
            json.loads(p.read_text())
        elif p.suffix == ".png":
            assert plt.imread(str(p)).size > 0, p
        names.append(str(p.relative_to(out)))
    return names


def test_an_interrupt_at_any_file_leaves_only_complete_files(tmp_path: Path, short_result, monkeypatch) -> None:
    """A second Ctrl-C can land while the outputs are written: interrupt just before each file would be renamed
    into place, and in the middle of writing each one; what is there is always complete, metrics.json first. The
    figures drawn in the run's process, so that the k-th rename is the k-th file; then drawn by two workers, each
    interrupted at its third figure (the interrupt reaches the run's process from the worker)."""
    cfg, result = short_result
    cfg = copy.deepcopy(cfg)
    cfg.logger.figure_processes = 1
    resolved = OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)
    full = tmp_path / "full"
    prepare_run_dir(full)
    write_outputs(cfg, result, resolved, full)
    complete = _files_are_valid(full)
    n_atomic = sum(1 for f in complete if not f.startswith("tensorboard"))
    assert n_atomic >= 12 and "metrics.json" in complete
    for k in range(n_atomic):
        for where in ("before_rename", "while_writing"):
            present = _interrupted_outputs(monkeypatch, cfg, result, resolved, tmp_path / f"{where}_{k}", where,
                                           lambda n, dst, k=k: n == k + 1)
            assert len(present) == k and set(present) <= set(complete)
            assert k == 0 or "metrics.json" in present
    cfg.logger.figure_processes = 2
    for where in ("before_rename", "while_writing"):
        present = _interrupted_outputs(monkeypatch, cfg, result, resolved, tmp_path / f"workers_{where}", where,
                                       lambda n, dst: n == 3 and "figures" in dst)
        assert "metrics.json" in present and set(present) < set(complete)


def _interrupted_outputs(monkeypatch, cfg, result, resolved: dict, out: Path, where: str, at) -> list[str]:
    """write_outputs into ``out`` interrupted (KeyboardInterrupt) at the rename that ``at(n, dst)`` picks (n: the
    rename's number in its process, from 1; a figure worker counts its own), just before it (``where``
    "before_rename") or with its file cut in half ("while_writing"); returns the files left, each checked complete."""
    prepare_run_dir(out)
    real_replace = os.replace
    calls = {"n": 0, "pid": os.getpid()}

    def interrupting_replace(src, dst):
        if calls["pid"] != os.getpid():  # the first rename in a figure worker (forked with this count)
            calls.update(n=0, pid=os.getpid())
        calls["n"] += 1
        if at(calls["n"], str(dst)):
            if where == "while_writing":
                with open(src, "r+b") as fh:  # a half-written file at the moment of the interrupt
                    fh.truncate(max(os.path.getsize(src) // 2, 1))
            raise KeyboardInterrupt
        return real_replace(src, dst)

    monkeypatch.setattr(outputs.os, "replace", interrupting_replace)
    with pytest.raises(KeyboardInterrupt):
        write_outputs(cfg, result, resolved, out)
    monkeypatch.setattr(outputs.os, "replace", real_replace)
    return _files_are_valid(out)
