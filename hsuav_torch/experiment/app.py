"""The Hydra experiment app: ``python -m hsuav_torch.run`` (console script ``hsuav-run``).

Config groups live in ``conf/``; the schema is :class:`hsuav_torch.config.ExperimentConfig`,
registered in Hydra's ConfigStore as ``base_config``, so unknown keys and wrong types fail at
composition and out-of-range values fail in :func:`hsuav_torch.config.validate`, before any
simulation starts, with the key named.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import signal
import sys
import threading
import traceback
from pathlib import Path

import hydra
import torch
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from ..config import ExperimentConfig
from ..sim.closed_loop import as_experiment_config, simulate
from .figures import paper_figures
from .provenance import provenance
from .report import summarize
from .tensorboard import TensorBoardLogger

__all__ = ["main", "run_experiment", "CONF_DIR"]

log = logging.getLogger(__name__)
CONF_DIR = str(Path(__file__).resolve().parents[2] / "conf")
ConfigStore.instance().store(name="base_config", node=ExperimentConfig)


def _hparams(cfg: ExperimentConfig) -> dict:
    a = cfg.approximator
    return {"approximator": a.name, "loop1": a.loop1.kind, "loop2": a.loop2.kind, "loop3": a.loop3.kind,
            "scenario": cfg.scenario.name, "seed": cfg.seed, "batch_size": cfg.sim.batch_size,
            "k2": cfg.controller.k2, "k3": cfg.controller.k3, "tau2": cfg.controller.tau2,
            "tau3": cfg.controller.tau3, "gamma_w3": a.loop3.gamma_w, "sigma_w3": a.loop3.sigma_w,
            "robust3": a.loop3.robust, "modification3": a.loop3.modification,
            "uncertainty_aero": float(cfg.uncertainty.ranges.get("aero", 0.0))}


def run_experiment(cfg: ExperimentConfig | DictConfig, out_dir: Path, stop: threading.Event | None = None) -> dict:
    """Run one configured experiment; write metrics.json, figures and TensorBoard events under ``out_dir``.

    ``stop`` (optional) ends the simulation early when set (see :func:`~hsuav_torch.sim.closed_loop.simulate`); the
    outputs are then written for what was simulated. Returns the metrics.json content.
    """
    cfg = as_experiment_config(cfg)
    torch.manual_seed(cfg.seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    resolved = OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)
    (out_dir / "config_resolved.json").write_text(json.dumps(resolved, indent=2))
    progress = None
    multirun = HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN
    duration = cfg.sim.duration if cfg.sim.duration is not None else cfg.scenario.duration
    if cfg.sim.progress and sys.stderr.isatty() and not multirun and duration >= 5.0:
        from tqdm import tqdm

        bar = tqdm(total=100, desc="simulating", unit="%")

        def progress(frac: float) -> None:
            bar.n = round(100 * frac)
            bar.refresh()

    result = simulate(cfg, progress=progress, stop=stop)
    if progress is not None:
        progress(result.info["t_end_s"] / duration)
        bar.close()
    summary = summarize(result, cfg.sim.batch_size)
    summary.update(seed=cfg.seed, scenario=cfg.scenario.name, approximator=cfg.approximator.name,
                   config=resolved, provenance=provenance(),
                   overrides=list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else [])
    title = (f"{cfg.scenario.name}, approximator={cfg.approximator.name}, B={cfg.sim.batch_size}, "
             f"seed={cfg.seed}, env 0")
    figs = {}
    if cfg.logger.figures and result.time.numel():
        figs = paper_figures(result, out_dir / "figures", title=title)
    if cfg.logger.tensorboard:
        tb = TensorBoardLogger(out_dir / "tensorboard")
        if result.time.numel():
            tb.log_signals(result)
            tb.log_weights(result, cfg.logger.histograms)
        tb.log_metric_stats(summary)
        tb.log_hparams(_hparams(cfg), summary)
        for tag, path in figs.items():
            tb.log_figure_png(tag, path)
        tb.close()
    (out_dir / "metrics.json").write_text(json.dumps(summary, indent=2, allow_nan=True))
    alpha = summary["channels"].get("alpha", {}).get("rms_deg", {}).get("mean", math.nan)
    log.info("%s: %d/%d diverged, mean alpha RMS %.4g deg, %.1f s wall; wrote %s", cfg.scenario.name,
             summary["n_diverged"], summary["n_envs"], alpha, summary["wall_time_s"], out_dir)
    return summary


@hydra.main(version_base=None, config_path=CONF_DIR, config_name="config")
def main(cfg: DictConfig) -> None:
    """Hydra entry point: outputs go to the Hydra run directory (runs/<date>/<time>/)."""
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    stop = threading.Event()
    previous = {s: signal.signal(s, functools.partial(_request_stop, stop)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        summary = run_experiment(cfg, out_dir, stop)
    except Exception as err:
        # Recorded for the comparison tool; Hydra reports the failure and goes on with the other jobs.
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "error.txt").write_text("".join(traceback.format_exception(err)))
        log.error("%s: %s", type(err).__name__, err)
        raise
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if summary.get("interrupted"):
        log.error("interrupted at t = %.3f s: partial results written to %s", summary["t_end_s"], out_dir)
        sys.exit(130)


def _request_stop(stop: threading.Event, signum: int, frame: object) -> None:
    """The first SIGINT (Ctrl-C) or SIGTERM (a cluster's job kill) asks the run to stop after the current controller
    period: what was simulated is written out, marked partial. A second one interrupts at once."""
    if stop.is_set():
        raise KeyboardInterrupt(f"signal {signum}")
    stop.set()
