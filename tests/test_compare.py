"""The sweep comparison tool on small fake sweeps: partial runs, unusable metrics.json, --by keys, nulls."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from hsuav_torch import compare

CONFIG = {"seed": 0, "approximator": {"name": "mlp", "loop2": {"gamma_w": 10.0}}, "controller": {"k2": 11.0},
          "sim": {"duration": None}}


def _metrics(alpha: list, diverged: list | None = None, partial: bool = False, config: dict | None = None) -> dict:
    """A metrics.json in the shape of hsuav_torch.experiment.report.summarize (the keys compare reads)."""
    diverged = diverged if diverged is not None else [0.0] * len(alpha)
    stats = {"mean": None, "std": None, "p50": None, "p95": None, "max": None}  # every environment may diverge
    return {"n_envs": len(alpha), "n_diverged": int(sum(d or 0 for d in diverged)), "partial": partial,
            "interrupted": partial, "t_end_s": 12.5 if partial else 30.0,
            "channels": {"alpha": {"rms_deg": stats, "max_abs_deg": stats}}, "control": {"effort_rms_deg": stats},
            "per_env": {"alpha_rms_deg": alpha, "effort_rms_deg": [1.0] * len(alpha), "diverged": diverged},
            "config": CONFIG if config is None else config}


def _job(sweep: Path, name: str, overrides: list[str], metrics: dict | str | None) -> Path:
    """A job directory: .hydra/overrides.yaml and metrics.json (a dict, raw text, or none)."""
    job = sweep / name
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    if metrics is not None:
        (job / "metrics.json").write_text(metrics if isinstance(metrics, str) else json.dumps(metrics))
    return job


def _rows(out: Path) -> dict[str, dict[str, str]]:
    with open(out / "comparison.csv") as fh:
        return {r["group"]: r for r in csv.DictReader(fh)}


@pytest.fixture
def sweep_with_partial(tmp_path: Path) -> Path:
    sweep = tmp_path / "sweep"
    _job(sweep, "0", ["approximator=none", "seed=0"], _metrics([1.0, 3.0]))
    _job(sweep, "1", ["approximator=none", "seed=1"], _metrics([10.0, 20.0], partial=True))
    _job(sweep, "2", ["approximator=rbf", "seed=0"], _metrics([2.0, 4.0]))
    return sweep


def test_partial_runs_are_counted_pooled_and_warned_about(sweep_with_partial: Path, capsys) -> None:
    assert compare.main([str(sweep_with_partial)]) == 0
    err = capsys.readouterr().err
    assert "warning: 1 partial run(s)" in err and "pooled" in err and "1" in err.split(":")[-1]
    rows = _rows(sweep_with_partial)
    assert rows["approximator=none"]["partial"] == "1" and rows["approximator=rbf"]["partial"] == "0"
    assert rows["approximator=none"]["runs"] == "2" and rows["approximator=none"]["envs"] == "4"
    assert float(rows["approximator=none"]["alpha_rms_deg_mean"]) == pytest.approx((1 + 3 + 10 + 20) / 4)
    md = (sweep_with_partial / "comparison.md").read_text()
    assert "| group | runs | envs | infeasible | failures | partial |" in md
    assert "Partial runs (1, pooled in the statistics above)" in md
    assert "- `1` (approximator=none seed=1): interrupted at t = 12.5 s" in md


def test_complete_only_leaves_partial_runs_out_and_lists_them(sweep_with_partial: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "cmp"
    assert compare.main([str(sweep_with_partial), "--complete-only", "--out", str(out)]) == 0
    assert "left out (--complete-only): 1" in capsys.readouterr().err
    rows = _rows(out)
    assert rows["approximator=none"]["runs"] == "1" and rows["approximator=none"]["partial"] == "0"
    assert float(rows["approximator=none"]["alpha_rms_deg_mean"]) == pytest.approx(2.0)
    md = (out / "comparison.md").read_text()
    assert "complete runs only" in md and "Partial runs (1, left out of the statistics)" in md
    assert "interrupted at t = 12.5 s" in md


def test_complete_only_with_no_complete_run_exits_2(tmp_path: Path, capsys) -> None:
    _job(tmp_path, "0", ["seed=0"], _metrics([1.0], partial=True))
    assert compare.main([str(tmp_path), "--complete-only"]) == 2
    assert "no complete run" in capsys.readouterr().err


def test_truncated_metrics_json_is_a_failed_job_and_the_others_go_on(tmp_path: Path, capsys) -> None:
    _job(tmp_path, "0", ["approximator=none"], _metrics([1.0, 3.0]))
    _job(tmp_path, "1", ["approximator=rbf"], json.dumps(_metrics([2.0, 4.0]))[:100])
    _job(tmp_path, "2", ["approximator=mlp"], _metrics([5.0]))
    assert compare.main([str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and "failed job 1: metrics.json is not valid JSON (truncated?): " in err
    assert set(_rows(tmp_path)) == {"approximator=none", "approximator=mlp"}
    md = (tmp_path / "comparison.md").read_text()
    assert "Failed jobs (1)" in md and "`1` (approximator=rbf): metrics.json is not valid JSON (truncated?)" in md


@pytest.mark.parametrize("metrics, expected", [
    ({"partial": False, "config": {}}, "metrics.json has no value for n_envs, n_diverged, per_env"),
    ({**_metrics([1.0]), "n_envs": None}, "no value for n_envs"),
    ({**_metrics([1.0]), "n_envs": "1"}, "wrong type for n_envs"),
    ({**_metrics([1.0]), "per_env": [1.0]}, "wrong type for per_env"),
    ({**_metrics([1.0]), "per_env": {"alpha_rms_deg": ["x"]}}, "wrong type for per_env.alpha_rms_deg"),
    ([1, 2], "holds a list, not a JSON object"),
], ids=["missing", "null", "string", "per_env list", "per_env string", "not an object"])
def test_metrics_json_without_the_needed_keys_is_a_clear_failure(tmp_path: Path, metrics, expected: str) -> None:
    _job(tmp_path, "0", ["approximator=none"], _metrics([1.0]))
    _job(tmp_path, "1", ["approximator=rbf"], json.dumps(metrics))
    runs, failures = compare.collect(tmp_path)
    assert [r["dir"].name for r in runs] == ["0"]
    assert [f["dir"].name for f in failures] == ["1"] and expected in failures[0]["error"], failures[0]["error"]
    assert compare.main([str(tmp_path)]) == 1


def test_by_a_key_no_run_has_exits_2_listing_the_available_keys(sweep_with_partial: Path, capsys) -> None:
    assert compare.main([str(sweep_with_partial), "--by", "approximatr"]) == 2
    err = capsys.readouterr().err
    assert "--by approximatr: no run has this key" in err and "did you mean approximator" in err
    available = err.split("Available keys (overridden, or in metrics.json's config): ")[1].strip().split(", ")
    assert {"approximator", "seed", "controller.k2", "approximator.loop2.gamma_w", "sim.duration"} <= set(available)
    assert not (sweep_with_partial / "comparison.md").exists()


def test_by_a_key_some_runs_have_shows_it_missing_for_the_others(tmp_path: Path) -> None:
    _job(tmp_path, "0", ["faults=loe30_left"], _metrics([1.0]))
    _job(tmp_path, "1", [], _metrics([2.0], config={"controller": {"k2": 11.0}}))
    assert compare.main([str(tmp_path), "--by", "faults", "controller.k2"]) == 0
    assert set(_rows(tmp_path)) == {"faults=loe30_left, controller.k2=11.0", "faults=?, controller.k2=11.0"}


def test_by_a_config_key_that_was_not_overridden(tmp_path: Path) -> None:
    _job(tmp_path, "0", ["seed=0"], _metrics([1.0], config={**CONFIG, "controller": {"k2": 11.0}}))
    _job(tmp_path, "1", ["seed=1"], _metrics([3.0], config={**CONFIG, "controller": {"k2": 5.0}}))
    assert compare.main([str(tmp_path), "--by", "controller.k2", "approximator"]) == 0
    assert set(_rows(tmp_path)) == {"controller.k2=11.0, approximator=mlp", "controller.k2=5.0, approximator=mlp"}


def test_nulls_anywhere_count_as_missing(tmp_path: Path) -> None:
    all_diverged = _metrics([None, None], diverged=[1.0, 1.0], config=None)
    all_diverged["config"] = None
    all_diverged["per_env"]["effort_rms_deg"] = None
    gaps = _metrics([1.0, None, math.nan, 5.0], diverged=[0.0, 0.0, None, 1.0])
    gaps["per_env"]["beta_rms_deg"] = [None] * 4
    gaps["per_env"]["diverged"] = [0.0, 0.0, None, None]
    _job(tmp_path, "0", ["approximator=none"], all_diverged)
    _job(tmp_path, "1", ["approximator=rbf"], gaps)  # json.dumps writes NaN, which Python's json reads back
    _job(tmp_path, "2", ["approximator=mlp"], _metrics([2.0], config={"controller": None}))
    assert compare.main([str(tmp_path), "--by", "approximator", "controller.k2"]) == 0
    rows = _rows(tmp_path)
    none, rbf = rows["approximator=none, controller.k2=?"], rows["approximator=rbf, controller.k2=11.0"]
    assert none["failures"] == "2" and math.isnan(float(none["alpha_rms_deg_mean"]))
    assert float(rbf["alpha_rms_deg_mean"]) == pytest.approx(3.0)  # 1 and 5: null and NaN left out
    assert "beta_rms_deg_mean" not in rbf  # a metric with no value anywhere is not shown
    md = (tmp_path / "comparison.md").read_text()
    assert "| approximator=none, controller.k2=? | 1 | 2 | 0 | 2 | 0 | n/a |" in md


def test_infeasible_environments_are_counted_apart_and_left_out(tmp_path: Path) -> None:
    """A vehicle the feasibility screen flagged is no controller failure and no sample of the statistics."""
    m = _metrics([1.0, 50.0, 70.0, 3.0], diverged=[0.0, 1.0, 1.0, 0.0])
    m["per_env"]["feasible"] = [1.0, 0.0, 1.0, 0.0]
    _job(tmp_path, "0", ["approximator=rbf"], m)
    _job(tmp_path, "1", ["approximator=mlp"], _metrics([2.0, 4.0]))  # written before the screen: all feasible
    assert compare.main([str(tmp_path)]) == 0
    rows = _rows(tmp_path)
    rbf, mlp = rows["approximator=rbf"], rows["approximator=mlp"]
    assert (rbf["envs"], rbf["infeasible"], rbf["failures"]) == ("4", "2", "1")  # env 2: feasible and diverged
    assert float(rbf["alpha_rms_deg_mean"]) == pytest.approx(1.0)  # env 0 alone: feasible and not diverged
    assert (mlp["infeasible"], mlp["failures"]) == ("0", "0")
    assert float(mlp["alpha_rms_deg_mean"]) == pytest.approx(3.0)


def test_default_grouping_and_missing_metrics_json_unchanged(tmp_path: Path) -> None:
    _job(tmp_path, "0", ["approximator=none", "seed=0"], _metrics([1.0]))
    _job(tmp_path, "1", ["approximator=none", "seed=1"], _metrics([3.0]))
    _job(tmp_path, "2", ["approximator=rbf", "seed=0"], _metrics([2.0]))
    (_job(tmp_path, "3", ["approximator=rbf", "seed=1"], None) / "error.txt").write_text("Trace\nConfigError: bad\n")
    assert compare.main([str(tmp_path)]) == 1
    rows = _rows(tmp_path)
    assert set(rows) == {"approximator=none", "approximator=rbf"} and rows["approximator=none"]["runs"] == "2"
    assert "- `3` (approximator=rbf seed=1): ConfigError: bad" in (tmp_path / "comparison.md").read_text()
    assert (tmp_path / "comparison.png").stat().st_size > 10_000
