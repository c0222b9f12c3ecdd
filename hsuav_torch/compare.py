"""Aggregate a Hydra sweep into a comparison table, paired differences against a baseline, and a figure.

    python -m hsuav_torch.compare runs/multirun/<date>/<time> [--by KEY ...] [--baseline KEY=VALUE]
        [--complete-only] [--out DIR]

Every job directory holding a ``metrics.json`` is one run, and every point of a job's parameter grid
(``grid=...``, metrics.json's ``grid.points``) is one run with the point's values as overrides. Runs are grouped by
the overridden config values that differ between jobs (seed excluded), or by the ``--by`` keys (e.g.
``approximator`` or ``ablation``; an overridden key or a key of metrics.json's ``config``).

Per group and metric it reports the mean over the valid environments - feasible (metrics.json's
``per_env.feasible``, from the feasibility screen) and not diverged; null or non-finite values count as missing -
of every run, and its spread across seeds: the standard deviation (ddof = 1) of the per-seed means (the seed of a
run: its grid point's values, its overrides, metrics.json's ``config.seed`` or ``seed``; n/a with one seed). The
pooled per-environment standard deviation (ddof = 1, every valid environment of every seed) is in the CSV as
``<metric>_pooled_env_std``. Counted: runs, seeds, environments, infeasible environments, controller failures
(divergences of feasible environments) and partial runs (``"partial": true``: interrupted or stopped early; pooled
with the complete ones, with a warning, unless ``--complete-only`` leaves them out).

``--baseline KEY=VALUE`` (KEY a grouping key) compares every other group with the baseline group that has the same
values of the other grouping keys, over the same vehicles: runs are matched by seed (and, where a seed has several
runs, by their other overrides), environments by index (metrics.json's ``env_ids``; by position, with a warning,
where a file has none), and a pair counts where the environment is valid in both runs and the metric finite in both.
Per metric: the mean paired difference (group - baseline), its 95 % confidence half-width (Student t with n - 1
degrees of freedom over the n paired differences, the vehicles taken as independent), the per-seed mean
differences, the number of vehicles where the group is lower, and the paired t test's two-sided p-value corrected by
Holm's step-down over every contrast of the paired tables (each group on each metric), with the half-width at the
contrast's Holm-adjusted confidence level (:func:`holm_family`). The table also counts, per group, the chattering
vehicles: valid vehicles whose surface-rate RMS is above :data:`CHATTER_RATE_DEG_S`.

Metrics whose every value is round-off (|value| < ``ROUND_OFF`` in the metric's unit, e.g. the sideslip and bank
errors of a purely longitudinal scenario) are left out of the box plots and the paired table, and the markdown
says so. Jobs without a usable metrics.json (none, truncated, missing keys) are reported as failed, with their
error. Outputs: ``comparison.md``, ``comparison.csv``, ``comparison.png`` and, with ``--baseline``,
``comparison_paired.csv`` in ``--out`` (default: the sweep directory). Exit status: 0, 1 when a job failed, 2 when
nothing was found, a ``--by`` key exists in no run, or the baseline matches no group.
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
from typing import Any, Sequence

import numpy as np
import yaml
from scipy import stats

from .errors import ArgumentError
from .experiment.figures import plot_comparison

__all__ = ["collect", "aggregate", "available_keys", "run_seed", "baseline_error", "paired_differences",
           "t_quantile", "holm", "holm_family", "round_off_metrics", "write_outputs", "main", "ROUND_OFF",
           "CHATTER_RATE_DEG_S", "chatter_count"]

METRICS = ("alpha_rms_deg", "beta_rms_deg", "mu_rms_deg", "gamma_rms_deg", "chi_rms_deg", "V_rms",
           "alpha_max_abs_deg", "effort_rms_deg", "rate_rms_deg_s", "saturation_fraction", "delta3_rms_deg_s2",
           "n3_error_rms_deg_s2", "n3_error_ratio", "delta2_rms_deg_s", "n2_error_rms_deg_s", "n2_error_ratio",
           "outside_omega_loop1", "outside_omega_loop2", "outside_omega_loop3")
# deg/s: a vehicle whose surface-rate RMS (rate_rms_deg_s) is above this chatters. Twice the fleet's median on the
# manoeuvre, and above what every approximator needs with its weights frozen in the attitude-mode studies, so that a
# vehicle above it moves its surfaces more than tracking needs; 2.6 % of the actuators' rate limit (573 deg/s,
# actuator.max_rate_deg_s), which no vehicle approaches (docs/benchmark_method.md).
CHATTER_RATE_DEG_S = 15.0
_IGNORED = {"seed", "sim.device", "sim.progress", "hydra.launcher.n_jobs"}
_MISSING = "?"  # the label value of a --by key that a run does not have
# A metric whose every value is below this (in its own unit: deg, deg/s, m/s, a fraction) carries no information:
# the sideslip and bank errors of a purely longitudinal scenario are ~1e-18 deg, float64 round-off of zero.
ROUND_OFF = 1e-9
# The table's first header cell says what its metric cells hold.
_GROUP_HEADER = "group (metrics: mean ± std across seeds of the per-seed means)"
BOX_METRICS = ("alpha_rms_deg", "beta_rms_deg", "mu_rms_deg", "gamma_rms_deg", "effort_rms_deg")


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
        ov.update({k: _text(v) for k, v in values.items()})
        runs.append({"dir": job, "overrides": ov, "grid_point": point.get("label"),
                     "metrics": {**point, "config": config, "seed": metrics.get("seed")}})
    return runs


def _text(v: Any) -> str:
    """A grid value as an override writes it: an int (a seed) in full, a float in its shortest form."""
    return f"{v:g}" if isinstance(v, float) else str(v)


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


def _valid_flags(metrics: dict) -> list[bool]:
    """Per entry of ``per_env``: whether the environment is valid (feasible and not diverged)."""
    per_env, n = metrics["per_env"], metrics["n_envs"]
    diverged, feasible = _flags(per_env, "diverged", n, False), _flags(per_env, "feasible", n, True)
    return [f and not d for d, f in zip(diverged, feasible)]


def _valid_values(vals: Any, valid: list[bool]) -> list[float]:
    """The finite entries of a per-environment list whose environment is valid (feasible and not diverged)."""
    if not isinstance(vals, list):
        return []
    return [float(v) for i, v in enumerate(vals)
            if isinstance(v, (int, float)) and math.isfinite(v) and (i >= len(valid) or valid[i])]


def _value(vals: Any, i: int) -> float | None:
    """Entry ``i`` of a per-environment list when it is a finite number, else None (missing)."""
    if not isinstance(vals, list) or i >= len(vals):
        return None
    v = vals[i]
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def run_seed(run: dict) -> str:
    """The seed a run flew, as text: its ``seed`` override (a grid point's values are among its overrides),
    metrics.json's ``config.seed`` or ``seed``, in this order (``?`` where none says)."""
    if "seed" in run["overrides"]:
        return run["overrides"]["seed"]
    config = run["metrics"].get("config")
    for v in (config.get("seed") if isinstance(config, dict) else None, run["metrics"].get("seed")):
        if v is not None:
            return _text(v)
    return _MISSING


def _seed_order(seed: str) -> tuple:
    return (0, int(seed), "") if seed.isdigit() else (1, 0, seed)


def _group_values(run: dict, keys: list[str]) -> dict[str, str]:
    """The run's value of each grouping key: its override, else metrics.json's config value (``?`` without one)."""
    return {k: run["overrides"].get(k, _config_value(run["metrics"], k)) for k in keys}


def _label(values: dict[str, str]) -> str:
    return ", ".join(f"{k}={v}" for k, v in values.items()) or "all"


def chatter_count(rates: Sequence[float], threshold_deg_s: float = CHATTER_RATE_DEG_S) -> int:
    """The number of vehicles whose surface-rate RMS ``rates`` (deg/s, one per vehicle) is above ``threshold_deg_s``
    (:data:`CHATTER_RATE_DEG_S`)."""
    return sum(r > threshold_deg_s for r in rates)


def aggregate(runs: list[dict], by: list[str] | None = None, chatter_deg_s: float = CHATTER_RATE_DEG_S
              ) -> tuple[list[str], dict[str, dict]]:
    """(group keys, {group label: group}).

    A group has ``values`` (its value of each group key), ``runs``, ``seeds`` (the number of distinct seeds, see
    :func:`run_seed`), ``n_envs``, ``n_infeasible``, ``n_failures`` (divergences of feasible environments),
    ``partial`` (its partial runs), ``n_chatter`` (valid environments whose ``rate_rms_deg_s`` is above
    ``chatter_deg_s``: :func:`chatter_count`), per metric an array of the finite values of the valid environments
    (feasible, not diverged) of every run of the group (null entries left out), and ``seed_means``: per metric
    ``{seed: mean over that seed's valid environments}`` (seeds without a value left out).
    """
    keys = _group_keys(runs, by)
    groups: dict[str, dict] = {}
    by_seed: dict[str, dict[str, dict[str, list[float]]]] = {}
    for r in runs:
        values = _group_values(r, keys)
        label = _label(values)
        g = groups.setdefault(label, {"values": values, "runs": 0, "n_envs": 0, "n_infeasible": 0, "n_failures": 0,
                                      "partial": 0, "n_chatter": 0, **{m: [] for m in METRICS}})
        seeds = by_seed.setdefault(label, {})
        per_seed = seeds.setdefault(run_seed(r), {m: [] for m in METRICS})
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
            v = _valid_values(per_env.get(name), valid)
            g[name].extend(v)
            per_seed[name].extend(v)
        g["n_chatter"] += chatter_count(_valid_values(per_env.get("rate_rms_deg_s"), valid), chatter_deg_s)
    for label, g in groups.items():
        g["seeds"] = len(by_seed[label])
        g["seed_means"] = {name: {s: float(np.mean(v[name])) for s, v in sorted(by_seed[label].items(),
                                                                                key=lambda kv: _seed_order(kv[0]))
                                  if v[name]} for name in METRICS}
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


def _seed_std(means: dict[str, float]) -> float:
    """The standard deviation (ddof = 1) of per-seed means; NaN with fewer than two seeds."""
    return float(np.std(list(means.values()), ddof=1)) if len(means) > 1 else math.nan


def _pooled_std(v: np.ndarray) -> float:
    """The standard deviation (ddof = 1) of every valid environment of every seed, pooled; NaN below two values."""
    return float(v.std(ddof=1)) if v.size > 1 else math.nan


def round_off_metrics(groups: dict[str, dict], metrics: list[str] | tuple[str, ...]) -> list[str]:
    """The metrics among ``metrics`` that have values and whose every value in every group is below ``ROUND_OFF`` in
    magnitude (float round-off of zero: nothing to compare)."""
    out = []
    for m in metrics:
        vals = [g[m] for g in groups.values() if g[m].size]
        if vals and all(np.all(np.abs(v) < ROUND_OFF) for v in vals):
            out.append(m)
    return out


def t_quantile(p: float, df: float) -> float:
    """The ``p`` quantile of Student's t distribution with ``df`` degrees of freedom (0.5 <= p < 1, df > 0), e.g.
    ``t_quantile(0.975, n - 1)`` for a two-sided 95 % confidence interval of a mean of n values
    (``scipy.stats.t.ppf``)."""
    if not (isinstance(p, (int, float)) and 0.5 <= p < 1.0):
        raise ArgumentError("p", repr(p), "a probability in [0.5, 1)")
    if not (isinstance(df, (int, float)) and math.isfinite(df) and df > 0):
        raise ArgumentError("df", repr(df), "a finite number of degrees of freedom > 0")
    return float(stats.t.ppf(p, df))


def holm(p_values: Sequence[float], alpha: float = 0.05) -> tuple[list[float], list[float]]:
    """Holm's step-down correction of a family of tests (Holm 1979, "A simple sequentially rejective multiple test
    procedure", Scand. J. Statist. 6, 65-70): (adjusted p-values, the confidence level of each contrast).

    With the m finite p-values sorted, p_(1) <= ... <= p_(m), the adjusted value of the j-th is
    max_{k <= j} min(1, (m - k + 1) p_(k)) (a contrast is significant at ``alpha`` family-wise where it is below
    ``alpha``), and its interval is taken at the level 1 - alpha / (m - j + 1), the level at which the step-down
    tests it. Entries that are not finite (too few pairs) are left out of the family and get NaN.
    """
    if not (isinstance(alpha, (int, float)) and 0.0 < alpha < 1.0):
        raise ArgumentError("alpha", repr(alpha), "a family-wise error rate in (0, 1)")
    order = sorted((i for i, p in enumerate(p_values) if math.isfinite(p)), key=lambda i: p_values[i])
    m = len(order)
    adjusted, levels = [math.nan] * len(p_values), [math.nan] * len(p_values)
    running = 0.0
    for j, i in enumerate(order):
        running = max(running, min(1.0, (m - j) * p_values[i]))
        adjusted[i], levels[i] = running, 1.0 - alpha / (m - j)
    return adjusted, levels


def holm_family(paired: dict, metrics: Sequence[str], alpha: float = 0.05) -> dict[tuple[str, str], dict]:
    """Holm's correction (:func:`holm`) over every contrast of a paired analysis (``paired``:
    :func:`paired_differences`): each group against its baseline on each of ``metrics`` (the table's metrics, round-off
    ones left out) is one test of the family. Returns {(group, metric): {"p_holm", "level", "half_width"}}: the
    adjusted p-value, the contrast's confidence level and the half-width of the mean difference at that level
    (Student t with pairs - 1 degrees of freedom)."""
    keys = [(c["group"], m) for c in paired["comparisons"] for m in metrics if m in c["metrics"]]
    stats_of = {(c["group"], m): c["metrics"][m] for c in paired["comparisons"] for m in metrics if m in c["metrics"]}
    adjusted, levels = holm([stats_of[k]["p_value"] for k in keys], alpha)
    out = {}
    for k, p, level in zip(keys, adjusted, levels):
        s = stats_of[k]
        half = (t_quantile(1.0 - (1.0 - level) / 2.0, s["pairs"] - 1) * s["std_diff"] / math.sqrt(s["pairs"])
                if math.isfinite(level) else math.nan)
        out[k] = {"p_holm": p, "level": level, "half_width": half}
    return out


def _paired_p_value(mean: float, std: float, n: int) -> float:
    """Two-sided p-value of the paired t test of a zero mean difference (NaN below two pairs; with no spread, 0 for a
    non-zero mean and 1 for a zero one)."""
    if n < 2 or not (math.isfinite(mean) and math.isfinite(std)):
        return math.nan
    if std == 0.0:
        return 1.0 if mean == 0.0 else 0.0
    return float(2.0 * stats.t.sf(abs(mean) / (std / math.sqrt(n)), n - 1))


def _matches(value: str, wanted: str) -> bool:
    """A group's value equals a --baseline value: as text, or as numbers (``11`` and ``11.0``)."""
    if value == wanted:
        return True
    try:
        return float(value) == float(wanted)
    except ValueError:
        return False


def baseline_error(baseline: str, keys: list[str], groups: dict[str, dict]) -> str:
    """Why ``baseline`` (``KEY=VALUE``) names no group ("" when it names one): the message names the value, the
    grouping keys and the groups that exist."""
    key, sep, wanted = baseline.partition("=")
    listing = f"the groups (by {', '.join(keys) or '-'}): {'; '.join(groups)}"
    if not sep or not key or not wanted:
        example = next(iter(groups)).split(", ")[0]
        return f"--baseline {baseline!r}: expected KEY=VALUE, e.g. --baseline {example}; {listing}"
    if key not in keys:
        return (f"--baseline {baseline}: {key} is not a grouping key (grouped by {', '.join(keys) or '-'}; --by "
                f"{' '.join([*keys, key])} groups by it too); {listing}")
    values = sorted({g["values"][key] for g in groups.values()})
    if not any(_matches(v, wanted) for v in values):
        close = difflib.get_close_matches(wanted, values, n=3)
        hint = f" (did you mean {', '.join(f'{key}={c}' for c in close)}?)" if close else ""
        return (f"--baseline {baseline} matches no group{hint}: {key} takes the values {', '.join(values)}; "
                f"{listing}")
    return ""


def _env_ids(metrics: dict) -> list[int] | None:
    """metrics.json's ``env_ids`` (the environment index of each per_env entry), None where absent or unusable."""
    ids = metrics.get("env_ids")
    if (not isinstance(ids, list) or len(ids) != metrics["n_envs"] or len(set(ids)) != len(ids)
            or not all(isinstance(e, int) and not isinstance(e, bool) for e in ids)):
        return None
    return ids


def _match_key(run: dict, key: str, full: bool) -> tuple:
    """What pairs a run with a baseline run: its seed, and with ``full`` its other overrides (all but ``key``)."""
    seed = run_seed(run)
    if not full:
        return (seed,)
    return seed, tuple(sorted((k, v) for k, v in run["overrides"].items() if k != key and k not in _IGNORED))


def _pair_runs(group: list[dict], base: list[dict], key: str) -> tuple[list[tuple[dict, dict]], list[str]]:
    """(pairs (run, baseline run), notes on the runs left unpaired): matched by seed; where a seed has several runs
    on either side, by seed and the other overrides; a run pairs only with a unique partner."""
    pairs, notes = [], []
    for r in group:
        seed = run_seed(r)
        full = sum(run_seed(x) == seed for x in group) > 1 or sum(run_seed(x) == seed for x in base) > 1
        k = _match_key(r, key, full)
        mates = [b for b in base if _match_key(b, key, full) == k]
        twins = [x for x in group if _match_key(x, key, full) == k]
        if len(mates) == 1 and len(twins) == 1:
            pairs.append((r, mates[0]))
        else:
            why = "no baseline run of its seed" if not mates else (
                f"{len(twins)} runs of the group and {len(mates)} baseline runs share its seed and overrides")
            notes.append(f"unpaired {_job(r)}: {why}")
    return pairs, notes


def _pair_entries(run: dict, base: dict) -> tuple[list[tuple[int, int]], str]:
    """(per_env positions (in run, in baseline run) of the same vehicles, a note): by ``env_ids``; by position, with
    a note, where either file has none."""
    ids, base_ids = _env_ids(run["metrics"]), _env_ids(base["metrics"])
    if ids is None or base_ids is None:
        without = " and ".join(_job(x) for x, i in ((run, ids), (base, base_ids)) if i is None)
        n = min(run["metrics"]["n_envs"], base["metrics"]["n_envs"])
        return [(i, i) for i in range(n)], (f"{without} without usable env_ids (metrics.json written before they were "
                                             f"recorded?): {n} environments paired by position")
    where = {e: i for i, e in enumerate(base_ids)}
    return [(i, where[e]) for i, e in enumerate(ids) if e in where], ""


def _paired_stats(samples: list[tuple[str, float, float]]) -> dict:
    """Statistics of paired samples (seed, group value, baseline value): ``pairs``, ``seeds``, ``group_mean``,
    ``baseline_mean``, ``mean_diff`` (group - baseline), ``std_diff`` (ddof = 1), ``t`` (the 0.975 quantile of
    Student's t with pairs - 1 degrees of freedom), ``half_width`` (t std_diff / sqrt(pairs), the 95 % confidence
    half-width of mean_diff), ``p_value`` (two-sided, paired t test of a zero mean difference), ``n_lower`` (pairs
    where the group is lower) and ``per_seed`` ({seed: mean difference}); NaN where there are too few pairs."""
    n = len(samples)
    d = np.array([g - b for _, g, b in samples], dtype=float)
    per_seed: dict[str, list[float]] = {}
    for (s, _, _), x in zip(samples, d):
        per_seed.setdefault(s, []).append(float(x))
    std = float(d.std(ddof=1)) if n > 1 else math.nan
    t = t_quantile(0.975, n - 1) if n > 1 else math.nan
    mean = float(d.mean()) if n else math.nan
    return {"pairs": n, "seeds": len(per_seed),
            "group_mean": float(np.mean([g for _, g, _ in samples])) if n else math.nan,
            "baseline_mean": float(np.mean([b for _, _, b in samples])) if n else math.nan,
            "mean_diff": mean, "std_diff": std, "t": t, "p_value": _paired_p_value(mean, std, n),
            "half_width": t * std / math.sqrt(n) if n > 1 else math.nan, "n_lower": int((d < 0).sum()),
            "per_seed": {s: float(np.mean(v)) for s, v in sorted(per_seed.items(), key=lambda kv: _seed_order(kv[0]))}}


def paired_differences(runs: list[dict], keys: list[str], baseline: str) -> dict:
    """Paired differences of every group against the baseline group over the same vehicles.

    Parameters
    ----------
    runs : the runs aggregated (:func:`collect`)
    keys : the grouping keys (:func:`aggregate`'s first result)
    baseline : ``KEY=VALUE``, KEY one of ``keys``; each group is compared with the baseline group that has the same
        values of the other keys

    Returns
    -------
    dict
        ``baseline`` (the argument), ``key``, ``comparisons``: one per group with a baseline group, ``{"group",
        "baseline", "runs" (runs paired), "seeds", "vehicles" (environments in both runs), "valid_pairs" (valid in
        both), "partial" (whether a paired run is partial), "metrics": {metric: :func:`_paired_stats`}}``, and
        ``notes`` (groups without a baseline group, unpaired runs, files paired by position).

    Raises
    ------
    ArgumentError
        when ``baseline`` names no group (the message lists the groups).
    """
    labels: dict[str, dict[str, str]] = {}
    members: dict[str, list[dict]] = {}
    for r in runs:
        values = _group_values(r, keys)
        labels[_label(values)] = values
        members.setdefault(_label(values), []).append(r)
    error = baseline_error(baseline, keys, {label: {"values": v} for label, v in labels.items()})
    if error:
        raise ArgumentError("baseline", baseline, f"KEY=VALUE naming a group ({error})")
    key, _, wanted = baseline.partition("=")
    rest = {label: tuple((k, v) for k, v in values.items() if k != key) for label, values in labels.items()}
    base_of = {rest[label]: label for label, values in labels.items() if _matches(values[key], wanted)}
    comparisons, notes = [], []
    for label, values in labels.items():
        if _matches(values[key], wanted):
            continue
        base = base_of.get(rest[label])
        if base is None:
            notes.append(f"{label}: no baseline group with {key}={wanted}, {_label(dict(rest[label]))}")
            continue
        run_pairs, run_notes = _pair_runs(members[label], members[base], key)
        notes += run_notes
        samples: dict[str, list[tuple[str, float, float]]] = {m: [] for m in METRICS}
        vehicles = valid_pairs = 0
        for r, b in run_pairs:
            entries, note = _pair_entries(r, b)
            if note:
                notes.append(note)
            seed = run_seed(r)
            valid, base_valid = _valid_flags(r["metrics"]), _valid_flags(b["metrics"])
            vehicles += len(entries)
            for i, j in entries:
                if not (valid[i] and base_valid[j]):  # infeasible or diverged in either run: no pair
                    continue
                valid_pairs += 1
                for m in METRICS:
                    x, y = _value(r["metrics"]["per_env"].get(m), i), _value(b["metrics"]["per_env"].get(m), j)
                    if x is not None and y is not None:
                        samples[m].append((seed, x, y))
        comparisons.append({"group": label, "baseline": base, "runs": len(run_pairs),
                            "seeds": len({run_seed(r) for r, _ in run_pairs}), "vehicles": vehicles,
                            "valid_pairs": valid_pairs, "partial": any(x["metrics"]["partial"] for p in run_pairs
                                                                        for x in p),
                            "metrics": {m: _paired_stats(s) for m, s in samples.items() if s}})
    return {"baseline": baseline, "key": key, "comparisons": comparisons, "notes": notes}


def _num(x: float, digits: int = 4) -> str:
    return "n/a" if math.isnan(x) else f"{x:.{digits}g}"


def _fmt(g: dict, m: str) -> str:
    """A table cell: the mean over the group's valid environments ± the std (ddof = 1) of its per-seed means."""
    v = g[m]
    if v.size == 0:
        return "n/a"
    return f"{v.mean():.4g} ± {_num(_seed_std(g['seed_means'][m]), 2)}"


def _job(r: dict) -> str:
    point = f", grid point {r['grid_point']}" if r.get("grid_point") else ""
    return f"`{r['dir'].name}`{point} ({' '.join(f'{k}={v}' for k, v in r['overrides'].items())})"


def _partial_note(m: dict) -> str:
    how = "interrupted" if m.get("interrupted") else "stopped early"
    t = m.get("t_end_s")
    return f"{how} at t = {t:.4g} s" if isinstance(t, (int, float)) and not isinstance(t, bool) else how



def _paired_markdown(paired: dict, metrics: list[str], round_off: list[str], family: dict) -> list[str]:
    """The markdown section of the paired differences (``paired``: :func:`paired_differences`; ``family``: their Holm
    correction, :func:`holm_family`)."""
    md = ["", f"## Paired differences against {paired['baseline']}", "",
          "Each table: group - baseline over the same vehicles: runs matched by seed (and by the other grouping keys), "
          "environments by index (`env_ids`), a pair where the vehicle is valid in both runs (feasible, not "
          "diverged) and the metric finite in both. mean difference ± the 95 % confidence half-width, Student t "
          "with pairs - 1 degrees of freedom over the paired differences (the vehicles taken as independent; "
          "the per-seed mean differences show how much the seeds move it); group lower: the pairs where the group's "
          "value is below the baseline's. Holm: the contrasts of every table below (each group against the "
          f"baseline on each metric: {len(family)} tests) are one family, corrected by Holm's step-down for a "
          "family-wise error rate of 5 %: p is the paired t test's two-sided p-value, Holm-adjusted (a difference is "
          "significant where it is below 0.05), and the ± beside it the half-width at the contrast's Holm level "
          "(1 - 0.05 / (m - j + 1) for the j-th smallest of the m p-values), in %."]
    if round_off:
        md += ["", f"Left out (round-off, see above): {', '.join(round_off)}."]
    if not paired["comparisons"]:
        md += ["", "No group to compare with the baseline."]
    for c in paired["comparisons"]:
        partial = "; partial runs among them (other horizons; --complete-only leaves them out)" if c["partial"] else ""
        md += ["", f"### {c['group']} - {c['baseline']}", "",
               f"{c['runs']} runs paired ({c['seeds']} seeds); {c['vehicles']} vehicles in both runs, "
               f"{c['valid_pairs']} valid in both ({c['vehicles'] - c['valid_pairs']} infeasible or diverged in "
               f"either run left out){partial}.", "",
               "| metric | pairs | baseline mean | group mean | mean difference ± 95 % CI | per-seed mean differences "
               "(seed: value) | group lower | Holm: adjusted p | Holm: ± (level) |",
               "|---|---|---|---|---|---|---|---|---|"]
        for m in metrics:
            s = c["metrics"].get(m)
            if s is None or m in round_off:
                continue
            seeds = "; ".join(f"{k}: {v:.3g}" for k, v in s["per_seed"].items())
            h = family.get((c["group"], m), {"p_holm": math.nan, "level": math.nan, "half_width": math.nan})
            level = "n/a" if math.isnan(h["level"]) else f"{100 * h['level']:.4g} %"
            md.append(f"| {m} | {s['pairs']} | {_num(s['baseline_mean'])} | {_num(s['group_mean'])} | "
                      f"{_num(s['mean_diff'])} ± {_num(s['half_width'], 2)} | {seeds} | {s['n_lower']}/{s['pairs']} | "
                      f"{_num(h['p_holm'], 3)} | ± {_num(h['half_width'], 2)} ({level}) |")
    if paired["notes"]:
        md += ["", f"Notes on the pairing ({len(paired['notes'])}):", ""]
        md += [f"- {n}" for n in paired["notes"]]
    return md


def write_outputs(keys: list[str], groups: dict[str, dict], failures: list[dict], out: Path,
                  partial: list[dict] | None = None, partial_left_out: bool = False,
                  paired: dict | None = None) -> str:
    """Write comparison.md, comparison.csv, comparison.png and, with ``paired``, comparison_paired.csv; returns
    the markdown.

    ``partial`` lists the partial runs (named in the markdown), ``partial_left_out`` says whether ``groups`` was
    aggregated without them (``--complete-only``) or with them; ``paired`` is :func:`paired_differences`' result.
    A comparison.png or comparison_paired.csv of an earlier call that this one does not write is removed.
    """
    out.mkdir(parents=True, exist_ok=True)
    shown = [m for m in METRICS if any(g[m].size for g in groups.values())]
    round_off = round_off_metrics(groups, shown)
    head = [_GROUP_HEADER, "runs", "seeds", "envs", "infeasible", "failures", "partial", *shown, "chatter"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows = []
    for label, g in groups.items():
        counts = [g["runs"], g["seeds"], g["n_envs"], g["n_infeasible"], g["n_failures"], g["partial"]]
        chatter = f"{g['n_chatter']}/{g['rate_rms_deg_s'].size}" if g["rate_rms_deg_s"].size else "n/a"
        lines.append("| " + " | ".join([label, *map(str, counts), *(_fmt(g, m) for m in shown), chatter]) + " |")
        rows.append([label, *counts, *(x for m in shown for x in (
            g[m].mean() if g[m].size else math.nan, _seed_std(g["seed_means"][m]), len(g["seed_means"][m]),
            _pooled_std(g[m]), g[m].size)), g["n_chatter"], g["rate_rms_deg_s"].size])
    scope = "complete runs only" if partial_left_out else "partial runs included"
    md = [f"Grouped by: {', '.join(keys) or '-'}. Each metric: mean over the valid environments (feasible and not "
          f"diverged; {scope}) of every run of the group ± the standard deviation (ddof = 1) across seeds of the "
          "per-seed means (n/a: one seed); comparison.csv also has the pooled per-environment standard deviation "
          "(`<metric>_pooled_env_std`, ddof = 1 over every valid environment of every seed). infeasible: vehicles "
          "the feasibility screen found untrimmable over the scenario's commands; failures: controller failures, "
          "divergences of feasible vehicles; chatter: valid vehicles whose surface-rate RMS (rate_rms_deg_s) is above "
          f"{CHATTER_RATE_DEG_S:g} °/s, of the valid vehicles with a rate; outside_omega_<loop>: the fraction of the "
          "run that the loop's approximator inputs spent outside [-1, 1]^n.", "", *lines]
    box = [m for m in BOX_METRICS if m in shown and m not in round_off]
    if round_off:
        md += ["", f"Round-off metrics (every value |value| < {ROUND_OFF:g} in the metric's unit: zero up to float "
               f"round-off, e.g. the sideslip and bank errors of a purely longitudinal scenario), left out of the box "
               f"plots (comparison.png) and the paired differences: {', '.join(round_off)}."]
    family = holm_family(paired, [m for m in shown if m not in round_off]) if paired is not None else {}
    if paired is not None:
        md += _paired_markdown(paired, shown, round_off, family)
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
        w.writerow(["group", "runs", "seeds", "envs", "infeasible", "failures", "partial",
                    *(f"{m}_{s}" for m in shown for s in ("mean", "seed_std", "n_seeds", "pooled_env_std", "n_envs")),
                    "chatter", "chatter_of"])
        w.writerows(rows)
    if paired is not None:
        with open(out / "comparison_paired.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["group", "baseline", "metric", "pairs", "seeds", "baseline_mean", "group_mean",
                        "mean_diff", "ci95_half_width", "t_0975", "std_diff", "n_lower", "per_seed_mean_diff",
                        "round_off", "p_value", "p_holm", "holm_level", "holm_half_width"])
            for c in paired["comparisons"]:
                for m, s in c["metrics"].items():
                    h = family.get((c["group"], m), {"p_holm": math.nan, "level": math.nan, "half_width": math.nan})
                    w.writerow([c["group"], c["baseline"], m, s["pairs"], s["seeds"], s["baseline_mean"],
                                s["group_mean"], s["mean_diff"], s["half_width"], s["t"], s["std_diff"], s["n_lower"],
                                ";".join(f"{k}:{v!r}" for k, v in s["per_seed"].items()), int(m in round_off),
                                s["p_value"], h["p_holm"], h["level"], h["half_width"]])
    else:
        (out / "comparison_paired.csv").unlink(missing_ok=True)
    if box:
        plot_comparison({k: {m: g[m] for m in box} for k, g in groups.items()}, box, out / "comparison.png",
                        title="per-environment metrics, valid environments of every seed")
    else:
        (out / "comparison.png").unlink(missing_ok=True)
    return text


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (1 when a job failed, 2 when nothing was found, a ``--by``
    key exists in no run, or ``--baseline`` names no group)."""
    p = argparse.ArgumentParser(prog="python -m hsuav_torch.compare", description=__doc__.split("\n\n")[0])
    p.add_argument("sweep", type=Path, help="a multirun directory, e.g. runs/multirun/2026-12-14/12-00-00")
    p.add_argument("--by", nargs="*", help="config keys to group by (default: the swept keys except seed)")
    p.add_argument("--baseline", metavar="KEY=VALUE",
                   help="paired differences of every other group against this one over the same vehicles, e.g. "
                        "approximator=bias (KEY a grouping key)")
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
    paired = None
    if a.baseline is not None:
        error = baseline_error(a.baseline, keys, groups)
        if error:
            print(f"compare: {error}", file=sys.stderr)
            return 2
        paired = paired_differences(used, keys, a.baseline)
        for note in paired["notes"]:
            print(f"compare: warning: {note}", file=sys.stderr)
    print(write_outputs(keys, groups, failures, a.out or a.sweep, partial, a.complete_only, paired))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
