"""The Hydra experiment app: ``python -m hsuav_torch.run`` (console script ``hsuav-run``)."""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from ..sim.plant import ActuatedPlant
from ..sim.result import SignalRecorder, SimResult
from ..vehicle import ActuatorParams, UncertaintySpec, WingedCone, get_preset, trim
from ..vehicle.dynamics import INPUT_NAMES, STATE_NAMES
from .figures import plot_inputs, plot_states
from .provenance import provenance
from .tensorboard import TensorBoardLogger

__all__ = ["main", "run_experiment"]

log = logging.getLogger(__name__)
CONF_DIR = str(Path(__file__).resolve().parents[2] / "conf")


def _stats(v: torch.Tensor) -> dict[str, float]:
    v = v.double()
    return {"mean": float(v.mean()), "std": float(v.std(unbiased=False)), "p50": float(v.quantile(0.5)),
            "p95": float(v.quantile(0.95)), "max": float(v.max())}


def simulate_open_loop(cfg: DictConfig) -> SimResult:
    """Open-loop flight from the nominal trim, inputs held at trim, for every environment."""
    dtype = {"float32": torch.float32, "float64": torch.float64}[cfg.sim.dtype]
    vehicle = WingedCone(get_preset(cfg.vehicle.preset), cfg.sim.batch_size,
                         UncertaintySpec(dict(cfg.uncertainty.ranges), cfg.uncertainty.distribution),
                         cfg.seed, device=cfg.sim.device, dtype=dtype)
    t0 = trim(vehicle.nominal(1), mach=cfg.scenario.mach, altitude=cfg.scenario.altitude)
    plant = ActuatedPlant(vehicle, ActuatorParams(**cfg.actuator))
    B = cfg.sim.batch_size
    u = t0.u.to(vehicle.device, dtype).expand(B, 4).contiguous()
    s = plant.initial_state(t0.x.to(vehicle.device, dtype).expand(B, 12), u)
    n_steps = round(cfg.sim.duration / cfg.sim.dt)
    every = max(1, round(cfg.sim.log_dt / cfg.sim.dt))
    rec = SignalRecorder(n_steps // every + 1)
    alpha0 = t0.alpha.item()
    departure = torch.full((B,), float("nan"), dtype=torch.float64)
    max_dev = torch.zeros(B, dtype=torch.float64)
    start = time.perf_counter()
    for k in range(n_steps + 1):
        x, uu = plant.split(s)
        dev = (x[:, 6] - alpha0).abs().double().cpu()
        max_dev = torch.maximum(max_dev, dev)
        departure = torch.where(torch.isnan(departure) & (dev > math.radians(1.0)),
                                torch.tensor(k * cfg.sim.dt, dtype=torch.float64), departure)
        if k % every == 0:
            rec.record(k * cfg.sim.dt, x=(x, STATE_NAMES), u=(uu, INPUT_NAMES))
        if k < n_steps:
            s = plant.step(s, u, cfg.sim.dt)
    wall = time.perf_counter() - start
    metrics = {"max_abs_alpha_deviation_deg": max_dev * 180.0 / math.pi,
               "departure_time_s": departure, "fit_range_exit_steps": vehicle.validity_exits.cpu()}
    return rec.result(metrics=metrics, info={"wall_time_s": wall, "env_steps": B * n_steps,
                                             "trim_alpha_deg": math.degrees(alpha0),
                                             "trim_delta_e_deg": math.degrees(t0.delta_e.item()),
                                             "trim_throttle": t0.throttle.item()})


def run_experiment(cfg: DictConfig, out_dir: Path) -> dict:
    """Run the configured scenario and write metrics.json, figures, TensorBoard events under ``out_dir``."""
    torch.manual_seed(cfg.seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = simulate_open_loop(cfg)
    finite = {k: v[torch.isfinite(v)] for k, v in result.metrics.items()}
    metrics = {
        "n_envs": cfg.sim.batch_size, "n_diverged": 0, "partial": result.partial,
        "wall_time_s": result.info["wall_time_s"], "env_steps": result.info["env_steps"],
        "scenario": cfg.scenario.name, "seed": cfg.seed, "info": result.info,
        "open_loop": {k: (_stats(v) if v.numel() else None) for k, v in finite.items()},
        "n_departed": int(torch.isfinite(result.metrics["departure_time_s"]).sum()),
        "config": OmegaConf.to_container(cfg, resolve=True), "provenance": provenance(),
    }
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(exist_ok=True)
    title = f"{cfg.scenario.name}: Mach {cfg.scenario.mach}, h = {cfg.scenario.altitude / 1000:.1f} km (env 0)"
    figs = {"states": plot_states(result, fig_dir / "states.png", title=title),
            "inputs": plot_inputs(result, fig_dir / "inputs.png", title=title)}
    tb = TensorBoardLogger(out_dir / "tensorboard")
    tb.log_signals(result)
    tb.log_metric_stats({k: v for k, v in metrics["open_loop"].items() if v is not None})
    for tag, path in figs.items():
        tb.log_figure_png(tag, path)
    tb.close()
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    log.info("wrote %s", out_dir)
    return metrics


@hydra.main(version_base=None, config_path=CONF_DIR, config_name="config")
def main(cfg: DictConfig) -> None:
    """Hydra entry point: outputs go to the Hydra run directory (runs/<date>/<time>/)."""
    run_experiment(cfg, Path(HydraConfig.get().runtime.output_dir))
