"""docs/benchmark.md from the benchmark's runs (:mod:`~hsuav_torch.experiment.benchmark`): per case a leaderboard per
ranking on the declared primary metrics, the paired differences against the reference with Holm-corrected intervals
(:mod:`hsuav_torch.compare`'s functions), eps* and the excitation beside RMS(N - Delta), the ultimate bound and the
time outside Omega of the long cases, a Pareto figure (tracking error against surface rate) and a statement computed
from the numbers: which architecture ranks first, whether it beats the reference significantly and whether that
survives gain matching.
"""

from __future__ import annotations

import datetime
import json
import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .. import compare
from .benchmark import (BenchmarkConfig, Case, Job, Ranking, architectures, case_rankings, jobs, margin_jobs,
                        margin_path, noise_settings, run_overrides)
from .outputs import write_atomic

__all__ = ["ALPHA", "with_feasibility", "ranking_table", "leaderboard", "first_place", "case_statement",
           "pareto_front", "machine", "write_report"]

ALPHA = 0.05  # family-wise error rate of the Holm-corrected comparisons


def _job_dir(out: Path, cfg: BenchmarkConfig, case: Case, noise: str, ranking: Ranking, arch: str) -> Path:
    """A ranking's run of ``arch``: its own job, or for a baseline outside the default ranking the default job."""
    if ranking.kind != "default" and arch in cfg.baselines:
        ranking = cfg.rankings[0]
    return out / Job(case, noise, ranking, arch).key


def with_feasibility(runs: Sequence[dict], feasible: Mapping[tuple[str, int], bool]) -> list[dict]:
    """Copies of ``runs`` (:func:`hsuav_torch.compare.collect`) whose ``per_env.feasible`` is ``feasible[(seed,
    environment index)]`` (a vehicle not in it keeps its flag): the same flights counted at another margin."""
    out = []
    for r in runs:
        m = r["metrics"]
        seed = compare.run_seed(r)
        ids = m.get("env_ids") or list(range(m["n_envs"]))
        old = m["per_env"].get("feasible") or [1.0] * m["n_envs"]
        flags = [float(feasible.get((seed, int(e)), bool(f))) for e, f in zip(ids, old)]
        out.append({**r, "metrics": {**m, "per_env": {**m["per_env"], "feasible": flags}}})
    return out


def ranking_table(out: Path, cfg: BenchmarkConfig, case: Case, noise: str, ranking: Ranking,
                  feasible: Mapping[tuple[str, int], bool] | None = None) -> dict:
    """The runs of one case x noise x ranking, aggregated by architecture: ``{"runs", "groups", "paired",
    "family", "metrics", "missing"}`` (compare's :func:`~hsuav_torch.compare.aggregate`,
    :func:`~hsuav_torch.compare.paired_differences` against ``approximator=<reference>`` and
    :func:`~hsuav_torch.compare.holm_family` over every architecture x the case's primary metrics); with
    ``feasible`` (:func:`with_feasibility`), counted with those vehicles feasible."""
    runs, missing = [], []
    for arch in architectures(cfg):
        d = _job_dir(out, cfg, case, noise, ranking, arch)
        found, _ = compare.collect(d) if d.is_dir() else ([], [])
        runs += found
        if not found:
            missing.append(arch)
    if feasible is not None:
        runs = with_feasibility(runs, feasible)
    metrics = [case.tracking, *cfg.primary]
    if not runs:
        return {"runs": [], "groups": {}, "paired": None, "family": {}, "metrics": metrics, "missing": missing}
    keys, groups = compare.aggregate(runs, ["approximator"])
    reference = f"approximator={cfg.reference}"
    paired = (compare.paired_differences(runs, keys, reference)
              if not compare.baseline_error(reference, keys, groups) else None)
    # round-off metrics (every value ~0, e.g. the bank error of a flight without bank commands) carry no test
    tested = [m for m in metrics if m not in compare.round_off_metrics(groups, metrics)]
    family = compare.holm_family(paired, tested, ALPHA) if paired is not None else {}
    return {"runs": runs, "groups": groups, "paired": paired, "family": family, "metrics": metrics,
            "missing": missing}


def leaderboard(table: Mapping[str, Any], reference: str) -> list[dict]:
    """One row per architecture, sorted by the table's first metric (its mean over the valid vehicles; NaN last):
    ``{"arch", "means" {metric: mean}, "feasible", "failures", "chatter", "valid", "diff" {metric: {"mean",
    "half_width" (Holm level), "p_holm"}}}``; the reference's ``diff`` is empty."""
    rows = []
    comparisons = {c["group"]: c for c in (table["paired"] or {"comparisons": []})["comparisons"]}
    for label, g in table["groups"].items():
        arch = g["values"]["approximator"]
        means = {m: float(g[m].mean()) if g[m].size else math.nan for m in table["metrics"]}
        diff = {}
        c = comparisons.get(label)
        for m in table["metrics"]:
            s = c["metrics"].get(m) if c is not None else None
            h = table["family"].get((label, m))
            if s is not None and h is not None:
                diff[m] = {"mean": s["mean_diff"], "half_width": h["half_width"], "p_holm": h["p_holm"]}
        rows.append({"arch": arch, "means": means, "feasible": g["n_envs"] - g["n_infeasible"],
                     "failures": g["n_failures"], "chatter": g["n_chatter"], "valid": int(g["rate_rms_deg_s"].size),
                     "diff": diff})
    first = table["metrics"][0]
    return sorted(rows, key=lambda r: (not math.isfinite(r["means"][first]), r["means"][first], r["arch"]))


def first_place(rows: Sequence[dict], metric: str, reference: str) -> dict:
    """Who ranks first on ``metric`` among ``rows`` (:func:`leaderboard`, sorted) and what the paired test says:
    ``{"first", "beats_reference" (its paired difference below zero and Holm-significant at ALPHA), "diff" (its
    difference from the reference, or None for the reference itself), "significant" (every architecture that beats
    the reference significantly)}``."""
    ranked = [r for r in rows if math.isfinite(r["means"].get(metric, math.nan))]
    if not ranked:
        return {"first": None, "beats_reference": False, "diff": None, "significant": []}

    def beats(r: dict) -> bool:
        d = r["diff"].get(metric)
        return r["arch"] != reference and d is not None and d["mean"] < 0 and d["p_holm"] < ALPHA

    best = ranked[0]
    return {"first": best["arch"], "beats_reference": beats(best), "diff": best["diff"].get(metric),
            "significant": [r["arch"] for r in ranked if beats(r)]}


def _diff_text(d: dict | None) -> str:
    if d is None:
        return "n/a"
    return f"{d['mean']:+.3g} ± {d['half_width']:.2g} (Holm p = {d['p_holm']:.2g})"


def case_statement(rankings: Mapping[str, Sequence[dict]], metric: str, reference: str) -> str:
    """The plain statement of a case, from its leaderboards (ranking name -> :func:`leaderboard` rows; the first is
    the default gains'): which architecture ranks first on ``metric``, whether it beats ``reference`` with a
    Holm-significant paired difference, and, for every other ranking, whether that survives (the same architecture
    first and still significantly below the reference) - or that none beats the reference."""
    names = list(rankings)
    base = first_place(rankings[names[0]], metric, reference)
    if base["first"] is None:
        return f"No architecture has a value of {metric} in this case."
    rows = {r["arch"]: r for r in rankings[names[0]]}
    mean = rows[base["first"]]["means"][metric]
    if base["first"] == reference:
        text = (f"With {names[0]} gains the reference {reference} ranks first on {metric} ({mean:.4g}): no "
                "architecture beats it.")
    elif base["beats_reference"]:
        text = (f"With {names[0]} gains {base['first']} ranks first on {metric} ({mean:.4g}), below {reference} by "
                f"{_diff_text(base['diff'])}.")
    else:
        text = (f"With {names[0]} gains {base['first']} ranks first on {metric} ({mean:.4g}), but its difference "
                f"from {reference}, {_diff_text(base['diff'])}, is not significant after Holm's correction")
        others = [a for a in base["significant"]]
        text += (f"; {', '.join(others)} beat{'s' if len(others) == 1 else ''} {reference} significantly."
                 if others else f": none beats {reference}.")
    for name in names[1:]:
        other = first_place(rankings[name], metric, reference)
        if other["first"] is None:
            text += f" The {name} ranking has no value of {metric}."
            continue
        m = {r["arch"]: r for r in rankings[name]}[other["first"]]["means"][metric]
        kept = other["first"] == base["first"] and other["beats_reference"] == base["beats_reference"]
        verdict = "survives" if kept else "does not survive"
        if other["first"] == reference:
            detail = f"{reference} ranks first ({m:.4g}): none beats it"
        elif other["beats_reference"]:
            detail = f"{other['first']} ranks first ({m:.4g}), below {reference} by {_diff_text(other['diff'])}"
        else:
            detail = (f"{other['first']} ranks first ({m:.4g}), {_diff_text(other['diff'])} from {reference}, "
                      "not significant")
        text += f" With {name} gains {detail}: the ranking {verdict}."
    return text


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the non-dominated points (x, y), both lower-is-better, sorted by x: no other point is at most as
    large in both and smaller in one."""
    idx = [i for i, (x, y) in enumerate(points) if math.isfinite(x) and math.isfinite(y)]
    front = [i for i in idx if not any(points[j][0] <= points[i][0] and points[j][1] <= points[i][1]
                                       and points[j] != points[i] for j in idx)]
    return sorted(front, key=lambda i: points[i])


def _pareto_figure(path: Path, title: str, boards: Mapping[str, Sequence[dict]], metric: str) -> None:
    """Tracking error (``metric``) against surface-rate RMS per architecture and ranking, the Pareto front of each
    ranking joined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    for (name, rows), marker in zip(boards.items(), "os^dv"):
        pts = [(r["means"].get("rate_rms_deg_s", math.nan), r["means"][metric]) for r in rows]
        sc = ax.scatter([p[0] for p in pts], [p[1] for p in pts], marker=marker, label=f"{name} gains")
        for r, (x, y) in zip(rows, pts):
            if math.isfinite(x) and math.isfinite(y):
                ax.annotate(r["arch"], (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
        front = pareto_front(pts)
        ax.plot([pts[i][0] for i in front], [pts[i][1] for i in front], "--", color=sc.get_facecolor()[0], lw=0.8)
    ax.set_xlabel("surface-rate RMS [deg/s] (mean over valid vehicles)")
    ax.set_ylabel(f"{metric} (mean over valid vehicles)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def machine() -> str:
    """The CPU model and the number of cores, as this machine reports them."""
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        import platform

        model = platform.processor() or model
    return f"{model}, {os.cpu_count()} cores"


def _num(x: float, digits: int = 4) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}g}"


def _board_markdown(rows: Sequence[dict], metrics: Sequence[str], reference: str) -> list[str]:
    head = ["rank", "architecture", *metrics, "failures / feasible", "chatter / valid",
            *(f"Δ{m} vs {reference} (Holm)" for m in metrics)]
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, r in enumerate(rows, 1):
        md.append("| " + " | ".join([str(i), r["arch"], *(_num(r["means"][m]) for m in metrics),
                                     f"{r['failures']}/{r['feasible']}", f"{r['chatter']}/{r['valid']}",
                                     *(_diff_text(r["diff"].get(m)) if r["arch"] != reference else "reference"
                                       for m in metrics)]) + " |")
    return md


def _ideal_markdown(out: Path, cfg: BenchmarkConfig, case: Case, board: Sequence[dict]) -> list[str]:
    """eps*, the eager run's RMS(N - Delta) and the excitation per architecture and step, beside the grid run's
    RMS(N3 - Delta3) / RMS(Delta3)."""
    grid_ratio = {r["arch"]: r["means"].get("n3_error_ratio", math.nan) for r in board}
    md = ["| architecture | step | fit | ε*/RMS(Δ) | RMS(N−Δ)/RMS(Δ), ε* run | RMS(N3−Δ3)/RMS(Δ3), grid run "
          "(noise off) | λ_min(mean S Sᵀ), median | RMS(Δ) |", "|---|---|---|---|---|---|---|---|"]
    for arch in architectures(cfg):
        f = out / case.name / "ideal" / f"{arch}.json"
        if not f.exists():
            md.append(f"| {arch} | - | not fitted | | | | | |")
            continue
        rec = json.loads(f.read_text())
        if "not_fitted" in rec:
            md.append(f"| {arch} | - | not fitted: {rec['not_fitted']} | | | | | |")
            continue
        for loop in ("loop2", "loop3"):
            r = rec.get(loop)
            if r is None:
                continue
            md.append(f"| {arch} | {loop} | {r['fit']} | {_num(r['ratio'], 3)} | {_num(r['adaptive_ratio'], 3)} | "
                      f"{_num(grid_ratio.get(arch), 3) if loop == 'loop3' else ''} | "
                      f"{_num(r['lambda_min_median'], 3)} | {_num(r['delta_rms_all'], 3)} |")
    return md


def _long_markdown(table: Mapping[str, Any], reference: str) -> list[str]:
    """The ultimate-bound estimate (per_env ``lyapunov_bound``, the valid vehicles where the fit found a decay) and
    the fraction of the run each step's inputs spent outside Omega."""
    md = ["| architecture | vehicles with a bound | ultimate bound C/κ, median | V over the second half, max (median) "
          "| outside Ω loop1 | loop2 | loop3 |", "|---|---|---|---|---|---|---|"]
    per_arch: dict[str, dict[str, list[float]]] = {}
    for r in table["runs"]:
        arch = r["overrides"].get("approximator", "?")
        m = r["metrics"]
        valid = [bool(f) and not d for f, d in zip(m["per_env"].get("feasible", [1] * m["n_envs"]),
                                                   m["per_env"].get("diverged", [0] * m["n_envs"]))]
        acc = per_arch.setdefault(arch, {"bound": [], "tail": [], "valid": []})
        for key, name in (("lyapunov_bound", "bound"), ("lyapunov_tail_max", "tail")):
            vals = m["per_env"].get(key) or []
            acc[name] += [v for v, ok in zip(vals, valid) if ok and v is not None and math.isfinite(v)]
        acc["valid"].append(sum(valid))
    for label, g in table["groups"].items():
        arch = g["values"]["approximator"]
        acc = per_arch.get(arch, {"bound": [], "tail": [], "valid": [0]})
        omega = [_num(float(g[f"outside_omega_{loop}"].mean()), 3) if g[f"outside_omega_{loop}"].size else "n/a"
                 for loop in ("loop1", "loop2", "loop3")]
        md.append(f"| {arch} | {len(acc['bound'])}/{sum(acc['valid'])} | "
                  f"{_num(float(np.median(acc['bound'])) if acc['bound'] else math.nan, 3)} | "
                  f"{_num(float(np.median(acc['tail'])) if acc['tail'] else math.nan, 3)} | {' | '.join(omega)} |")
    return md


def _margins_markdown(out: Path, cfg: BenchmarkConfig, case: Case, noise: str) -> list[str]:
    """The case's conclusion at each other margin of the config: the same flights, the vehicles that margin's screen
    keeps."""
    md = []
    for c, margin in margin_jobs(cfg):
        f = margin_path(out, c, margin)
        if c != case or not f.exists():
            continue
        rec = json.loads(f.read_text())
        feasible = {(str(s), int(e)): bool(ok) for s, e, ok in zip(rec["seed"], rec["env_id"], rec["feasible"])}
        tables = {r.name: ranking_table(out, cfg, case, noise, r, feasible) for r in case_rankings(cfg, case)}
        boards = {name: leaderboard(t, cfg.reference) for name, t in tables.items()}
        default = boards[cfg.rankings[0].name]
        md += ["", f"At a feasibility margin of {margin:g}° instead of {cfg.margin_deg:g}°: {sum(rec['feasible'])} "
               f"of {len(rec['feasible'])} vehicles feasible; controller failures / feasible vehicles "
               f"({cfg.rankings[0].name} gains): "
               + ", ".join(f"{r['arch']} {r['failures']}/{r['feasible']}" for r in default) + ". "
               f"*{case_statement(boards, case.tracking, cfg.reference)}*"]
    return md


def _compiles(out: Path, cfg: BenchmarkConfig) -> dict[str, int]:
    """How each finished job's fast path ran (metrics.json's ``compile.how``: compiled, loaded, eager), counted."""
    counts: dict[str, int] = {}
    for job in jobs(cfg):
        f = out / job.key / "metrics.json"
        if f.exists():
            how = (json.loads(f.read_text()).get("compile") or {}).get("how", "?")
            counts[how] = counts.get(how, 0) + 1
    return counts


def write_report(cfg: BenchmarkConfig, out: Path, docs: Path, figures: Path, command: str, wall_s: float,
                 done: Mapping[str, Sequence[str]]) -> str:
    """Write ``docs`` (markdown) and the Pareto figures into ``figures`` from the runs under ``out``; returns the
    markdown."""
    from .provenance import provenance

    prov = provenance()
    archs = architectures(cfg)
    md = ["# Architecture benchmark", "",
          f"Written by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, commit "
          f"{prov['git_commit']}{' (uncommitted changes)' if prov['git_dirty'] else ''}, on {machine()}; "
          f"{len(done['flown'])} jobs flown in {wall_s:.0f} s, {len(done['kept'])} kept from an earlier run "
          f"(fast path of the grid runs: {', '.join(f'{n} {k}' for k, n in sorted(_compiles(out, cfg).items()))}). "
          "Every number below is computed from the runs under "
          f"`{out}`; the set was declared beforehand in `hsuav_torch/conf/benchmark.yaml`.", "",
          "## What is flown", "",
          f"Architectures (the approximator registry read at run time): {', '.join(archs)}; baselines "
          f"{', '.join(cfg.baselines)}, paired differences against `{cfg.reference}`. Each job is one batched grid run "
          f"over seeds {list(cfg.seeds)} × {cfg.batch_size} environments per seed ({len(cfg.seeds) * cfg.batch_size} "
          f"vehicles, each drawing its own uncertainty, sensor noise and initial weights), {cfg.dtype}, feasibility "
          f"margin {cfg.margin_deg:g}° of surface travel (`sim.feasibility.margin_deg`). Noise settings: "
          + "; ".join(f"`{k}`: `{' '.join(v)}`" for k, v in cfg.noise.items()) + ".", "",
          "Rankings: " + "; ".join(f"`{r.name}` ({r.kind}{': ' + ' '.join(r.overrides) if r.overrides else ''})"
                                   for r in cfg.rankings)
          + ". Matched gains: every adaptation gain of a step scaled so that Γ_w |S(0)|² equals the reference's "
          "Γ_w |S(0)|² at the scaled inputs' centre (the trim), and the robust term's gain there set to the "
          "reference's through η (`hsuav_torch/experiment/benchmark_gains.py`); an architecture without an output "
          "linear in W keeps its adaptation gains. The baselines' runs are the same in every ranking.", "",
          f"Primary metrics, declared before the runs: the case's tracking metric (which ranks), "
          f"{', '.join(cfg.primary)}, controller failures (divergences of feasible vehicles) and the chattering "
          f"vehicles (surface-rate RMS above {compare.CHATTER_RATE_DEG_S:g} °/s). A metric's value is its mean over "
          "the valid vehicles (feasible, not diverged). Paired differences: architecture − reference over the same "
          "vehicles; ± is the half-width at the contrast's Holm level and p its Holm-adjusted p-value, the family "
          "being every architecture × primary metric of the table (family-wise error rate "
          f"{ALPHA:g}). n3_error_ratio = RMS(N3 − Δ3)/RMS(Δ3) (1: no better than N = 0).", "",
          "| case | family | scenario | vehicle | duration | ranks by | why |", "|---|---|---|---|---|---|---|"]
    md += [f"| {c.name} | {c.family} | {c.scenario} | {c.vehicle} | {c.duration_s:g} s | {c.tracking} | {c.reason} |"
           for c in cfg.cases]
    statements = []
    for case in cfg.cases:
        for noise in noise_settings(cfg, case):
            title = f"{case.name}, noise {noise}"
            tables = {r.name: ranking_table(out, cfg, case, noise, r) for r in case_rankings(cfg, case)}
            boards = {name: leaderboard(t, cfg.reference) for name, t in tables.items()}
            statement = case_statement(boards, case.tracking, cfg.reference)
            statements.append((title, statement))
            md += ["", f"## {title}", "", f"Overrides: `{' '.join(run_overrides(cfg, case, '<arch>', noise))}`.", "",
                   f"**{statement}**"]
            for name, t in tables.items():
                md += ["", f"### {name} gains", ""]
                if t["missing"]:
                    md += [f"Not flown yet: {', '.join(t['missing'])}.", ""]
                md += _board_markdown(boards[name], t["metrics"], cfg.reference)
            fig = figures / f"{case.name}_noise_{noise}.png"
            if any(boards.values()):
                _pareto_figure(fig, title, boards, case.tracking)
                md += ["", f"![Pareto: {title}]({os.path.relpath(fig, docs.parent)})", "",
                       f"Tracking error ({case.tracking}) against surface-rate RMS, each ranking's Pareto front "
                       "dashed."]
            if case.ideal and noise == noise_settings(cfg, case)[0]:
                md += ["", "Ideal approximation error (fitted offline to Δ along an eager run: seed "
                       f"{cfg.ideal_error['seed']}, {cfg.ideal_error['batch_size']} vehicles, the first "
                       f"{min(cfg.ideal_error['duration_s'], case.duration_s):g} s, default gains, noise off; "
                       "linear: least squares on the regressor, the global optimum; nonlinear: L-BFGS on every adapted "
                       "weight, a bound from above) beside what the adaptive law reached:", ""]
                md += _ideal_markdown(out, cfg, case, boards[cfg.rankings[0].name])
            md += _margins_markdown(out, cfg, case, noise)
            if case.long:
                for name, t in tables.items():
                    md += ["", f"Long case, {name} gains: the ultimate bound fitted to the composite Lyapunov "
                           "value over the run's second half (V̇ ≤ −κV + C; none where no decay is found) and "
                           "the fraction of the run each step's inputs spent outside Ω = [−1, 1]ⁿ (mean over "
                           "valid vehicles):", ""]
                    md += _long_markdown(t, cfg.reference)
    md += ["", "## Statements", "", "| case | statement |", "|---|---|"]
    md += [f"| {t} | {s} |" for t, s in statements]
    text = "\n".join(md) + "\n"
    docs.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(docs, lambda tmp: tmp.write_text(text))
    return text
