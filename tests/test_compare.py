"""The sweep comparison tool on small fake sweeps: partial runs, unusable metrics.json, --by keys, nulls, the spread
across seeds, paired differences against a baseline, round-off metrics."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from hsuav_torch import compare

CONFIG = {"seed": 0, "approximator": {"name": "mlp", "loop2": {"gamma_w": 10.0}}, "controller": {"k2": 11.0},
          "sim": {"duration": None}}


def _metrics(alpha: list, diverged: list | None = None, partial: bool = False, config: dict | None = None,
             env_ids: list[int] | None = None, feasible: list | None = None) -> dict:
    """A metrics.json in the shape of hsuav_torch.experiment.report.summarize (the keys compare reads); without
    ``env_ids``, as written before metrics.json recorded them; without ``feasible``, as before the screen."""
    diverged = diverged if diverged is not None else [0.0] * len(alpha)
    stats = {"mean": None, "std": None, "p50": None, "p95": None, "max": None}  # every environment may diverge
    m = {"n_envs": len(alpha), "n_diverged": int(sum(d or 0 for d in diverged)), "partial": partial,
         "interrupted": partial, "t_end_s": 12.5 if partial else 30.0,
         "channels": {"alpha": {"rms_deg": stats, "max_abs_deg": stats}}, "control": {"effort_rms_deg": stats},
         "per_env": {"alpha_rms_deg": alpha, "effort_rms_deg": [1.0] * len(alpha), "diverged": diverged},
         "config": CONFIG if config is None else config}
    if env_ids is not None:
        m["env_ids"] = env_ids
    if feasible is not None:
        m["per_env"]["feasible"] = feasible
    return m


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
    assert ("| group (metrics: mean ± std across seeds of the per-seed means) | runs | seeds | envs | infeasible "
            "| failures | partial |") in md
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
    assert "| approximator=none, controller.k2=? | 1 | 1 | 2 | 0 | 2 | 0 | n/a |" in md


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


def _grid_job(sweep: Path, name: str, overrides: list[str], points: list[tuple[dict, dict]]) -> Path:
    """A job with a parameter grid: metrics.json's ``grid.points`` (values, label, then a run's keys), one per
    (values, metrics) of ``points``; the job's own summary holds every point's environments."""
    whole = _metrics(sum((m["per_env"]["alpha_rms_deg"] for _, m in points), []))
    whole["grid"] = {"keys": sorted({k for v, _ in points for k in v}), "batch_size": points[0][1]["n_envs"],
                     "points": [{"index": i, "label": ",".join(f"{k}={x}" for k, x in v.items()), "values": v,
                                 "overrides": [f"{k}={x}" for k, x in v.items()], **m}
                                for i, (v, m) in enumerate(points)]}
    return _job(sweep, name, overrides, whole)


def _paired_rows(out: Path) -> dict[tuple[str, str], dict[str, str]]:
    with open(out / "comparison_paired.csv") as fh:
        return {(r["group"], r["metric"]): r for r in csv.DictReader(fh)}


# Upper critical values t_{0.975, df} of Student's t distribution (two-sided 95 %), NIST/SEMATECH e-Handbook of
# Statistical Methods, section 1.3.6.7.2 "Critical Values of the Student's t Distribution", column 0.975.
T_0975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 9: 2.262, 10: 2.228, 20: 2.086, 30: 2.042, 100: 1.984}


@pytest.mark.parametrize("df", sorted(T_0975))
def test_t_quantile_against_the_nist_table(df: int) -> None:
    assert compare.t_quantile(0.975, df) == pytest.approx(T_0975[df], abs=6e-4)


def test_t_quantile_closed_forms_and_bad_arguments() -> None:
    # df = 1 (Cauchy): t = tan(pi (p - 1/2)); df = 2: t = (2p - 1) / sqrt(2 p (1 - p)).
    for p in (0.6, 0.9, 0.975, 0.995):
        assert compare.t_quantile(p, 1) == pytest.approx(math.tan(math.pi * (p - 0.5)), rel=1e-10)
        assert compare.t_quantile(p, 2) == pytest.approx((2 * p - 1) / math.sqrt(2 * p * (1 - p)), rel=1e-10)
    assert compare.t_quantile(0.975, 1e7) == pytest.approx(1.959964, abs=1e-5)  # the normal quantile
    for p, df in ((1.0, 3), (0.4, 3), (0.975, 0), (0.975, math.inf)):
        with pytest.raises(ValueError):
            compare.t_quantile(p, df)


def test_the_spread_is_the_std_across_seeds_of_the_per_seed_means(tmp_path: Path) -> None:
    """The ± of a cell is the std (ddof = 1) of the per-seed means; the seed of a run comes from its grid point, its
    overrides or its config; the pooled per-environment std (ddof = 1) is in the CSV."""
    # rbf: seeds 0, 1, 2 as the points of a seed grid; the diverged 100 of seed 2 is no sample
    _grid_job(tmp_path, "0", ["approximator=rbf", "+grid.seed=[0,1,2]"], [
        ({"seed": 0}, _metrics([1.0, 3.0])), ({"seed": 1}, _metrics([2.0, 6.0])),
        ({"seed": 2}, _metrics([6.0, 12.0, 100.0], diverged=[0.0, 0.0, 1.0]))])
    # none: seeds from the overrides (CONFIG says seed 0 for both)
    _job(tmp_path, "1", ["approximator=none", "seed=3"], _metrics([1.0, 1.0]))
    _job(tmp_path, "2", ["approximator=none", "seed=4"], _metrics([2.0, 4.0]))
    # mlp: one seed, from the config
    _job(tmp_path, "3", ["approximator=mlp"], _metrics([5.0, 7.0], config={**CONFIG, "seed": 9}))
    _job(tmp_path, "4", ["approximator=mlp"], _metrics([3.0], config={**CONFIG, "seed": 9}))
    assert compare.main([str(tmp_path)]) == 0
    rows = _rows(tmp_path)
    rbf, none, mlp = rows["approximator=rbf"], rows["approximator=none"], rows["approximator=mlp"]
    # per-seed means 2, 4, 9: mean 5, deviations -3, -1, 4: var = (9 + 1 + 16) / (3 - 1) = 13
    assert (rbf["runs"], rbf["seeds"], rbf["alpha_rms_deg_n_seeds"]) == ("3", "3", "3")
    assert float(rbf["alpha_rms_deg_mean"]) == pytest.approx(5.0)  # (1 + 3 + 2 + 6 + 6 + 12) / 6
    assert float(rbf["alpha_rms_deg_seed_std"]) == pytest.approx(math.sqrt(13.0))
    # pooled: deviations from 5: -4, -2, -3, 1, 1, 7: var = 80 / (6 - 1) = 16
    assert float(rbf["alpha_rms_deg_pooled_env_std"]) == pytest.approx(4.0)
    assert rbf["alpha_rms_deg_n_envs"] == "6"
    # none: seed means 1 and 3: std (ddof = 1) = sqrt(2); mlp: one seed (9) with both runs pooled
    assert none["seeds"] == "2" and float(none["alpha_rms_deg_seed_std"]) == pytest.approx(math.sqrt(2.0))
    assert float(none["alpha_rms_deg_mean"]) == pytest.approx(2.0)
    assert (mlp["runs"], mlp["seeds"]) == ("2", "1") and math.isnan(float(mlp["alpha_rms_deg_seed_std"]))
    assert float(mlp["alpha_rms_deg_pooled_env_std"]) == pytest.approx(2.0)  # 5, 7, 3: var = (0 + 4 + 4) / 2
    md = (tmp_path / "comparison.md").read_text()
    assert "mean ± std across seeds of the per-seed means" in md.splitlines()[2]  # the table's header row
    assert "| approximator=rbf | 3 | 3 | 7 | 0 | 1 | 0 | 5 ± 3.6 |" in md  # sqrt(13) = 3.606
    assert "| approximator=none | 2 | 2 | 4 | 0 | 0 | 0 | 2 ± 1.4 |" in md
    assert "| approximator=mlp | 2 | 1 | 3 | 0 | 0 | 0 | 5 ± n/a |" in md


def _paired_sweep(sweep: Path) -> None:
    """bias (the baseline) and rbf over seeds 0 and 1; rbf holds seed 0's vehicles in another order; environment 3 of
    seed 0 diverged in the baseline, environment 1 of seed 1 is infeasible in rbf."""
    _job(sweep, "0", ["approximator=bias", "seed=0"],
         _metrics([1.0, 2.0, 3.0, 4.0], diverged=[0.0, 0.0, 0.0, 1.0], env_ids=[0, 1, 2, 3]))
    _job(sweep, "1", ["approximator=bias", "seed=1"], _metrics([2.0, 4.0, 6.0], env_ids=[0, 1, 2]))
    _job(sweep, "2", ["approximator=rbf", "seed=0"],
         _metrics([2.5, 0.5, 1.0, 2.5], env_ids=[2, 0, 3, 1], feasible=[1.0, 1.0, 1.0, 1.0]))
    _job(sweep, "3", ["approximator=rbf", "seed=1"], _metrics([1.0, 9.0, 5.0], env_ids=[0, 1, 2],
                                                              feasible=[1.0, 0.0, 1.0]))


def test_paired_differences_and_confidence_interval_by_hand(tmp_path: Path, capsys) -> None:
    _paired_sweep(tmp_path)
    assert compare.main([str(tmp_path), "--baseline", "approximator=bias"]) == 0
    assert "warning" not in capsys.readouterr().err
    # rbf - bias by environment index, valid in both: seed 0: env 0: 0.5 - 1, env 1: 2.5 - 2, env 2: 2.5 - 3 (env 3
    # diverged in bias); seed 1: env 0: 1 - 2, env 2: 5 - 6 (env 1 infeasible in rbf)
    d = [-0.5, 0.5, -0.5, -1.0, -1.0]
    mean = sum(d) / 5  # -0.5
    sd = math.sqrt(sum((x - mean) ** 2 for x in d) / (5 - 1))  # sqrt(1.5 / 4)
    half = T_0975[4] * sd / math.sqrt(5)  # Student t, 4 degrees of freedom
    r = _paired_rows(tmp_path)[("approximator=rbf", "alpha_rms_deg")]
    assert r["baseline"] == "approximator=bias" and (r["pairs"], r["seeds"], r["n_lower"]) == ("5", "2", "4")
    assert float(r["mean_diff"]) == pytest.approx(-0.5) and float(r["std_diff"]) == pytest.approx(sd)
    assert float(r["ci95_half_width"]) == pytest.approx(half, rel=2e-4)  # the table's 3 decimals
    assert float(r["baseline_mean"]) == pytest.approx((1 + 2 + 3 + 2 + 6) / 5)
    assert float(r["group_mean"]) == pytest.approx((0.5 + 2.5 + 2.5 + 1 + 5) / 5)
    assert r["per_seed_mean_diff"] == f"0:{(-0.5 + 0.5 - 0.5) / 3!r};1:-1.0"
    md = (tmp_path / "comparison.md").read_text()
    assert "## Paired differences against approximator=bias" in md
    assert "### approximator=rbf - approximator=bias" in md
    assert "2 runs paired (2 seeds); 7 vehicles in both runs, 5 valid in both (2 infeasible or diverged" in md
    assert "| alpha_rms_deg | 5 | 2.8 | 2.3 | -0.5 ± 0.76 | 0: -0.167; 1: -1 | 4/5 |" in md
    assert not any(k[0] == "approximator=bias" for k in _paired_rows(tmp_path))  # no baseline - baseline


def test_pairs_follow_env_ids_whatever_the_order(tmp_path: Path) -> None:
    """rbf holds the same vehicles as the baseline in reverse order, each 1 deg higher: every difference is 1."""
    base = [1.0, 5.0, 2.0, 8.0]
    _job(tmp_path, "0", ["approximator=bias"], _metrics(base, env_ids=[10, 11, 12, 13]))
    _job(tmp_path, "1", ["approximator=rbf"], _metrics([x + 1.0 for x in base[::-1]], env_ids=[13, 12, 11, 10]))
    _job(tmp_path, "2", ["approximator=mlp"], _metrics([9.0, 2.0], env_ids=[12, 99]))  # env 99: not in the baseline
    _job(tmp_path, "3", ["approximator=same"], _metrics(base[::-1], env_ids=[13, 12, 11, 10]))
    assert compare.main([str(tmp_path), "--baseline", "approximator=bias"]) == 0
    rows = _paired_rows(tmp_path)
    same = rows[("approximator=same", "alpha_rms_deg")]
    assert (same["pairs"], float(same["mean_diff"]), same["n_lower"]) == ("4", 0.0, "0")  # a tie is not lower
    rbf, mlp = rows[("approximator=rbf", "alpha_rms_deg")], rows[("approximator=mlp", "alpha_rms_deg")]
    assert (rbf["pairs"], float(rbf["mean_diff"]), float(rbf["std_diff"]), rbf["n_lower"]) == ("4", 1.0, 0.0, "0")
    assert (mlp["pairs"], float(mlp["mean_diff"])) == ("1", 7.0)  # 9 - 2 for env 12
    assert math.isnan(float(mlp["ci95_half_width"]))  # one pair: no interval


def test_files_without_env_ids_pair_by_position_with_a_warning(tmp_path: Path, capsys) -> None:
    _job(tmp_path, "0", ["approximator=bias"], _metrics([1.0, 5.0, 2.0], env_ids=[0, 1, 2]))
    _job(tmp_path, "1", ["approximator=rbf"], _metrics([2.0, 7.0]))  # written before env_ids
    assert compare.main([str(tmp_path), "--baseline", "approximator=bias"]) == 0
    assert "without usable env_ids" in capsys.readouterr().err
    r = _paired_rows(tmp_path)[("approximator=rbf", "alpha_rms_deg")]
    assert (r["pairs"], float(r["mean_diff"])) == ("2", 1.5)  # (2 - 1 + 7 - 5) / 2
    assert "2 environments paired by position" in (tmp_path / "comparison.md").read_text()


@pytest.mark.parametrize("side, flag", [("group", "feasible"), ("group", "diverged"), ("baseline", "feasible"),
                                        ("baseline", "diverged")])
def test_an_infeasible_or_diverged_entry_in_either_run_drops_the_pair(tmp_path: Path, side: str, flag: str) -> None:
    """Environment 7 (the middle entry of the group's run, the first of the baseline's) is flagged in one run only."""
    group = _metrics([2.0, 30.0, 4.0], env_ids=[5, 7, 6], feasible=[1.0, 1.0, 1.0])
    base = _metrics([1.0, 1.0, 1.0], env_ids=[7, 5, 6], feasible=[1.0, 1.0, 1.0])
    (group if side == "group" else base)["per_env"][flag][1 if side == "group" else 0] = (
        0.0 if flag == "feasible" else 1.0)
    _job(tmp_path, "0", ["approximator=bias", "seed=0"], base)
    _job(tmp_path, "1", ["approximator=rbf", "seed=0"], group)
    assert compare.main([str(tmp_path), "--baseline", "approximator=bias"]) == 0
    r = _paired_rows(tmp_path)[("approximator=rbf", "alpha_rms_deg")]
    assert (r["pairs"], float(r["mean_diff"])) == ("2", 2.0)  # envs 5 and 6: 2 - 1, 4 - 1; env 7's 29 left out
    md = (tmp_path / "comparison.md").read_text()
    assert "3 vehicles in both runs, 2 valid in both (1 infeasible or diverged" in md


def test_runs_pair_by_seed_and_by_the_other_grouping_keys(tmp_path: Path, capsys) -> None:
    """--by approximator controller.k2: rbf at k2 = 8 pairs with bias at k2 = 8, never with bias at k2 = 14; a seed the
    baseline lacks is unpaired, with a note."""
    for name, ov, alpha in (("0", ["approximator=bias", "controller.k2=8", "seed=0"], [1.0]),
                            ("1", ["approximator=bias", "controller.k2=14", "seed=0"], [10.0]),
                            ("2", ["approximator=rbf", "controller.k2=8", "seed=0"], [3.0]),
                            ("3", ["approximator=rbf", "controller.k2=14", "seed=0"], [11.0]),
                            ("4", ["approximator=rbf", "controller.k2=14", "seed=1"], [50.0])):
        _job(tmp_path, name, ov, _metrics(alpha, env_ids=[0]))
    assert compare.main([str(tmp_path), "--by", "approximator", "controller.k2", "--baseline",
                         "approximator=bias"]) == 0
    err = capsys.readouterr().err
    assert "unpaired `4` (approximator=rbf controller.k2=14 seed=1): no baseline run of its seed" in err
    rows = _paired_rows(tmp_path)
    k8 = rows[("approximator=rbf, controller.k2=8", "alpha_rms_deg")]
    k14 = rows[("approximator=rbf, controller.k2=14", "alpha_rms_deg")]
    assert (k8["baseline"], float(k8["mean_diff"])) == ("approximator=bias, controller.k2=8", 2.0)
    assert (k14["baseline"], k14["pairs"], float(k14["mean_diff"])) == ("approximator=bias, controller.k2=14", "1", 1.0)


@pytest.mark.parametrize("baseline, expected", [
    ("approximator=bais", "--baseline approximator=bais matches no group (did you mean approximator=bias?): "
                          "approximator takes the values bias, rbf; the groups (by approximator): approximator=bias; "
                          "approximator=rbf"),
    ("controller.k2=11", "--baseline controller.k2=11: controller.k2 is not a grouping key (grouped by approximator"),
    ("bias", "--baseline 'bias': expected KEY=VALUE"),
], ids=["no group", "not a grouping key", "no ="])
def test_a_baseline_that_matches_no_group_exits_2_naming_the_groups(tmp_path: Path, capsys, baseline: str,
                                                                    expected: str) -> None:
    _paired_sweep(tmp_path)
    assert compare.main([str(tmp_path), "--baseline", baseline]) == 2
    err = capsys.readouterr().err
    assert expected in err and "approximator=bias; approximator=rbf" in err, err
    assert not (tmp_path / "comparison.md").exists()
    with pytest.raises(ValueError, match="matches no group"):
        compare.paired_differences(compare.collect(tmp_path)[0], ["approximator"], "approximator=bais")


def test_a_numeric_baseline_value_matches_as_a_number(tmp_path: Path) -> None:
    _job(tmp_path, "0", ["controller.k2=11.0"], _metrics([1.0], env_ids=[0]))
    _job(tmp_path, "1", ["controller.k2=14"], _metrics([4.0], env_ids=[0]))
    assert compare.main([str(tmp_path), "--baseline", "controller.k2=11"]) == 0
    assert float(_paired_rows(tmp_path)[("controller.k2=14", "alpha_rms_deg")]["mean_diff"]) == 3.0


def test_grid_points_pair_against_a_baseline_point(tmp_path: Path) -> None:
    """A gain grid in one job (one seed): each point flies the same vehicles; k2 = 8 and 14 against k2 = 11."""
    ids = [0, 1, 2]
    _grid_job(tmp_path, "0", ["+grid.controller.k2=[8,11,14]", "seed=4"], [
        ({"controller.k2": 8.0}, _metrics([3.0, 4.0, 5.0], env_ids=ids)),
        ({"controller.k2": 11.0}, _metrics([1.0, 2.0, 4.0], env_ids=ids)),
        ({"controller.k2": 14.0}, _metrics([1.0, 1.0, 1.0], env_ids=ids))])
    assert compare.main([str(tmp_path), "--baseline", "controller.k2=11"]) == 0
    rows = _paired_rows(tmp_path)
    k8, k14 = rows[("controller.k2=8", "alpha_rms_deg")], rows[("controller.k2=14", "alpha_rms_deg")]
    assert (k8["baseline"], k8["seeds"], float(k8["mean_diff"]), k8["per_seed_mean_diff"]) == (
        "controller.k2=11", "1", 5.0 / 3, f"4:{5.0 / 3!r}")  # (2 + 2 + 1) / 3
    assert (float(k14["mean_diff"]), k14["n_lower"]) == (pytest.approx(-4.0 / 3), "2")  # 0, -1, -3


def test_round_off_metrics_are_left_out_of_the_box_plot_and_the_paired_table(tmp_path: Path, monkeypatch) -> None:
    """beta errors of ~1e-18 deg in every group (a longitudinal scenario) are round-off: no box, no paired row; mu is
    round-off in one group only and stays."""
    drawn: list[list[str]] = []
    monkeypatch.setattr(compare, "plot_comparison", lambda groups, metrics, path, title="": drawn.append(metrics))
    for name, approximator, beta, mu in (("0", "bias", [1e-18, -3e-18], [1e-18, 2e-18]),
                                         ("1", "rbf", [2e-18, 5e-19], [0.4, 0.5])):
        m = _metrics([1.0, 2.0], env_ids=[0, 1])
        m["per_env"].update(beta_rms_deg=beta, mu_rms_deg=mu)
        _job(tmp_path, name, [f"approximator={approximator}"], m)
    assert compare.main([str(tmp_path), "--baseline", "approximator=bias"]) == 0
    assert drawn == [["alpha_rms_deg", "mu_rms_deg", "effort_rms_deg"]]
    md = (tmp_path / "comparison.md").read_text()
    assert ("Round-off metrics (every value |value| < 1e-09 in the metric's unit: zero up to float round-off, e.g. "
            "the sideslip and bank errors of a purely longitudinal scenario), left out of the box plots "
            "(comparison.png) and the paired differences: beta_rms_deg.") in md
    paired_md = md.split("## Paired differences")[1]
    assert "| mu_rms_deg | 2 |" in paired_md and "| beta_rms_deg |" not in paired_md
    assert "Left out (round-off, see above): beta_rms_deg." in paired_md
    assert _paired_rows(tmp_path)[("approximator=rbf", "beta_rms_deg")]["round_off"] == "1"


def test_holm_adjusted_p_values_and_levels_by_hand() -> None:
    """Holm's step-down on p = 0.01, 0.04, 0.03 (and a NaN left out of the family, m = 3): sorted 0.01, 0.03, 0.04
    give 3 x 0.01 = 0.03, 2 x 0.03 = 0.06, max(0.06, 1 x 0.04) = 0.06; levels 1 - 0.05/3, 1 - 0.05/2, 1 - 0.05/1."""
    adjusted, levels = compare.holm([0.01, math.nan, 0.04, 0.03])
    assert adjusted[0] == pytest.approx(0.03) and adjusted[2] == pytest.approx(0.06)
    assert adjusted[3] == pytest.approx(0.06) and math.isnan(adjusted[1])
    assert levels[0] == pytest.approx(1 - 0.05 / 3) and levels[3] == pytest.approx(0.975)
    assert levels[2] == pytest.approx(0.95) and math.isnan(levels[1])
    assert compare.holm([0.6, 0.9]) == ([1.0, 1.0], [0.975, 0.95])  # capped at 1; the smaller p is tested first
    with pytest.raises(ValueError):
        compare.holm([0.01], alpha=0.0)


def _t4_cdf(t: float) -> float:
    """Student t CDF with 4 degrees of freedom in closed form (Abramowitz & Stegun 26.7.3 for even df)."""
    x = t / math.sqrt(4.0 + t * t)
    return 0.5 + 0.5 * x * (1.0 + 0.5 * (1.0 - x * x))


def _t4_quantile(p: float) -> float:
    """Student t quantile with 4 degrees of freedom in closed form (Shaw 2006, "Sampling Student's T distribution",
    J. Comput. Finance 9(4), eq. for n = 4): a = 4 p (1 - p), q = cos(arccos(sqrt a) / 3) / sqrt a,
    t = 2 sqrt(q - 1)."""
    a = 4.0 * p * (1.0 - p)
    q = math.cos(math.acos(math.sqrt(a)) / 3.0) / math.sqrt(a)
    return 2.0 * math.sqrt(q - 1.0)


def test_paired_p_values_and_holm_intervals_by_hand(tmp_path: Path) -> None:
    """The sweep of test_paired_differences_and_confidence_interval_by_hand: rbf - bias on alpha (5 pairs, mean -0.5,
    sd sqrt(1.5/4)) and on effort (every value 1: no difference, p = 1), a family of m = 2 contrasts."""
    _paired_sweep(tmp_path)
    assert compare.main([str(tmp_path), "--baseline", "approximator=bias"]) == 0
    rows = _paired_rows(tmp_path)
    r, e = rows[("approximator=rbf", "alpha_rms_deg")], rows[("approximator=rbf", "effort_rms_deg")]
    sd = math.sqrt(1.5 / 4)
    t = 0.5 / (sd / math.sqrt(5))
    p = 2.0 * (1.0 - _t4_cdf(t))
    assert float(r["p_value"]) == pytest.approx(p, rel=1e-9) and float(e["p_value"]) == 1.0
    assert float(r["p_holm"]) == pytest.approx(2 * p, rel=1e-9) and float(e["p_holm"]) == 1.0
    assert float(r["holm_level"]) == pytest.approx(1 - 0.05 / 2) and float(e["holm_level"]) == pytest.approx(0.95)
    # alpha at the 97.5 % level: the t quantile 1 - 0.025 / 2
    assert float(r["holm_half_width"]) == pytest.approx(_t4_quantile(0.9875) * sd / math.sqrt(5), rel=1e-9)
    assert float(e["holm_half_width"]) == 0.0
    md = (tmp_path / "comparison.md").read_text()
    assert f"| 4/5 | {2 * p:.3g} | ± {_t4_quantile(0.9875) * sd / math.sqrt(5):.2g} (97.5 %) |" in md
    assert "on each metric: 2 tests) are one family" in md


def test_the_chatter_count_counts_valid_vehicles_above_the_threshold(tmp_path: Path) -> None:
    """Surface-rate RMS per vehicle 10, 16, 30, 15 (not above 15), 20 (diverged), 40 (infeasible): 2 of the 4 valid
    vehicles chatter; the other group has none above."""
    threshold = compare.CHATTER_RATE_DEG_S
    assert threshold == 15.0
    m = _metrics([1.0] * 6, diverged=[0, 0, 0, 0, 1, 0], feasible=[1, 1, 1, 1, 1, 0])
    m["per_env"]["rate_rms_deg_s"] = [10.0, 16.0, 30.0, 15.0, 20.0, 40.0]
    _job(tmp_path, "0", ["approximator=rbf", "seed=0"], m)
    quiet = _metrics([1.0, 1.0])
    quiet["per_env"]["rate_rms_deg_s"] = [3.0, 14.9]
    _job(tmp_path, "1", ["approximator=bias", "seed=0"], quiet)
    assert compare.main([str(tmp_path)]) == 0
    rows = _rows(tmp_path)
    assert (rows["approximator=rbf"]["chatter"], rows["approximator=rbf"]["chatter_of"]) == ("2", "4")
    assert (rows["approximator=bias"]["chatter"], rows["approximator=bias"]["chatter_of"]) == ("0", "2")
    md = (tmp_path / "comparison.md").read_text()
    assert next(line for line in md.splitlines() if line.startswith("| approximator=rbf")).endswith("| 2/4 |")
    assert "chatter: valid vehicles whose surface-rate RMS (rate_rms_deg_s) is above 15 °/s" in md
    assert compare.chatter_count([10.0, 16.0, 30.0, 15.0], 15.0) == 2


def test_the_time_outside_omega_is_a_column(tmp_path: Path) -> None:
    """metrics.json's per-environment fraction of the run outside Omega, per loop, is aggregated like any metric."""
    m = _metrics([1.0, 2.0])
    m["per_env"]["outside_omega_loop3"] = [0.25, 0.75]
    _job(tmp_path, "0", ["approximator=rbf", "seed=0"], m)
    _job(tmp_path, "1", ["approximator=bias", "seed=0"], _metrics([1.0, 2.0]))
    assert compare.main([str(tmp_path)]) == 0
    rows = _rows(tmp_path)
    assert float(rows["approximator=rbf"]["outside_omega_loop3_mean"]) == pytest.approx(0.5)
    assert rows["approximator=bias"]["outside_omega_loop3_mean"] == "nan"
    assert "outside_omega_loop3" in (tmp_path / "comparison.md").read_text().splitlines()[2]
