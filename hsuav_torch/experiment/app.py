"""The Hydra experiment app: ``python -m hsuav_torch.run`` (console script ``hsuav-run``).

Config groups live in ``hsuav_torch/conf/`` (``conf/`` at the top of the repository links to it; a wheel ships
them as package data); the schema is :class:`hsuav_torch.experiment.config.ExperimentConfig`,
registered in Hydra's ConfigStore as ``base_config``, so unknown keys and wrong types fail at
composition and out-of-range values fail in :func:`hsuav_torch.experiment.validation.validate`, before any
simulation starts, with the key named.
"""

from __future__ import annotations

import logging
import math
import pickle
import signal
import sys
import textwrap
import threading
import traceback
from pathlib import Path

import hydra
import torch
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.errors import CompactHydraException
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from .config import ExperimentConfig
from ..errors import HsuavError
from .plan import resolve, to_schema
from .simulation import simulate
from .grid import ParameterGrid, point_config, point_result, point_signals
from ..sim.result import SimResult
from . import objective
from .callbacks import stop_marker
from .figures import FigureJob, available_processes, figure_options, write_figures
from .outputs import prepare_run_dir, write_atomic, write_json
from .progress import ProgressLog, progress_reporter
from .provenance import provenance
from .report import summarize
from .run_warnings import identical_points, nominal_trim, roundoff_metrics, short_run
from .tensorboard import TensorBoardLogger
from .trajectory import save_trajectory
from .tuning import AnyEvent, Pruner, Study, check_dependencies, sweep_study

__all__ = ["main", "hydra_main", "run_experiment", "write_outputs", "StopOnSignal", "JobError", "CONF_DIR"]

log = logging.getLogger(__name__)
CONF_DIR = str(Path(__file__).resolve().parents[1] / "conf")  # hsuav_torch/conf: package data, in a wheel too
ConfigStore.instance().store(name="base_config", node=ExperimentConfig)


def _group_options(group: str) -> str:
    """``${hsuav_options:<group>}`` in ``hsuav-run --help``: the options of config group ``group`` as Hydra finds
    them (every file of the group, a user's search path included), the one chosen first, so that the help never
    lags behind the config groups. Wrapped to the help's columns, continued under its descriptions."""
    from hydra.core.global_hydra import GlobalHydra

    options = sorted(GlobalHydra.instance().config_loader().get_group_options(group))
    chosen = HydraConfig.get().runtime.choices.get(group) if HydraConfig.initialized() else None
    overridden = HydraConfig.initialized() and any(
        str(o).lstrip("+~").partition("=")[0] == group for o in HydraConfig.get().overrides.task)
    if chosen in options:
        options.remove(chosen)
        options.insert(0, f"{chosen} ({'chosen' if overridden else 'default'})")
    return textwrap.fill(", ".join(options), width=120, initial_indent=" " * 16, subsequent_indent=" " * 16,
                         break_on_hyphens=False).lstrip()


OmegaConf.register_new_resolver("hsuav_options", _group_options, replace=True)


def _hparams(cfg: ExperimentConfig) -> dict:
    """What tells this run from the other runs of a sweep, for TensorBoard's HParams dashboard: the option chosen in
    every config group (``approximator``, ``ablation``, ``faults``, ``vehicle``, ...; Hydra's runtime choices),
    every overridden key with its value, the seed, and the main gains (their values, whatever set them)."""
    a = cfg.approximator
    hp: dict = {"seed": cfg.seed, "scenario": cfg.scenario.name, "approximator": a.name,
                **{loop: getattr(a, loop)._target_ or getattr(a, loop).kind for loop in ("loop1", "loop2", "loop3")},
                "batch_size": cfg.sim.batch_size, "k2": cfg.controller.k2, "k3": cfg.controller.k3,
                "tau2": cfg.controller.tau2, "tau3": cfg.controller.tau3, "gamma_w3": a.loop3.gamma_w,
                "sigma_w3": a.loop3.sigma_w, "uncertainty_aero": float(cfg.uncertainty.ranges.get("aero", 0.0))}
    if HydraConfig.initialized():
        hc = HydraConfig.get()
        hp.update({group: str(option) for group, option in hc.runtime.choices.items()
                   if not group.startswith("hydra") and option is not None})
        for item in hc.overrides.task:
            key, _, value = str(item).partition("=")
            hp[key.lstrip("+~")] = value
    return hp


def run_experiment(cfg: ExperimentConfig | DictConfig, out_dir: Path, stop: threading.Event | None = None,
                   study: Study | None = None) -> dict:
    """Run one configured experiment; write metrics.json, figures and TensorBoard events under ``out_dir``.

    The outputs of an earlier run in ``out_dir`` are removed first and the directory is checked to be writable,
    before the config is validated and anything is simulated. The TensorBoard events are written while the run goes
    (the HParams records of its configuration first); after it, metrics.json first, then trajectory.npz and the
    figures, each file atomically. The progress goes to a bar on a terminal, else to the log
    (:mod:`~hsuav_torch.experiment.progress`); a run that ends before anything happens, round-off metrics and grid
    points that agree to round-off are warned of once, in the log and metrics.json's ``warnings``
    (:mod:`~hsuav_torch.experiment.run_warnings`). ``stop`` (optional) ends the simulation early when set (see
    :func:`~hsuav_torch.experiment.simulation.simulate`); the outputs are then written for what was simulated. ``study``
    (a job of an Optuna sweep, :func:`~hsuav_torch.experiment.tuning.sweep_study`): the run is checked to fly the
    study's setting, pruned against its best value when ``objective.prune`` is set, and its trial gets the run's
    directory and pruning as user attributes. Returns the metrics.json content; ``summary["objective"]["value"]`` is
    the run's objective (:mod:`~hsuav_torch.experiment.objective`).
    """
    removed = prepare_run_dir(out_dir)
    if removed:
        log.info("removed the outputs of an earlier run in %s: %s", out_dir, ", ".join(removed))
    cfg = to_schema(cfg)
    plan = resolve(cfg)
    torch.manual_seed(cfg.seed)
    resolved = OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)
    write_json(out_dir / "config_resolved.json", resolved)
    duration = plan.duration
    progress = progress_reporter(cfg.sim.progress, cfg.sim.progress_interval_s, duration, plan.batch_size / cfg.sim.dt,
                                 log, _multirun_job())
    # said before the run, so that a sweep of runs that end before their first command can be stopped at once
    warnings = short_run(plan.scenario, nominal_trim(cfg.vehicle.preset, cfg.vehicle.aero_corrections, plan.mach,
                                                     plan.altitude), duration, cfg.controller.dt, cfg.faults,
                         cfg.scenario.duration)
    for message in warnings:
        log.warning(message)
    # TensorBoard is written while the run goes (flushed every logger.flush_s of wall time), not at its end: one
    # TensorBoard run per grid point (tensorboard/<point label>), or tensorboard/ itself without a grid.
    grid = plan.grid
    trial, pruner = _join_study(cfg, study, plan)
    loggers = _tensorboard_loggers(cfg, out_dir, grid) if cfg.logger.tensorboard else {}

    # the log lines also hear of every logged sample, so that their interval holds when 500 periods (simulate's
    # progress calls) take longer than it (a large batch)
    lines = progress if isinstance(progress, ProgressLog) else None

    def on_sample(t: float, signals: dict) -> None:
        for g, tb in loggers.items():
            tb.log_sample(t, signals if g is None else point_signals(signals, grid, g))
        if pruner is not None:
            pruner.on_sample(t, signals)
        if lines is not None:
            lines(t / duration)

    try:
        result = simulate(plan, progress=progress, stop=AnyEvent(stop, pruner and pruner.event),
                          on_sample=on_sample if loggers or pruner or lines else None,
                          on_screen=pruner.bound.set_feasible if pruner is not None else None)
    except BaseException:
        for tb in loggers.values():
            tb.log_hparams_end(None)
            tb.close()
        raise
    if progress is not None:
        progress.close(result.info["t_end_s"] / duration)
    result.info["warnings"] = warnings
    # stopped by the pruning (not by a signal, and before its end): the value is the pruning's bound
    if (pruner is not None and pruner.pruned is not None and result.partial
            and not (stop is not None and stop.is_set())):
        result.info.pop("interrupted", None)
        result.info["pruned"] = pruner.pruned
    summary = write_outputs(cfg, result, resolved, out_dir, loggers)
    if study is not None and trial is not None:
        pruned = result.info.get("pruned")
        study.record(trial, {"run_dir": str(out_dir), "n_diverged": summary["n_diverged"], "pruned": bool(pruned),
                             "pruned_at_s": pruned["at_s"] if pruned else None,
                             "best_at_start": pruner.best if pruner is not None else None})
    alpha = summary["channels"].get("alpha", {}).get("rms_deg", {}).get("mean", math.nan)
    log.info("%s: %d/%d feasible environments diverged (controller failures), %d infeasible; mean alpha RMS %.4g deg "
             "(feasible, not diverged), %.1f s wall; wrote %s", cfg.scenario.name, summary["n_failures"],
             summary["n_envs"] - summary["n_infeasible"], summary["n_infeasible"], alpha, summary["wall_time_s"],
             out_dir)
    for point in summary.get("grid", {}).get("points", ()):
        log.info("  grid point %s: %d/%d feasible diverged, mean alpha RMS %.4g deg, objective %.6g", point["label"],
                 point["n_failures"], point["n_envs"] - point["n_infeasible"],
                 point["channels"].get("alpha", {}).get("rms_deg", {}).get("mean", math.nan),
                 point["objective"]["value"])
    log.info("objective %.6g%s", summary["objective"]["value"],
             " (pruned: a lower bound on the full run's)" if summary["objective"].get("pruned") else "")
    return summary


def _join_study(cfg: ExperimentConfig, study: Study | None, plan):
    """(this job's trial, the pruner) of a job of an Optuna sweep: checks that the run flies the study's setting and
    reads the study's best value for ``objective.prune``; (None, None) outside a study (a plain run never prunes:
    there is nothing to compare it with)."""
    if study is None:
        if cfg.objective.prune:
            log.info("objective.prune=true outside an Optuna sweep: nothing to compare with, the run is not pruned")
        return None, None
    trial = study.own_trial(cfg)
    study.check_setting(cfg, tuple(trial.params) if trial is not None else study.params)
    if not cfg.objective.prune:
        return trial, None
    best = study.best_value()
    log.info("objective.prune: the study's best so far is %s", "none yet" if best is None else f"{best:.6g}")
    return trial, Pruner(plan, best)


def _multirun_job() -> tuple[int, str] | None:
    """(number, override dirname) of this job in a multirun, which labels its progress; None outside one."""
    if HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN:
        job = HydraConfig.get().job
        return job.num, job.override_dirname
    return None


def _tensorboard_loggers(cfg: ExperimentConfig, out_dir: Path, grid: ParameterGrid | None
                         ) -> dict[int | None, TensorBoardLogger]:
    """The run's TensorBoard loggers: {None: tensorboard/} without a grid, {g: tensorboard/<label of point g>} with
    one, so that TensorBoard lists every grid point as a run of its own (HParams included)."""
    return {g: _tensorboard_logger(cfg, out_dir, grid, g) for g in ([None] if grid is None else range(grid.size))}


def _tensorboard_logger(cfg: ExperimentConfig, out_dir: Path, grid: ParameterGrid | None, g: int | None
                        ) -> TensorBoardLogger:
    """The logger of the run (``g`` None) or of its grid point ``g``, with the HParams records of its start (the
    configuration of the run or of the point) on disk."""
    path = out_dir / "tensorboard" if g is None else out_dir / "tensorboard" / grid.label(g)
    tb = TensorBoardLogger(path, cfg.logger.flush_s, cfg.logger.weight_elements)
    hp = _hparams(cfg if g is None else point_config(cfg, grid.points[g]))
    if g is not None:
        hp.update({k: grid.points[g][k] for k in grid.keys}, grid_point=grid.label(g))
    tb.log_hparams_start(hp)
    return tb


def write_outputs(cfg: ExperimentConfig, result: SimResult, resolved: dict, out_dir: Path,
                  loggers: dict[int | None, TensorBoardLogger] | None = None) -> dict:
    """metrics.json (first), trajectory.npz, the figures, then the TensorBoard events of a finished or stopped run;
    returns the metrics.json content. ``resolved`` is the resolved config as a plain dict; ``loggers`` the loggers
    that streamed the run's samples (:func:`_tensorboard_loggers`; None: the samples are written from ``result``
    now).

    A grid run's metrics.json holds the whole batch's summary and, under ``grid.points``, one summary per point
    (its values, label and the overrides that fly it alone, then the keys of a run's metrics.json); its figures and
    TensorBoard events are written per point, in ``figures/<label>/`` and ``tensorboard/<label>/``."""
    grid: ParameterGrid | None = result.info.get("grid")
    summary = summarize(result, len(result.info["env_ids"]))
    summary["objective"] = _objective(cfg, result, result.info.get("pruned"))
    summary.update(seed=cfg.seed, scenario=cfg.scenario.name, approximator=cfg.approximator.name,
                   config=resolved, provenance=provenance(),
                   overrides=list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else [])
    # (grid point, its config, its result, its summary, its figure directory): the run itself without a grid
    parts = [(None, cfg, result, summary, out_dir / "figures")]
    if grid is not None:
        parts = []
        for g in range(grid.size):
            res = point_result(result, grid, g)
            point = {"index": g, "label": grid.label(g), "values": grid.points[g], "overrides": grid.overrides(g),
                     **summarize(res, grid.batch_size), "objective": _objective(cfg, res, None)}
            parts.append((g, point_config(cfg, grid.points[g]), res, point, out_dir / "figures" / grid.label(g)))
        summary["grid"] = {"keys": list(grid.keys), "batch_size": grid.batch_size, "points": [p[3] for p in parts]}
    found = roundoff_metrics(summary, cfg.objective.channels, cfg.sim.dtype)
    if grid is not None:
        found += identical_points(summary["grid"]["points"], cfg.sim.dtype)
    for message in found:
        log.warning(message)
    summary["warnings"] = list(result.info.get("warnings", ())) + found
    write_json(out_dir / "metrics.json", summary)
    if cfg.logger.trajectory and result.time.numel():
        title = (f"{cfg.scenario.name}, approximator={cfg.approximator.name}, B={len(result.info['env_ids'])}, "
                 f"seed={cfg.seed}, env 0")
        save_trajectory(result, out_dir / "trajectory.npz", title)
    drawn = [p for p in parts if cfg.logger.figures and p[2].time.numel()]
    jobs = [FigureJob(res, fig_dir, f"{cfg.scenario.name}, approximator={cfg.approximator.name}, "
                      f"B={cfg.sim.batch_size}, seed={cfg.seed}, env 0" + ("" if g is None else f", {grid.label(g)}"),
                      **figure_options(cfg.logger))
            for g, _, res, _, fig_dir in drawn]
    figs = dict(zip((p[0] for p in drawn), write_figures(jobs, available_processes(cfg.logger.figure_processes))))
    loggers = dict(loggers or {})
    if cfg.logger.tensorboard:
        for g, point_cfg, res, point_summary, _ in parts:
            _write_tensorboard(point_cfg, res, point_summary, figs.get(g, {}), loggers.get(g), out_dir, grid, g)
    return summary


def _objective(cfg: ExperimentConfig, result: SimResult, pruned: dict | None) -> dict:
    """metrics.json's ``objective`` of a run or a grid point (:func:`~hsuav_torch.experiment.objective.evaluate`).
    A pruned run's value is the pruning's lower bound on the full run's objective (``pruned``: when, the bound, the
    study's best it exceeded); the objective of the part simulated is kept as ``value_of_part``. The pruning bounds
    the run as a whole: the grid points of a pruned run (a seed grid) keep the objective of their part flown."""
    out = objective.evaluate(result.metrics, cfg.objective)
    if pruned is not None:
        out.update(value_of_part=out["value"], value=pruned["bound"], pruned=pruned)
    return out


def _write_tensorboard(cfg: ExperimentConfig, result: SimResult, summary: dict, figs: dict,
                       tb: TensorBoardLogger | None, out_dir: Path, grid: ParameterGrid | None, g: int | None) -> None:
    """The end-of-run TensorBoard events of a run (or of grid point ``g``, with ``cfg`` its point's config): the
    samples if they were not streamed (``tb`` None), W histograms, the summary text, the HParams metrics and status,
    and the figures."""
    if tb is None:
        tb = _tensorboard_logger(cfg, out_dir, grid, g)
        tb.log_signals(result)
    try:
        if result.time.numel():
            tb.log_histograms(result, cfg.logger.histograms)
        tb.log_summary(summary)
        tb.log_hparams_end(summary)
        for tag, path in figs.items():
            if path.suffix == ".png":  # TensorBoard shows PNG images; vector figures (logger.figure_format) stay files
                tb.log_figure_png(tag, path)
    finally:
        tb.close()


class JobError(CompactHydraException):
    """A job that failed on a known error (an invalid config, a run that cannot fit, an unwritable directory):
    Hydra prints its one-line message, without a traceback unless ``HYDRA_FULL_ERROR=1``. It carries only its
    message, so it crosses the process boundary of the joblib and submitit launchers."""


def main() -> None:
    """``python -m hsuav_torch.run`` / ``hsuav-run``: the Hydra app (:func:`hydra_main`). An Optuna sweep
    (``+tune=gains``) without its optional dependencies stops at once with the pip command that installs them."""
    try:
        check_dependencies(sys.argv[1:])
    except HsuavError as err:
        print(f"{type(err).__name__}: {err}", file=sys.stderr)
        sys.exit(1)
    hydra_main()


@hydra.main(version_base=None, config_path=CONF_DIR, config_name="config")
def hydra_main(cfg: DictConfig) -> float:
    """Hydra entry point: outputs go to the Hydra run directory (runs/<date>/<time>/). Returns the run's objective
    (``objective`` in the config; for a pruned trial the lower bound that pruned it), the value an Optuna sweep
    minimises; Hydra ignores it in a plain run.

    A failed job leaves ``error.txt`` (its traceback) and exits 1; in a multirun the other jobs go on and keep
    their results. A run stopped by SIGINT or SIGTERM writes its partial results and exits 128 + the signal
    number (130, 143), as a process killed by that signal would. In a multirun, the first signal asks every job
    to stop (:class:`~hsuav_torch.experiment.callbacks.SweepInterrupt`): a running job writes its partial results
    and fails with a :class:`JobError` that says so, a job not started yet is skipped, and the sweep exits 1."""
    hc = HydraConfig.get()
    out_dir = Path(hc.runtime.output_dir)
    marker = stop_marker(hc.sweep.dir) if hc.mode == RunMode.MULTIRUN else None
    with StopOnSignal(marker) as stop:
        try:
            if marker is not None and marker.exists():
                raise SweepStopped("not started: the sweep was asked to stop before this job began")
            summary = run_experiment(cfg, out_dir, stop.event, sweep_study(cfg))
        except KeyboardInterrupt:
            _interrupted_again(out_dir, stop)
        except Exception as err:
            if stop.again:  # the second signal, turned into another error where it landed (e.g. ImportError)
                _interrupted_again(out_dir, stop)
            _record_failure(out_dir, err)
            if isinstance(err, HsuavError):
                raise JobError(f"{type(err).__name__}: {err}") from err
            raise _picklable(err) from err
    if summary.get("interrupted"):
        message = f"interrupted at t = {summary['t_end_s']:.3f} s: partial results written to {out_dir}"
        log.error(message)
        if marker is not None:
            raise JobError(message)  # a failed job of the sweep, which goes on to skip the jobs not started
        sys.exit(128 + (stop.signum or signal.SIGINT))
    return float(summary["objective"]["value"])


def _interrupted_again(out_dir: Path, stop: "StopOnSignal") -> None:
    """Exit 128 + the signal after a second SIGINT/SIGTERM, which interrupts at once."""
    log.error("interrupted again while writing the outputs to %s: every file there is complete (metrics.json is "
              "written first), the ones not reached are missing", out_dir)
    sys.exit(128 + (stop.signum or signal.SIGINT))


def _record_failure(out_dir: Path, err: BaseException) -> None:
    """error.txt (the traceback) for the comparison tool; the one-line reason in a multirun job's log (a single run's
    is printed by Hydra)."""
    text = "".join(traceback.format_exception(err))
    try:
        write_atomic(out_dir / "error.txt", lambda tmp: tmp.write_text(text))
    except OSError as io:
        log.error("could not write %s: %s", out_dir / "error.txt", io)
    multirun = HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN
    log.log(logging.ERROR if multirun else logging.DEBUG, "%s: %s", type(err).__name__, err)


def _picklable(err: Exception) -> Exception:
    """``err`` itself if it survives pickling (what a parallel launcher does with a job's result), else a
    RuntimeError with its type and message: an exception that cannot be rebuilt would break the whole sweep."""
    try:
        pickle.loads(pickle.dumps(err))
        return err
    except Exception:
        return RuntimeError(f"{type(err).__name__}: {err}")


class SweepStopped(HsuavError):
    """A job of a sweep that was asked to stop before the job began."""


class StopOnSignal:
    """While active, the first SIGINT (Ctrl-C) or SIGTERM (a cluster's job kill) sets ``event``, which asks the run
    to stop after the current controller period: what was simulated is written out, marked partial. A second one
    interrupts at once (KeyboardInterrupt). ``signum`` is the first signal received, or None.

    With a sweep's stop ``marker`` (a multirun job), a signal also creates the marker, so that the sweep's other
    jobs stop too, and the appearance of the marker (a signal to the sweep's parent or to another job) sets
    ``event`` as a signal would; a thread looks for it every ``poll`` seconds. ``again`` is True once a second
    signal has interrupted."""

    def __init__(self, marker: Path | None = None, poll: float = 0.5) -> None:
        self.event, self.signum, self.marker, self.poll = threading.Event(), None, marker, poll
        self.again = False
        self._previous: dict = {}
        self._done = threading.Event()

    def __enter__(self) -> "StopOnSignal":
        self._previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        if self.marker is not None:
            threading.Thread(target=self._watch, name="sweep-stop-marker", daemon=True).start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        for s, handler in self._previous.items():
            signal.signal(s, handler)

    def _watch(self) -> None:
        while not self._done.wait(self.poll):
            if self.marker.exists():
                self.event.set()
                return

    def _handle(self, signum: int, frame: object) -> None:
        if self.event.is_set() and self.signum is not None:
            self.again = True
            raise KeyboardInterrupt(f"signal {signum}")
        self.signum = signum
        self.event.set()
        if self.marker is not None:
            try:
                self.marker.write_text(f"signal {signum}\n")
            except OSError as err:
                log.error("could not ask the sweep's other jobs to stop (%s): %s", self.marker, err)
