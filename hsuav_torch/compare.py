"""Aggregate a Hydra sweep into a comparison table and figure.

    python -m hsuav_torch.compare runs/multirun/<date>/<time> [--by KEY ...] [--complete-only] [--out DIR]

Every job directory holding a ``metrics.json`` is one run, and every point of a job's parameter grid
(``grid=...``, metrics.json's ``grid.points``) is one run with the point's values as overrides. Runs are grouped by the overridden
config values that differ between jobs (seed excluded), or by the ``--by`` keys (e.g.
``approximator`` or ``ablation``; an overridden key or a key of metrics.json's ``config``). Per group
and metric it reports mean +- std over seeds *and* environments of the per-environment values of the
valid environments - feasible (metrics.json's ``per_env.feasible``, from the feasibility screen) and not
diverged; null or non-finite values count as missing -, the number of runs, environments, infeasible
environments, controller failures (divergences of feasible environments) and partial runs (``"partial":
true``: interrupted or stopped early; pooled with the complete ones, with a warning, unless
``--complete-only`` leaves them out).
Jobs without a usable metrics.json (none, truncated, missing keys) are reported as failed, with their
error. Outputs: ``comparison.md``, ``comparison.csv``, ``comparison.png`` in ``--out`` (default: the
sweep directory). Exit status: 0, 1 when a job failed, 2 when nothing was found or a ``--by`` key
exists in no run.
"""

from __future__ import annotations

import argparse
import copy
import csv
import difflib
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .experiment.figures import plot_comparison

__all__ = ["collect", "aggregate", "available_keys", "write_outputs", "main"]

METRICS = ("alpha_rms_deg", "beta_rms_deg", "mu_rms_deg", "gamma_rms_deg", "chi_rms_deg", "V_rms",
           "alpha_max_abs_deg", "effort_rms_deg", "rate_rms_deg_s", "saturation_fraction", "delta3_rms_deg_s2",
           "n3_error_rms_deg_s2", "n3_error_ratio", "delta2_rms_deg_s", "n2_error_rms_deg_s", "n2_error_ratio")
_IGNORED = {"seed", "sim.device", "sim.progress", "hydra.launcher.n_jobs"}
_MISSING = "?"  # the label value of a --by key that a run does not have


def _overrides(job: Path) -> dict[str, str]:
    f = job / ".hydra" / "overrides.yaml"
    if not f.exists():
        return {}
    out = {}
    for item in yaml.safe_load(f.read_text()) or []:
        key, _, value = str(item).partition("=")
        out[key.lstrip("+~")] = value
    return out


def _is_count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _read_metrics(path: Path) -> tuple[dict | None, str]:
    """(metrics, "") for a usable metrics.json, else (None, why not).

    Usable: a JSON object with ``n_envs`` and ``n_diverged`` (integers >= 0), ``partial`` (bool) and
    ``per_env`` (an object of per-environment lists; a null list or null entries count as missing).
    """
    try:
        m = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        return None, f"metrics.json is not valid JSON (truncated?): {e}"
    except OSError as e:
        return None, f"metrics.json cannot be read: {e}"
    if not isinstance(m, dict):
        return None, f"metrics.json holds a {type(m).__name__}, not a JSON object"
    missing = [k for k in ("n_envs", "n_diverged", "partial", "per_env") if m.get(k) is None]
    if missing:
        return None, f"metrics.json has no value for {', '.join(missing)} (written by another version?)"
    bad = [k for k, ok in (("n_envs", _is_count(m["n_envs"])), ("n_diverged", _is_count(m["n_diverged"])),
                           ("partial", isinstance(m["partial"], bool)), ("per_env", isinstance(m["per_env"], dict)))
           if not ok]
    if isinstance(m["per_env"], dict):
        bad += [f"per_env.{k}" for k, v in m["per_env"].items()
                if not (v is None or isinstance(v, list) and all(x is None or isinstance(x, (int, float)) for x in v))]
    if bad:
        return None, (f"metrics.json has values of the wrong type for {', '.join(bad)} (expected n_envs, "
                      "n_diverged: integers >= 0, partial: true/false, per_env: lists of numbers or null)")
    return m, ""


def collect(sweep: Path) -> tuple[list[dict], list[dict]]:
    """(runs, failures) under ``sweep``: each run has ``dir``, ``overrides`` and ``metrics``; failures
    have ``dir``, ``overrides`` and ``error`` (why its metrics.json is unusable, the job's error.txt, or
    the tail of its log)."""
    runs, failures = [], []
    for hydra_dir in sorted(sweep.rglob(".hydra")):
        job = hydra_dir.parent
        ov = _overrides(job)
        m = job / "metrics.json"
        if m.exists():
            metrics, error = _read_metrics(m)
            if metrics is not None:
                runs += _grid_points(job, ov, metrics)
            else:
                failures.append({"dir": job, "overrides": ov, "error": error})
        else:
            err = job / "error.txt"
            logs = sorted(job.glob("*.log"))
            text = err.read_text() if err.exists() else (logs[0].read_text()[-2000:] if logs else "no metrics.json")
            failures.append({"dir": job, "overrides": ov, "error": text.strip().splitlines()[-1] if text.strip() else ""})
    return runs, failures


def _grid_points(job: Path, overrides: dict[str, str], metrics: dict) -> list[dict]:
    """The runs of one job: the job itself, or one run per point of its parameter grid (metrics.json's
    ``grid.points``), with the point's values as overrides and in its config, as if each point were a job."""
    grid = metrics.get("grid")
    if not isinstance(grid, dict) or not isinstance(grid.get("points"), list):
        return [{"dir": job, "overrides": overrides, "metrics": metrics}]
    runs = []
    for point in grid["points"]:
        values = point.get("values") or {}
        config = copy.deepcopy(metrics.get("config") or {})
        for key, value in values.items():
            node = config
            *path, name = key.split(".")
            for part in path:
                node = node.setdefault(part, {})
            node[name] = value
        ov = {k: v for k, v in overrides.items() if not k.startswith("grid.")}
        ov.update({k: f"{v:g}" for k, v in values.items()})
        runs.append({"dir": job, "overrides": ov, "grid_point": point.get("label"),
                     "metrics": {**point, "config": config, "seed": metrics.get("seed")}})
    return runs


def _config_keys(node: Any, prefix: str = "") -> set[str]:
    """Dotted paths of every node of a nested config dict (groups and leaves)."""
    if not isinstance(node, dict):
        return set()
    out = set()
    for k, v in node.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        out |= {key, *_config_keys(v, key)}
    return out


def available_keys(runs: list[dict]) -> list[str]:
    """Every key ``--by`` can group ``runs`` by: the overridden keys and the keys of metrics.json's ``config``."""
    return sorted({k for r in runs for k in (*r["overrides"], *_config_keys(r["metrics"].get("config")))})


def _group_keys(runs: list[dict], by: list[str] | None) -> list[str]:
    if by:
        return by
    keys = sorted({k for r in runs for k in r["overrides"]} - _IGNORED)
    return [k for k in keys if len({r["overrides"].get(k) for r in runs}) > 1] or keys[:1]


def _flags(per_env: dict, name: str, n: int, default: bool) -> list[bool]:
    """A per-environment 0/1 list of metrics.json as bools (``default`` where absent: files before the screen)."""
    vals = per_env.get(name)
    if not isinstance(vals, list):
        return [default] * n
    return [bool(v) if isinstance(v, (int, float)) else default for v in vals] + [default] * (n - len(vals))


def _valid_values(vals: Any, valid: list[bool]) -> list[float]:
    """The finite entries of a per-environment list whose environment is valid (feasible and not diverged)."""
    if not isinstance(vals, list):
        return []
    return [float(v) for i, v in enumerate(vals)
            if isinstance(v, (int, float)) and math.isfinite(v) and (i >= len(valid) or valid[i])]


def aggregate(runs: list[dict], by: list[str] | None = None) -> tuple[list[str], dict[str, dict]]:
    """(group keys, {group label: {"runs", "n_envs", "n_infeasible", "n_failures", "partial", metric: per-env array}}).

    ``n_failures`` counts the divergences of feasible environments, ``partial`` the group's partial runs; a metric's
    array holds the finite values of the valid environments (feasible, not diverged) of every run of the group
    (null entries left out).
    """
    keys = _group_keys(runs, by)
    groups: dict[str, dict] = {}
    for r in runs:
        label = ", ".join(f"{k}={r['overrides'].get(k, _config_value(r['metrics'], k))}" for k in keys) or "all"
        g = groups.setdefault(label, {"runs": 0, "n_envs": 0, "n_infeasible": 0, "n_failures": 0, "partial": 0,
                                      **{m: [] for m in METRICS}})
        m = r["metrics"]
        per_env = m["per_env"]
        n = m["n_envs"]
        diverged, feasible = _flags(per_env, "diverged", n, False), _flags(per_env, "feasible", n, True)
        g["runs"] += 1
        g["n_envs"] += n
        g["n_infeasible"] += sum(not f for f in feasible)
        g["n_failures"] += sum(d and f for d, f in zip(diverged, feasible))
        g["partial"] += int(m["partial"])
        valid = [f and not d for d, f in zip(diverged, feasible)]
        for name in METRICS:
            g[name].extend(_valid_values(per_env.get(name), valid))
    for g in groups.values():
        for name in METRICS:
            g[name] = np.asarray(g[name], dtype=float)
    return keys, groups


def _config_value(metrics: dict, key: str) -> str:
    node = metrics.get("config")
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return _MISSING
        node = node[part]
    return str(node.get("name", node) if isinstance(node, dict) else node)


def _fmt(v: np.ndarray) -> str:
    if v.size == 0:
        return "n/a"
    return f"{v.mean():.4g} ± {v.std():.2g}"


def _job(r: dict) -> str:
    point = f", grid point {r['grid_point']}" if r.get("grid_point") else ""
    return f"`{r['dir'].name}`{point} ({' '.join(f'{k}={v}' for k, v in r['overrides'].items())})"


def _partial_note(m: dict) -> str:
    how = "interrupted" if m.get("interrupted") else "stopped early"
    t = m.get("t_end_s")
    return f"{how} at t = {t:.4g} s" if isinstance(t, (int, float)) and not isinstance(t, bool) else how


def write_outputs(keys: list[str], groups: dict[str, dict], failures: list[dict], out: Path,
                  partial: list[dict] | None = None, partial_left_out: bool = False) -> str:
    """Write comparison.md, comparison.csv and comparison.png; returns the markdown.

    ``partial`` lists the partial runs (named in the markdown), ``partial_left_out`` says whether
    ``groups`` was aggregated without them (``--complete-only``) or with them.
    """
    out.mkdir(parents=True, exist_ok=True)
    shown = [m for m in METRICS if any(g[m].size for g in groups.values())]
    head = ["group", "runs", "envs", "infeasible", "failures", "partial", *shown]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows = []
    for label, g in groups.items():
        counts = [g["runs"], g["n_envs"], g["n_infeasible"], g["n_failures"], g["partial"]]
        lines.append("| " + " | ".join([label, *map(str, counts), *(_fmt(g[m]) for m in shown)]) + " |")
        rows.append([label, *counts,
                     *(x for m in shown for x in ((g[m].mean(), g[m].std()) if g[m].size else (math.nan, math.nan)))])
    scope = "complete runs only" if partial_left_out else "partial runs included"
    md = [f"Grouped by: {', '.join(keys) or '-'}; mean ± std over seeds and environments (valid environments: "
          f"feasible and not diverged; {scope}). infeasible: vehicles the feasibility screen found untrimmable over "
          "the scenario's commands; failures: controller failures, divergences of feasible vehicles.", "", *lines]
    if partial:
        title = "left out of the statistics" if partial_left_out else "pooled in the statistics above"
        md += ["", f"Partial runs ({len(partial)}, {title}):", ""]
        md += [f"- {_job(r)}: {_partial_note(r['metrics'])}" for r in partial]
    if failures:
        md += ["", f"Failed jobs ({len(failures)}):", ""]
        md += [f"- {_job(f)}: {f['error']}" for f in failures]
    text = "\n".join(md) + "\n"
    (out / "comparison.md").write_text(text)
    with open(out / "comparison.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["group", "runs", "envs", "infeasible", "failures", "partial",
                    *(f"{m}_{s}" for m in shown for s in ("mean", "std"))])
        w.writerows(rows)
    box = [m for m in ("alpha_rms_deg", "beta_rms_deg", "mu_rms_deg", "gamma_rms_deg", "effort_rms_deg") if m in shown]
    if box:
        plot_comparison({k: {m: g[m] for m in box} for k, g in groups.items()}, box, out / "comparison.png",
                        title="per-environment metrics over seeds and environments")
    return text


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (1 when a job failed, 2 when nothing was found
    or a ``--by`` key exists in no run)."""
    p = argparse.ArgumentParser(prog="python -m hsuav_torch.compare", description=__doc__.split("\n\n")[0])
    p.add_argument("sweep", type=Path, help="a multirun directory, e.g. runs/multirun/2026-12-14/12-00-00")
    p.add_argument("--by", nargs="*", help="config keys to group by (default: the swept keys except seed)")
    p.add_argument("--complete-only", action="store_true",
                   help="leave partial runs (interrupted or stopped early) out of the statistics")
    p.add_argument("--out", type=Path, help="output directory (default: the sweep directory)")
    a = p.parse_args(argv)
    if not a.sweep.is_dir():
        print(f"compare: {a.sweep} is not a directory", file=sys.stderr)
        return 2
    runs, failures = collect(a.sweep)
    for f in failures:
        print(f"compare: failed job {f['dir'].relative_to(a.sweep)}: {f['error']}", file=sys.stderr)
    if not runs:
        print(f"compare: no metrics.json under {a.sweep} ({len(failures)} failed jobs)", file=sys.stderr)
        return 2
    known = available_keys(runs)
    unknown = [k for k in a.by or [] if k not in known]
    if unknown:
        hints = {k: difflib.get_close_matches(k, known, n=3) for k in unknown}
        close = "; ".join(f"{k}: did you mean {', '.join(v)}?" for k, v in hints.items() if v)
        print(f"compare: --by {', '.join(unknown)}: no run has {'this key' if len(unknown) == 1 else 'these keys'}"
              f"{f' ({close})' if close else ''}. Available keys (overridden, or in metrics.json's config): "
              f"{', '.join(known)}", file=sys.stderr)
        return 2
    partial = [r for r in runs if r["metrics"]["partial"]]
    if partial:
        what = ("left out (--complete-only)" if a.complete_only
                else "pooled with the complete runs (--complete-only leaves them out)")
        print(f"compare: warning: {len(partial)} partial run(s) (interrupted or stopped early), {what}: "
              f"{', '.join(str(r['dir'].relative_to(a.sweep)) for r in partial)}", file=sys.stderr)
    used = [r for r in runs if not (a.complete_only and r["metrics"]["partial"])]
    if not used:
        print(f"compare: no complete run under {a.sweep} ({len(partial)} partial, {len(failures)} failed)",
              file=sys.stderr)
        return 2
    keys, groups = aggregate(used, a.by)
    print(write_outputs(keys, groups, failures, a.out or a.sweep, partial, a.complete_only))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
