"""Aggregate a Hydra sweep into a comparison table and figure.

    python -m hsuav_torch.compare runs/multirun/<date>/<time> [--by KEY ...] [--out DIR]

Every job directory holding a ``metrics.json`` is one run. Runs are grouped by the overridden
config values that differ between jobs (seed excluded), or by the ``--by`` keys (e.g.
``approximator`` or ``ablation``). Per group and metric it reports mean +- std over seeds *and*
environments of the per-environment values of the valid (non-diverged) environments, the number of
runs, environments and diverged environments. Jobs without metrics.json are reported as failed,
with their error. Outputs: ``comparison.md``, ``comparison.csv``, ``comparison.png`` in ``--out``
(default: the sweep directory).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np
import yaml

from .experiment.figures import plot_comparison

__all__ = ["collect", "aggregate", "main"]

METRICS = ("alpha_rms_deg", "beta_rms_deg", "mu_rms_deg", "gamma_rms_deg", "chi_rms_deg", "V_rms",
           "alpha_max_abs_deg", "effort_rms_deg", "rate_rms_deg_s", "saturation_fraction")
_IGNORED = {"seed", "sim.device", "sim.progress", "hydra.launcher.n_jobs"}


def _overrides(job: Path) -> dict[str, str]:
    f = job / ".hydra" / "overrides.yaml"
    if not f.exists():
        return {}
    out = {}
    for item in yaml.safe_load(f.read_text()) or []:
        key, _, value = str(item).partition("=")
        out[key.lstrip("+~")] = value
    return out


def collect(sweep: Path) -> tuple[list[dict], list[dict]]:
    """(runs, failures) under ``sweep``: each run has ``dir``, ``overrides`` and ``metrics``; failures
    have ``dir``, ``overrides`` and ``error`` (the job's error.txt, or the tail of its log)."""
    runs, failures = [], []
    for hydra_dir in sorted(sweep.rglob(".hydra")):
        job = hydra_dir.parent
        ov = _overrides(job)
        m = job / "metrics.json"
        if m.exists():
            runs.append({"dir": job, "overrides": ov, "metrics": json.loads(m.read_text())})
        else:
            err = job / "error.txt"
            logs = sorted(job.glob("*.log"))
            text = err.read_text() if err.exists() else (logs[0].read_text()[-2000:] if logs else "no metrics.json")
            failures.append({"dir": job, "overrides": ov, "error": text.strip().splitlines()[-1] if text.strip() else ""})
    return runs, failures


def _group_keys(runs: list[dict], by: list[str] | None) -> list[str]:
    if by:
        return by
    keys = sorted({k for r in runs for k in r["overrides"]} - _IGNORED)
    return [k for k in keys if len({r["overrides"].get(k) for r in runs}) > 1] or keys[:1]


def aggregate(runs: list[dict], by: list[str] | None = None) -> tuple[list[str], dict[str, dict]]:
    """(group keys, {group label: {"runs", "n_envs", "n_diverged", "partial", metric: per-env array}})."""
    keys = _group_keys(runs, by)
    groups: dict[str, dict] = {}
    for r in runs:
        label = ", ".join(f"{k}={r['overrides'].get(k, _config_value(r['metrics'], k))}" for k in keys) or "all"
        g = groups.setdefault(label, {"runs": 0, "n_envs": 0, "n_diverged": 0, "partial": 0,
                                      **{m: [] for m in METRICS}})
        m = r["metrics"]
        g["runs"] += 1
        g["n_envs"] += m["n_envs"]
        g["n_diverged"] += m["n_diverged"]
        g["partial"] += int(m["partial"])
        per_env = m.get("per_env", {})
        valid = [not (d or 0) for d in per_env.get("diverged", [])]
        for name in METRICS:
            vals = per_env.get(name)
            if vals is not None:
                g[name].extend(v for v, ok in zip(vals, valid) if ok and v is not None)
    for g in groups.values():
        for name in METRICS:
            g[name] = np.asarray(g[name], dtype=float)
    return keys, groups


def _config_value(metrics: dict, key: str) -> str:
    node = metrics.get("config", {})
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return "?"
        node = node[part]
    return str(node.get("name", node) if isinstance(node, dict) else node)


def _fmt(v: np.ndarray) -> str:
    if v.size == 0:
        return "n/a"
    return f"{v.mean():.4g} ± {v.std():.2g}"


def write_outputs(keys: list[str], groups: dict[str, dict], failures: list[dict], out: Path) -> str:
    """Write comparison.md, comparison.csv and comparison.png; returns the markdown."""
    out.mkdir(parents=True, exist_ok=True)
    shown = [m for m in METRICS if any(g[m].size for g in groups.values())]
    head = ["group", "runs", "envs", "diverged", *shown]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows = []
    for label, g in groups.items():
        cells = [label, str(g["runs"]), str(g["n_envs"]), str(g["n_diverged"]), *(_fmt(g[m]) for m in shown)]
        lines.append("| " + " | ".join(cells) + " |")
        rows.append([label, g["runs"], g["n_envs"], g["n_diverged"],
                     *(x for m in shown for x in ((g[m].mean(), g[m].std()) if g[m].size else (math.nan, math.nan)))])
    md = [f"Grouped by: {', '.join(keys) or '-'}; mean ± std over seeds and environments (valid environments).", "",
          *lines]
    if failures:
        md += ["", f"Failed jobs ({len(failures)}):", ""]
        md += [f"- `{f['dir'].name}` ({' '.join(f'{k}={v}' for k, v in f['overrides'].items())}): {f['error']}"
               for f in failures]
    text = "\n".join(md) + "\n"
    (out / "comparison.md").write_text(text)
    with open(out / "comparison.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["group", "runs", "envs", "diverged", *(f"{m}_{s}" for m in shown for s in ("mean", "std"))])
        w.writerows(rows)
    box = [m for m in ("alpha_rms_deg", "beta_rms_deg", "mu_rms_deg", "gamma_rms_deg", "effort_rms_deg") if m in shown]
    if box:
        plot_comparison({k: {m: g[m] for m in box} for k, g in groups.items()}, box, out / "comparison.png",
                        title="per-environment metrics over seeds and environments")
    return text


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (1 when a job failed, 2 when nothing was found)."""
    p = argparse.ArgumentParser(prog="python -m hsuav_torch.compare", description=__doc__.split("\n\n")[0])
    p.add_argument("sweep", type=Path, help="a multirun directory, e.g. runs/multirun/2026-12-14/12-00-00")
    p.add_argument("--by", nargs="*", help="config keys to group by (default: the swept keys except seed)")
    p.add_argument("--out", type=Path, help="output directory (default: the sweep directory)")
    a = p.parse_args(argv)
    if not a.sweep.is_dir():
        print(f"compare: {a.sweep} is not a directory", file=sys.stderr)
        return 2
    runs, failures = collect(a.sweep)
    if not runs:
        print(f"compare: no metrics.json under {a.sweep} ({len(failures)} failed jobs)", file=sys.stderr)
        return 2
    keys, groups = aggregate(runs, a.by)
    print(write_outputs(keys, groups, failures, a.out or a.sweep))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
