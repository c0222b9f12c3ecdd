"""The architecture benchmark: ``hsuav-bench`` (``python -m hsuav_torch.experiment.benchmark``, ``make benchmark``).

    hsuav-bench [--config conf/benchmark.yaml] [--out runs/benchmark] [--docs docs/benchmark.md] [KEY=VALUE ...]

It flies a declared factorial set of cases (``conf/benchmark.yaml``: uncertainty family x scenario x vehicle, each
without and with sensor noise) for every registered approximator (:data:`~hsuav_torch.approximators.APPROXIMATORS`,
read at run time, each with its ``conf/approximator/<name>.yaml``) and the baselines, in every ranking of the config
(its own gains; gains matched by construction, :mod:`~hsuav_torch.experiment.benchmark_gains`), then writes
``docs/benchmark.md`` (:mod:`~hsuav_torch.experiment.benchmark_report`).

One job is one case x noise x ranking x architecture: one grid run of the Hydra app's
:func:`~hsuav_torch.experiment.app.run_experiment` over the config's seeds (``+grid.seed=[...]``), in this process,
so that the compiled period of each architecture is built once and reused by every case, noise setting and gain
(the case, the noise level and the gains are tensors of the period, not its structure). A job is written into a
temporary directory and renamed into ``<out>/<case>/noise_<off|on>/<ranking>/<architecture>/`` once its metrics.json
is complete, so a job's directory is complete or absent: run again after an interruption, the command keeps the
finished jobs, flies only the others and says which. The ideal approximation error eps* of each case x architecture
(:func:`~hsuav_torch.analysis.ideal_error.ideal_error_of_config`) is one more job, ``<out>/<case>/ideal/<arch>.json``,
written atomically as well.

``KEY=VALUE`` arguments change the config's top-level scalars and lists (``seeds=[0,1]``, ``batch_size=2``) or every
case's duration (``duration_s=0.1``), e.g. for a smoke run.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import shutil
import sys
import time
import uuid
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import yaml

from ..errors import ConfigError, HsuavError

__all__ = ["Case", "Ranking", "BenchmarkConfig", "Job", "DEFAULT_CONFIG", "RANKING_KINDS", "load_config",
           "architectures", "jobs", "ideal_jobs", "margin_jobs", "margin_path", "noise_settings", "case_rankings",
           "run_overrides",
           "compose_run", "fly", "main"]

DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "conf" / "benchmark.yaml"
RANKING_KINDS = ("default", "matched", "overrides")
_TMP = ".tmp-"  # a job being written: renamed into place when complete, removed by the next run if left over


@dataclasses.dataclass(frozen=True)
class Case:
    """One case of the factorial set: an uncertainty family, a scenario and a vehicle (config group options), a
    duration (s), the tracking metric that ranks it (``alpha_rms_deg`` in attitude mode, ``gamma_rms_deg`` in
    flight-path mode), extra Hydra overrides, whether it is a long case (the ultimate bound and the time outside
    Omega reported), the noise settings and rankings it is flown with (None: all), whether eps* is fitted for it, and
    the reason it is in the benchmark."""

    name: str
    family: str
    scenario: str
    vehicle: str
    duration_s: float
    tracking: str
    reason: str
    overrides: tuple[str, ...] = ()
    long: bool = False
    noise: tuple[str, ...] | None = None  # the noise settings flown (None: every one of the config)
    ideal: bool = True  # whether eps* is fitted for it
    rankings: tuple[str, ...] | None = None  # the rankings flown (None: every one of the config)


@dataclasses.dataclass(frozen=True)
class Ranking:
    """A ranking: ``kind`` ``default`` (each architecture's own gains), ``matched`` (gains matched by construction,
    :func:`~hsuav_torch.experiment.benchmark_gains.matched_overrides`) or ``overrides`` (its Hydra ``overrides`` on
    every architecture, e.g. ``ablation=normalized``)."""

    name: str
    kind: str
    overrides: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class BenchmarkConfig:
    """The benchmark's declared set (``conf/benchmark.yaml``, whose comments say what each key is for).

    Attributes
    ----------
    seeds : the seeds of every job's grid run; batch_size : environments per seed.
    dtype : ``float64`` or ``float32``; compile : ``sim.compile``; log_dt : s, ``sim.log_dt``.
    margin_deg : deg, ``sim.feasibility.margin_deg``; report_margins_deg : deg, other margins the report
        re-screens the same vehicles at (the flights do not depend on the margin, only which vehicles count).
    baselines : approximator names flown as baselines; reference : the baseline of the paired differences.
    exclude : registered approximators left out.
    noise : setting name -> Hydra overrides (``off``, ``on``).
    families : family name -> the Hydra overrides that select it (a family not named: ``uncertainty=<family>``).
    primary : metrics of the leaderboard after the case's tracking metric.
    rankings : the rankings flown; ideal_error : seed, batch_size, duration_s, every, max_iter (L-BFGS) of the eps*
        runs.
    cases : the cases.
    """

    seeds: tuple[int, ...]
    batch_size: int
    dtype: str
    compile: str
    log_dt: float
    margin_deg: float
    report_margins_deg: tuple[float, ...]
    baselines: tuple[str, ...]
    reference: str
    exclude: tuple[str, ...]
    noise: dict[str, tuple[str, ...]]
    families: dict[str, tuple[str, ...]]
    primary: tuple[str, ...]
    rankings: tuple[Ranking, ...]
    ideal_error: dict[str, float]
    cases: tuple[Case, ...]


@dataclasses.dataclass(frozen=True)
class Job:
    """One grid run: a case, a noise setting, a ranking and an architecture (an approximator config name)."""

    case: Case
    noise: str
    ranking: Ranking
    arch: str

    @property
    def key(self) -> str:
        """Its directory under the benchmark's output directory."""
        return f"{self.case.name}/noise_{self.noise}/{self.ranking.name}/{self.arch}"


def _list(key: str, value: Any, kind: type | tuple[type, ...] = str) -> tuple:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, kind) and not isinstance(v, bool)
                                                       for v in value):
        what = " or ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
        raise ConfigError(key, value, f"a list of {what}")
    return tuple(value)


def _number(key: str, value: Any, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (value > 0 if positive else value >= 0):
        raise ConfigError(key, value, "a number > 0" if positive else "a number >= 0")
    return float(value)


def _case(i: int, node: Any) -> Case:
    key = f"cases[{i}]"
    if not isinstance(node, Mapping):
        raise ConfigError(key, node, "a mapping with name, family, scenario, vehicle, duration_s, tracking, reason")
    need = ("name", "family", "scenario", "vehicle", "duration_s", "tracking", "reason")
    missing = [k for k in need if k not in node]
    if missing:
        raise ConfigError(f"{key}.{missing[0]}", None, f"a value (every case declares {', '.join(need)})")
    unknown = sorted(set(node) - {*need, "overrides", "long", "noise", "ideal", "rankings"})
    if unknown:
        raise ConfigError(f"{key}.{unknown[0]}", node[unknown[0]], f"one of the keys of a case: {', '.join(need)}, "
                          "overrides, long, noise, ideal, rankings")
    for k in ("name", "family", "scenario", "vehicle", "tracking", "reason"):
        if not isinstance(node[k], str) or not node[k]:
            raise ConfigError(f"{key}.{k}", node[k], "a non-empty string")
    return Case(node["name"], node["family"], node["scenario"], node["vehicle"],
                _number(f"{key}.duration_s", node["duration_s"]), node["tracking"], node["reason"],
                _list(f"{key}.overrides", node.get("overrides", [])), bool(node.get("long", False)),
                _list(f"{key}.noise", node["noise"]) if node.get("noise") is not None else None,
                bool(node.get("ideal", True)),
                _list(f"{key}.rankings", node["rankings"]) if node.get("rankings") is not None else None)


def _ranking(i: int, node: Any) -> Ranking:
    key = f"rankings[{i}]"
    if not isinstance(node, Mapping) or not isinstance(node.get("name"), str):
        raise ConfigError(key, node, "a mapping with a name and a kind")
    if node.get("kind") not in RANKING_KINDS:
        raise ConfigError(f"{key}.kind", node.get("kind"), f"one of {list(RANKING_KINDS)}")
    return Ranking(node["name"], node["kind"], _list(f"{key}.overrides", node.get("overrides", [])))


def load_config(path: Path | str | None = None, changes: Mapping[str, Any] | None = None) -> BenchmarkConfig:
    """The benchmark config of ``path`` (default :data:`DEFAULT_CONFIG`) with ``changes`` (top-level key -> value;
    ``duration_s`` sets every case's duration) applied; raises :class:`ConfigError` naming a bad key."""
    raw = yaml.safe_load(Path(path or DEFAULT_CONFIG).read_text())
    changes = dict(changes or {})
    duration = changes.pop("duration_s", None)
    for k, v in changes.items():
        if k not in raw:
            raise ConfigError(k, v, f"a key of the benchmark config: {', '.join(sorted(raw))}")
        raw[k] = v
    cases = raw.get("cases")
    if not isinstance(cases, list) or not cases:
        raise ConfigError("cases", cases, "a non-empty list of cases")
    cases = tuple(_case(i, c) for i, c in enumerate(cases))
    for i, c in enumerate(cases):
        unknown = [n for n in c.noise or () if n not in (raw.get("noise") or {})]
        if unknown:
            raise ConfigError(f"cases[{i}].noise", list(c.noise), f"settings of noise: {list(raw.get('noise') or {})}")
    if duration is not None:
        d = _number("duration_s", duration)
        cases = tuple(dataclasses.replace(c, duration_s=d) for c in cases)
    names = [c.name for c in cases]
    if len(set(names)) != len(names):
        raise ConfigError("cases", names, "cases with distinct names")
    seeds = _list("seeds", raw.get("seeds"), int)
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ConfigError("seeds", list(seeds), "distinct integers >= 0")
    batch = raw.get("batch_size")
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ConfigError("batch_size", batch, "an integer >= 1 (environments per seed)")
    if raw.get("dtype") not in ("float64", "float32"):
        raise ConfigError("dtype", raw.get("dtype"), "float64 or float32")
    noise = raw.get("noise")
    if not isinstance(noise, Mapping) or not noise or not all(isinstance(k, str) for k in noise):
        raise ConfigError("noise", noise, "a mapping from a setting name to Hydra overrides (quote the names: YAML "
                          "reads off and on unquoted as false and true)")
    rankings = raw.get("rankings")
    if not isinstance(rankings, list) or not rankings:
        raise ConfigError("rankings", rankings, "a non-empty list of rankings")
    rankings = tuple(_ranking(i, r) for i, r in enumerate(rankings))
    for i, c in enumerate(cases):
        if c.rankings is not None and (rankings[0].name not in c.rankings
                                       or any(n not in [r.name for r in rankings] for n in c.rankings)):
            raise ConfigError(f"cases[{i}].rankings", list(c.rankings), "names of rankings, the first ranking "
                              f"({rankings[0].name}) among them")
    if rankings[0].kind != "default":
        raise ConfigError("rankings[0].kind", rankings[0].kind, "default (the first ranking is the default gains')")
    baselines = _list("baselines", raw.get("baselines"))
    if raw.get("reference") not in baselines:
        raise ConfigError("reference", raw.get("reference"), f"one of the baselines {list(baselines)}")
    ideal = raw.get("ideal_error")
    if not isinstance(ideal, Mapping) or set(ideal) != {"seed", "batch_size", "duration_s", "every", "max_iter"}:
        raise ConfigError("ideal_error", ideal, "a mapping with seed, batch_size, duration_s, every, max_iter")
    return BenchmarkConfig(
        seeds=seeds, batch_size=batch, dtype=raw["dtype"], compile=str(raw.get("compile")).lower(),
        log_dt=_number("log_dt", raw.get("log_dt"), positive=False),
        margin_deg=_number("margin_deg", raw.get("margin_deg"), positive=False),
        report_margins_deg=tuple(_number("report_margins_deg", m, positive=False)
                                 for m in _list("report_margins_deg", raw.get("report_margins_deg", []), (int, float))),
        baselines=baselines, reference=raw["reference"], exclude=_list("exclude", raw.get("exclude", [])),
        noise={str(k): _list(f"noise.{k}", v) for k, v in noise.items()},
        families={str(k): _list(f"families.{k}", v) for k, v in (raw.get("families") or {}).items()},
        primary=_list("primary", raw.get("primary")), rankings=rankings,
        ideal_error={"seed": int(ideal["seed"]), "batch_size": int(ideal["batch_size"]),
                     "duration_s": _number("ideal_error.duration_s", ideal["duration_s"]),
                     "every": int(ideal["every"]), "max_iter": int(ideal["max_iter"])},
        cases=cases)


def architectures(cfg: BenchmarkConfig) -> list[str]:
    """The approximators flown: the baselines, then every name of the registry
    (:data:`~hsuav_torch.approximators.APPROXIMATORS`, read now, so a newly registered class joins) that has a config
    ``conf/approximator/<name>.yaml`` and is not excluded, in the registry's order."""
    from ..approximators import APPROXIMATORS

    conf = DEFAULT_CONFIG.parent / "approximator"
    for b in cfg.baselines:
        if not (conf / f"{b}.yaml").exists():
            raise ConfigError("baselines", b, f"an approximator config of {conf}")
    rest = [k for k in APPROXIMATORS
            if k not in cfg.baselines and k not in cfg.exclude and (conf / f"{k}.yaml").exists()]
    return [*cfg.baselines, *rest]


def jobs(cfg: BenchmarkConfig) -> list[Job]:
    """Every grid run of the benchmark, case by case. A ranking other than the default flies the architectures that
    are not baselines: its table takes the baselines' default runs (the reference's gains are what the matched gains
    are matched to, and the nominal controller has none)."""
    archs = architectures(cfg)
    out = []
    for case in cfg.cases:
        for noise in noise_settings(cfg, case):
            for ranking in case_rankings(cfg, case):
                for arch in archs:
                    if ranking.kind == "default" or arch not in cfg.baselines:
                        out.append(Job(case, noise, ranking, arch))
    return out


def ideal_jobs(cfg: BenchmarkConfig) -> list[tuple[Case, str]]:
    """(case, architecture) of every eps* fit: each case (noise off, default gains) x every architecture."""
    return [(case, arch) for case in cfg.cases if case.ideal for arch in architectures(cfg)]


def margin_jobs(cfg: BenchmarkConfig) -> list[tuple[Case, float]]:
    """(case, margin) of every re-screen: each case x every report margin other than the one flown."""
    return [(case, m) for case in cfg.cases for m in cfg.report_margins_deg if m != cfg.margin_deg]


def margin_path(out: Path, case: Case, margin_deg: float) -> Path:
    """The file of the vehicles' feasibility in ``case`` at another margin."""
    return out / case.name / "feasibility" / f"margin_{margin_deg:g}.json"


def case_rankings(cfg: BenchmarkConfig, case: Case) -> list[Ranking]:
    """The rankings ``case`` is flown in, in the config's order."""
    return [r for r in cfg.rankings if case.rankings is None or r.name in case.rankings]


def noise_settings(cfg: BenchmarkConfig, case: Case) -> list[str]:
    """The noise settings ``case`` is flown with, in the config's order."""
    return [n for n in cfg.noise if case.noise is None or n in case.noise]


def run_overrides(cfg: BenchmarkConfig, case: Case, arch: str, noise: str | None, seeds: Sequence[int] | None = None,
                  batch_size: int | None = None, duration_s: float | None = None, margin_deg: float | None = None
                  ) -> list[str]:
    """The Hydra overrides of a run of ``case`` x ``arch`` with noise setting ``noise`` (None: none of the noise
    overrides), a grid over ``seeds`` (default: the config's; a single seed: ``seed=`` without a grid), the batch
    size, duration and feasibility margin of the config unless given."""
    seeds = list(cfg.seeds if seeds is None else seeds)
    grid = [f"seed={seeds[0]}"] if len(seeds) == 1 else [f"+grid.seed=[{','.join(map(str, seeds))}]"]
    family = cfg.families.get(case.family, (f"uncertainty={case.family}",))
    return [f"approximator={arch}", *family, f"scenario={case.scenario}",
            f"vehicle={case.vehicle}", *case.overrides, *(cfg.noise[noise] if noise is not None else ()),
            f"sim.duration={case.duration_s if duration_s is None else duration_s:g}",
            f"sim.batch_size={cfg.batch_size if batch_size is None else batch_size}", f"sim.dtype={cfg.dtype}",
            f"sim.compile={cfg.compile}", f"sim.log_dt={cfg.log_dt:g}",
            f"sim.feasibility.margin_deg={cfg.margin_deg if margin_deg is None else margin_deg:g}",
            "sim.progress=false", "logger=none", *grid]


def compose_run(overrides: Sequence[str]):
    """The Hydra app's config (``conf/config.yaml``) composed with ``overrides``, as ``hsuav-run`` would see it."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException

    from .app import CONF_DIR

    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    with initialize_config_dir(version_base=None, config_dir=CONF_DIR, job_name="hsuav_bench"):
        try:
            return compose(config_name="config", overrides=list(overrides))
        except HydraException as err:  # a case's override the app's config refuses: one line naming it
            raise ConfigError("overrides", " ".join(overrides), f"overrides the app composes ({err})") from None


def _job_overrides(cfg: BenchmarkConfig, job: Job) -> list[str]:
    """The overrides that fly ``job``: its run's, its ranking's and, for a matched ranking, the matched gains."""
    base = run_overrides(cfg, job.case, job.arch, job.noise) + list(job.ranking.overrides)
    if job.ranking.kind != "matched":
        return base
    from .benchmark_gains import matched_overrides

    reference = run_overrides(cfg, job.case, cfg.reference, job.noise)
    return base + matched_overrides(compose_run(base), compose_run(reference))


def _write_overrides(job_dir: Path, overrides: Sequence[str]) -> None:
    """``.hydra/overrides.yaml`` as Hydra writes it, which :func:`hsuav_torch.compare.collect` reads."""
    (job_dir / ".hydra").mkdir(parents=True, exist_ok=True)
    (job_dir / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(list(overrides)))


def _promote(tmp: Path, final: Path) -> None:
    """Rename a complete job directory into place (atomic: the job is then complete or absent)."""
    final.parent.mkdir(parents=True, exist_ok=True)
    os.replace(tmp, final)


def _fly_job(cfg: BenchmarkConfig, job: Job, out: Path) -> dict:
    """Fly one job into a temporary directory and rename it into place; returns its metrics.json content."""
    from .app import run_experiment

    overrides = _job_overrides(cfg, job)
    tmp = out / f"{_TMP}{uuid.uuid4().hex}"
    try:
        _write_overrides(tmp, overrides)
        summary = run_experiment(compose_run(overrides), tmp)
        if summary.get("partial"):  # stopped by a signal: not a finished job
            raise KeyboardInterrupt(f"{job.key} stopped at t = {summary.get('t_end_s')} s")
        _promote(tmp, out / job.key)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return summary


def _fly_ideal(cfg: BenchmarkConfig, case: Case, arch: str, out: Path) -> dict:
    """eps* of ``case`` x ``arch`` (noise off, default gains) by an eager run; written atomically, returned."""
    from ..analysis.ideal_error import ideal_error_of_config
    from .outputs import write_json

    ie = cfg.ideal_error
    overrides = run_overrides(cfg, case, arch, "off" if "off" in cfg.noise else None, seeds=[ie["seed"]],
                              batch_size=ie["batch_size"], duration_s=min(ie["duration_s"], case.duration_s))
    try:
        result = ideal_error_of_config(compose_run(overrides), every=ie["every"], max_iter=ie["max_iter"])
        record = {"overrides": overrides, **{loop: r.summary() for loop, r in result.items()}}
    except ConfigError as err:  # an architecture the fit does not cover (no output weight W): recorded as such
        record = {"overrides": overrides, "not_fitted": str(err)}
    path = out / case.name / "ideal" / f"{arch}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, record)
    return record


def _screen(cfg: BenchmarkConfig, case: Case, margin_deg: float, out: Path) -> dict:
    """The feasibility of every vehicle of ``case`` (every seed) at ``margin_deg``: the screen of a run of the
    nominal controller stopped after its first period (the screen covers the commands of the whole duration); written
    atomically as ``{"margin_deg", "seed", "env_id", "feasible"}`` (one entry per vehicle)."""
    import threading

    from .. import simulate
    from .outputs import write_json

    overrides = [*run_overrides(cfg, case, cfg.baselines[0], next(iter(cfg.noise)), margin_deg=margin_deg),
                 "sim.compile=false", "sim.log_dt=0"]
    composed = compose_run(overrides)
    stop = threading.Event()
    stop.set()  # one period: only the screen is wanted
    result = simulate(composed, stop=stop)
    seeds = cfg.seeds if len(cfg.seeds) > 1 else (composed.seed,)
    record = {"margin_deg": margin_deg, "overrides": overrides,
              "seed": [int(s) for s in seeds for _ in range(cfg.batch_size)],  # the grid's batch is point-major
              "env_id": [int(e) for e in result.info["env_ids"]],
              "feasible": [bool(f > 0.5) for f in result.metrics["feasible"].tolist()]}
    path = margin_path(out, case, margin_deg)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, record)
    return record


def _clean(out: Path) -> list[Path]:
    """Remove the temporary directories of jobs an interruption left unfinished; returns them."""
    left = sorted(out.glob(f"{_TMP}*")) if out.is_dir() else []
    for p in left:
        shutil.rmtree(p, ignore_errors=True)
    return left


def fly(cfg: BenchmarkConfig, out: Path, log: Callable[[str], None] = print,
        on_done: Callable[[str], None] | None = None) -> dict[str, list[str]]:
    """Fly every job not yet finished under ``out`` (grid runs, the eps* fits, the re-screens); returns
    ``{"kept": [...], "flown": [...]}`` (job keys). ``on_done(key)`` is called after each job is in place (a test's
    interruption)."""
    out.mkdir(parents=True, exist_ok=True)
    for p in _clean(out):
        log(f"hsuav-bench: removed the unfinished job {p.name}")
    todo = [(j.key, lambda j=j: _fly_job(cfg, j, out), out / j.key / "metrics.json") for j in jobs(cfg)]
    todo += [(f"{c.name}/ideal/{a}", lambda c=c, a=a: _fly_ideal(cfg, c, a, out), out / c.name / "ideal" / f"{a}.json")
             for c, a in ideal_jobs(cfg)]
    todo += [(f"{c.name}/feasibility/margin_{m:g}", lambda c=c, m=m: _screen(cfg, c, m, out), margin_path(out, c, m))
             for c, m in margin_jobs(cfg)]
    kept = [key for key, _, done in todo if done.exists()]
    if kept:
        log(f"hsuav-bench: {len(kept)} of {len(todo)} jobs already finished under {out}, kept; flying the other "
            f"{len(todo) - len(kept)}")
    flown = []
    for i, (key, run, done) in enumerate(todo):
        if done.exists():
            continue
        t0 = time.perf_counter()
        run()
        flown.append(key)
        log(f"hsuav-bench: [{i + 1}/{len(todo)}] {key}: {time.perf_counter() - t0:.1f} s")
        if on_done is not None:
            on_done(key)
    return {"kept": kept, "flown": flown}


def _parse_changes(items: Sequence[str]) -> dict[str, Any]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(item, item, "KEY=VALUE, e.g. seeds=[0,1] or duration_s=0.5")
        out[key] = yaml.safe_load(value)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``hsuav-bench``: fly what is not finished, then write docs/benchmark.md; returns the exit status (0, or 1 on
    a bad config or a failed job, with the error on one line)."""
    from .benchmark_report import write_report

    p = argparse.ArgumentParser(prog="hsuav-bench", description="Fly the architecture benchmark declared in "
                                "conf/benchmark.yaml (the jobs not finished under --out) and write its report.")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="the benchmark config (conf/benchmark.yaml)")
    p.add_argument("--out", type=Path, default=Path("runs/benchmark"), help="where the jobs' results are kept")
    p.add_argument("--docs", type=Path, default=Path("docs/benchmark.md"), help="the report written")
    p.add_argument("--figures", type=Path, default=None, help="its figures (default: figures/benchmark beside it)")
    p.add_argument("changes", nargs="*", help="KEY=VALUE changes of the config, e.g. seeds=[0,1] duration_s=0.2")
    a = p.parse_args(argv)
    # the runs' own messages (compiles, infeasible vehicles, divergences), as hsuav-run prints them
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")
    command = "hsuav-bench " + " ".join(sys.argv[1:] if argv is None else argv)
    try:
        cfg = load_config(a.config, _parse_changes(a.changes))
        t0 = time.perf_counter()
        done = fly(cfg, a.out)
        figures = a.figures or a.docs.parent / "figures" / "benchmark"
        write_report(cfg, a.out, a.docs, figures, command, time.perf_counter() - t0, done)
    except HsuavError as err:
        print(f"hsuav-bench: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    print(f"hsuav-bench: wrote {a.docs} ({len(done['flown'])} jobs flown, {len(done['kept'])} kept)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
