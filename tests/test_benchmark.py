"""The benchmark command (hsuav_torch/experiment/benchmark*.py): a tiny end-to-end run that writes the report, the
resume after an interruption, the matched gains against a hand computation, and the leaderboard and statement logic
on constructed numbers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hsuav_torch import compare
from hsuav_torch.approximators import APPROXIMATORS
from hsuav_torch.errors import ConfigError
from hsuav_torch.experiment import benchmark as bench
from hsuav_torch.experiment import benchmark_report as report
from hsuav_torch.experiment.benchmark_gains import matched_overrides

NOISE_OFF = ["faults=sensor", "faults.sensor_noise={alpha:0.0,beta:0.0,mu:0.0,p:0.0,q:0.0,r:0.0}",
             "faults.sensor_bias.alpha=0.0"]
CASE = {"name": "tiny", "family": "moderate", "scenario": "manoeuvre", "vehicle": "light", "duration_s": 0.1,
        "tracking": "alpha_rms_deg", "reason": "a smoke test", "overrides": [], "long": True}


def tiny_config(**changes) -> bench.BenchmarkConfig:
    """Two architectures (the bias and the RBF), one case, noise off, 2 seeds x 1 environment, 0.1 s, eager."""
    keep = {"bias", "rbf"}
    base = {"seeds": [0, 1], "batch_size": 1, "compile": "false", "baselines": ["bias"], "reference": "bias",
            "exclude": [k for k in APPROXIMATORS if k not in keep], "noise": {"off": NOISE_OFF}, "cases": [CASE],
            "ideal_error": {"seed": 0, "batch_size": 1, "duration_s": 0.1, "every": 5, "max_iter": 20}}
    return bench.load_config(None, {**base, **changes})


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """The tiny benchmark flown twice: interrupted after its first job, then resumed."""
    out = tmp_path_factory.mktemp("bench") / "runs"
    cfg = tiny_config()
    first = []

    def interrupt(key: str) -> None:
        first.append(key)
        raise KeyboardInterrupt("a test's interruption after the first job")

    with pytest.raises(KeyboardInterrupt):
        bench.fly(cfg, out, log=lambda s: None, on_done=interrupt)
    (out / ".tmp-leftover").mkdir()  # what a kill during a job leaves
    messages = []
    resumed = bench.fly(cfg, out, log=messages.append)
    return cfg, out, first, resumed, messages


def test_jobs_cover_every_architecture_and_ranking():
    cfg = tiny_config()
    keys = [j.key for j in bench.jobs(cfg)]
    # the default ranking flies both; the matched one only the non-baseline (the bias is the reference)
    assert keys == ["tiny/noise_off/default/bias", "tiny/noise_off/default/rbf", "tiny/noise_off/matched/rbf"]
    assert bench.architectures(bench.load_config())[:2] == ["none", "bias"]
    assert set(bench.architectures(bench.load_config())) == set(APPROXIMATORS)


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="reference"):
        tiny_config(reference="mlp")
    with pytest.raises(ConfigError, match=r"cases\[0\].tracking"):
        tiny_config(cases=[{k: v for k, v in CASE.items() if k != "tracking"}])
    with pytest.raises(ConfigError, match="noise"):
        tiny_config(noise={False: NOISE_OFF})  # YAML's unquoted off
    with pytest.raises(ConfigError, match=r"cases\[0\].rankings"):
        tiny_config(cases=[{**CASE, "rankings": ["matched"]}])  # the default ranking must be flown


def test_case_rankings_and_noise_subsets():
    cfg = tiny_config(noise={"off": NOISE_OFF, "on": ["faults=sensor"]},
                      cases=[{**CASE, "rankings": ["default"], "noise": ["on"]}])
    assert [j.key for j in bench.jobs(cfg)] == ["tiny/noise_on/default/bias", "tiny/noise_on/default/rbf"]


def test_resume_flies_only_what_is_missing(flown):
    cfg, out, first, resumed, messages = flown
    every = [j.key for j in bench.jobs(cfg)] + [f"tiny/ideal/{a}" for a in ("bias", "rbf")]
    every.append("tiny/feasibility/margin_1")  # the re-screen at the other report margin
    assert first == every[:1]
    assert resumed["kept"] == first and resumed["flown"] == every[1:]
    assert any("1 of 6 jobs already finished" in m for m in messages)
    assert not (out / ".tmp-leftover").exists() and not list(out.glob(".tmp-*"))
    for key in every[:3]:
        assert (out / key / "metrics.json").exists() and (out / key / ".hydra" / "overrides.yaml").exists()
    # a result deleted: only that job is flown again
    victim = out / every[1]
    import shutil

    shutil.rmtree(victim)
    again = bench.fly(cfg, out, log=lambda s: None)
    assert again["flown"] == [every[1]] and len(again["kept"]) == 5


def test_failed_job_leaves_nothing(tmp_path):
    cfg = tiny_config(cases=[{**CASE, "overrides": ["controller.k2=-1"]}])
    with pytest.raises(ConfigError):
        bench.fly(cfg, tmp_path, log=lambda s: None)
    assert not (tmp_path / "tiny").exists() and not list(tmp_path.glob(".tmp-*"))


def test_architecture_without_eps_star_is_recorded(tmp_path):
    """min_learning has no output weight W for the eps* fit: its fit is recorded as not done, and the benchmark goes
    on."""
    cfg = tiny_config()
    record = bench._fly_ideal(cfg, cfg.cases[0], "min_learning", tmp_path)
    assert "output weight W" in record["not_fitted"]
    assert (tmp_path / "tiny" / "ideal" / "min_learning.json").exists()


def test_smoke_report(flown, tmp_path):
    cfg, out, _, _, _ = flown
    docs = tmp_path / "docs" / "benchmark.md"
    text = report.write_report(cfg, out, docs, tmp_path / "docs" / "figures", "hsuav-bench (test)", 1.0,
                               {"flown": ["x"], "kept": []})
    assert docs.read_text() == text
    assert "## tiny, noise off" in text and "### default gains" in text and "### matched gains" in text
    for arch in ("bias", "rbf"):
        assert f"| {arch} | loop3 |" in text  # eps* rows
    assert "ranks first on alpha_rms_deg" in text
    assert "Long case, default gains" in text
    assert "At a feasibility margin of 1° instead of 3°: 2 of 2 vehicles feasible" in text
    assert (tmp_path / "docs" / "figures" / "tiny_noise_off.png").stat().st_size > 0
    assert "cores" in text and "commit" in text
    # the matched RBF flew other gains than the default one
    ov = (out / "tiny/noise_off/matched/rbf/.hydra/overrides.yaml").read_text()
    assert "approximator.loop3.gamma_w=" in ov


def test_matched_gains_by_hand():
    """RBF, 3 centres per input at width 1: S_j(0) = exp(-|c_j|^2), |S(0)|^2 = (1 + 2 e^-2)^n. Matched to the bias
    (|S| = 1, Gamma_w 4 in step 2, 10 in step 3): Gamma_w = Gamma_bias / |S(0)|^2; eta unchanged (both c0/eta)."""
    cfg = tiny_config()
    case = cfg.cases[0]
    rbf = bench.compose_run(bench.run_overrides(cfg, case, "rbf", "off"))
    bias = bench.compose_run(bench.run_overrides(cfg, case, "bias", "off"))
    got = dict(o.split("=") for o in matched_overrides(rbf, bias))
    s2 = lambda n: (1 + 2 * math.exp(-2.0)) ** n  # noqa: E731
    assert float(got["approximator.loop3.gamma_w"]) == pytest.approx(10.0 / s2(3), rel=1e-5)
    assert float(got["approximator.loop2.gamma_w"]) == pytest.approx(4.0 / s2(3), rel=1e-5)
    assert float(got["approximator.loop1.gamma_w"]) == pytest.approx(1.0 / s2(4), rel=1e-5)
    assert not any(k.endswith(".eta") for k in got)


def test_moderate_family_as_zero_structured_errors():
    """conf/benchmark.yaml flies the moderate family as the structured family's errors at zero amplitude with
    moderate's ranges (one compiled structure for both): the same vehicles and the same flight, bit for bit."""
    from hsuav_torch import simulate

    cfg = tiny_config(seeds=[3], batch_size=2, duration_s=0.2)
    case = cfg.cases[0]
    flown = [o for o in bench.run_overrides(cfg, case, "rbf", "off") if not o.startswith("logger=")]
    assert "uncertainty=structured" in flown
    plain = [o for o in flown if not o.startswith(("uncertainty", "+uncertainty"))] + ["uncertainty=moderate"]
    a, b = simulate(bench.compose_run(flown)), simulate(bench.compose_run(plain))
    assert b.metrics["alpha_rms_deg"].abs().max() > 0
    for name in ("alpha_rms_deg", "rate_rms_deg_s", "delta3_rms_deg_s2", "n3_error_rms_deg_s2"):
        assert bool((a.metrics[name] == b.metrics[name]).all()), name
    assert bool((a.signals["x"] == b.signals["x"]).all())


def _run(arch: str, seed: int, alpha: list[float], rate: list[float]) -> dict:
    n = len(alpha)
    per_env = {"alpha_rms_deg": alpha, "rate_rms_deg_s": rate, "mu_rms_deg": [0.1] * n, "feasible": [1] * n,
               "diverged": [0] * n}
    return {"dir": Path(f"/{arch}"), "overrides": {"approximator": arch, "seed": str(seed)},
            "metrics": {"n_envs": n, "n_diverged": 0, "partial": False, "per_env": per_env, "env_ids": list(range(n))}}


def _table(runs: list[dict]) -> dict:
    metrics = ["alpha_rms_deg", "mu_rms_deg"]
    keys, groups = compare.aggregate(runs, ["approximator"])
    paired = compare.paired_differences(runs, keys, "approximator=bias")
    return {"runs": runs, "groups": groups, "paired": paired, "family": compare.holm_family(paired, metrics),
            "metrics": metrics, "missing": []}


def test_leaderboard_and_statement_on_constructed_numbers():
    rng = np.random.default_rng(0)
    base = [list(1.0 + 0.1 * rng.standard_normal(8)) for _ in range(2)]
    # mlp: 0.2 below the bias on every vehicle (significant); rbf: +-0.01 about the bias (not); none: above
    runs = []
    for s in range(2):
        runs += [_run("bias", s, base[s], [5.0] * 8),
                 _run("mlp", s, [b - 0.2 for b in base[s]], [20.0] * 8),
                 _run("rbf", s, [b + (0.01 if i % 2 else -0.011) for i, b in enumerate(base[s])], [6.0] * 8),
                 _run("none", s, [b + 0.5 for b in base[s]], [4.0] * 8)]
    board = report.leaderboard(_table(runs), "bias")
    assert [r["arch"] for r in board] == ["mlp", "rbf", "bias", "none"]
    assert board[0]["diff"]["alpha_rms_deg"]["mean"] == pytest.approx(-0.2)
    assert board[0]["chatter"] == 16 and board[1]["chatter"] == 0  # 20 deg/s above the 15 deg/s threshold
    first = report.first_place(board, "alpha_rms_deg", "bias")
    assert first["first"] == "mlp" and first["beats_reference"] and first["significant"] == ["mlp"]
    # matched: the mlp's lead gone, rbf first but not significantly below the bias
    matched_runs = [r for r in runs if r["overrides"]["approximator"] != "mlp"]
    matched_runs += [_run("mlp", s, [b + 0.3 for b in base[s]], [20.0] * 8) for s in range(2)]
    matched = report.leaderboard(_table(matched_runs), "bias")
    text = report.case_statement({"default": board, "matched": matched}, "alpha_rms_deg", "bias")
    assert text.startswith("With default gains mlp ranks first on alpha_rms_deg")
    assert "With matched gains rbf ranks first" in text and "not significant: the ranking does not survive" in text
    # nothing significant: none beats the bias
    flat = [r for r in matched_runs if r["overrides"]["approximator"] in ("bias", "rbf")]
    text = report.case_statement({"default": report.leaderboard(_table(flat), "bias")}, "alpha_rms_deg", "bias")
    assert "is not significant after Holm's correction: none beats bias" in text


def test_other_margin_counts_other_vehicles():
    """The same flights at another margin: a vehicle the re-screen finds infeasible leaves the statistics and its
    divergence is no controller failure."""
    runs = [_run("bias", 0, [1.0, 2.0, 3.0], [5.0] * 3), _run("rbf", 0, [1.0, 1.0, 9.0], [5.0] * 3)]
    runs[1]["metrics"]["per_env"]["diverged"] = [0, 0, 1]
    at_flown = report.leaderboard(_table(runs), "bias")
    assert {r["arch"]: (r["failures"], r["feasible"]) for r in at_flown} == {"bias": (0, 3), "rbf": (1, 3)}
    moved = report.with_feasibility(runs, {("0", 2): False})
    board = report.leaderboard(_table(moved), "bias")
    assert {r["arch"]: (r["failures"], r["feasible"]) for r in board} == {"bias": (0, 2), "rbf": (0, 2)}
    assert {r["arch"]: r["means"]["alpha_rms_deg"] for r in board} == {"bias": 1.5, "rbf": 1.0}
    assert runs[0]["metrics"]["per_env"]["feasible"] == [1] * 3  # the runs themselves untouched


def test_pareto_front():
    pts = [(1.0, 5.0), (2.0, 3.0), (3.0, 4.0), (4.0, 1.0), (2.5, 3.0), (float("nan"), 0.0)]
    assert report.pareto_front(pts) == [0, 1, 3]
