"""``python -m hsuav_torch.analyze``: the open-loop modes report (console script ``hsuav-analyze``), a Hydra app.

It trims and linearises the vehicle at ``condition`` (:func:`hsuav_torch.analysis.linearize`), classifies the modes
(:func:`hsuav_torch.analysis.modes`) of the nominal vehicle and of ``samples`` uncertain ones, sweeps one
condition variable (a root locus), and writes to the run directory (``runs/analyze/<date>/<time>/``):

* ``modes.md``: the tables (nominal modes, literal approximations, spread over the samples, sweep), also printed;
* ``modes.json``: every number of the tables, per environment, with the resolved config;
* ``linear_model.npz`` (nominal) and ``linear_models_samples.npz`` (the samples): A, B, C, D, the point, the names;
  ``linear_model_reduced.npz``: the nominal model on the 9 states of the tables (the neutral ones dropped);
* ``figures/root_locus.png`` (every run: the nominal eigenvalues, the samples' cloud, the sweep's locus) and, with a
  sweep, ``figures/real_parts.png`` (real parts against the swept variable: without a sweep it has no x axis).

The config is :class:`AnalyzeConfig` (primary config ``hsuav_torch/conf/analyze.yaml``, reusing the ``vehicle`` and
``uncertainty`` groups of ``hsuav-run``). An invalid value fails before anything is computed, with its key named;
a condition that cannot be trimmed fails with what to change.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.errors import CompactHydraException
from omegaconf import DictConfig, OmegaConf
from torch import Tensor

from . import _checks
from .analysis import (SWEEP_VARIABLES, LinearModel, ModeSet, approximation_table, import_control, linearize,
                       mode_summary, mode_table, modes, spread_table, sweep_modes, sweep_table)
from .analysis.closed_loop_linear import (CHANNELS, adapted_approximators, linearize_closed_loop,
                                          loop_margins, margins_sweep, margins_sweep_table, margins_table, slow_modes,
                                          step_response_check)
from .analysis.linearize import OUTPUTS
from .analysis.trim_envelope import TRIM_GRID_STEP_DEG, elevon_curve, trimmable_range
from .experiment.config import UncertaintyConfig, VehicleConfig
from .experiment.instantiate import build_uncertainty
from .errors import ConfigError, HsuavError
from .experiment.outputs import write_atomic, write_json
from .vehicle import PRESETS, STATE_NAMES, ControlInput, UncertaintySpec, VehicleState, WingedCone, named
from .vehicle import aero as _aero
from .vehicle.atmosphere import H_MAX, H_MIN
from .vehicle.trim import trim

__all__ = ["AnalyzeConfig", "ConditionConfig", "SweepConfig", "ClosedLoopConfig", "analyze", "closed_loop_report",
           "trim_report",
           "run_config", "validate", "main", "CONF_DIR"]

log = logging.getLogger(__name__)
CONF_DIR = str(Path(__file__).resolve().parent / "conf")
CONTROL_MODES = ("auto", "require", "off")
REPORTS = ("modes", "closed_loop", "trim", "all")
CLOSED_LOOP_WEIGHTS = ("init", "off", "adapted")


@dataclass
class ConditionConfig:
    """The flight condition of the report: every environment is trimmed there. Mach (4..24), altitude (m,
    US-1976 range), flight-path angle and velocity bank (deg; a bank is a steady turn)."""

    mach: float = 15.0
    altitude: float = 33_528.0
    gamma_deg: float = 0.0
    bank_deg: float = 0.0


@dataclass
class SweepConfig:
    """The root locus: the condition with ``variable`` (``mach``, ``altitude`` m, ``gamma_deg``, ``bank_deg``, or
    ``none``) set to each of ``values``. ``against``: the x axis of the real-parts figure, ``value`` or ``alpha``
    (the trim angle of attack). ``uncertainty``: sweep every uncertainty sample too (bands in that figure)."""

    variable: str = "mach"
    values: list[float] = field(default_factory=lambda: [8.0, 10.0, 12.0, 14.0, 15.0, 16.0, 18.0, 20.0, 22.0, 24.0])
    against: str = "value"
    uncertainty: bool = False


def _default_sweeps() -> dict[str, list[float]]:
    return {"k2": [5.0, 8.0, 11.0, 14.0, 20.0], "k3": [7.0, 10.0, 13.0, 16.0, 25.0],
            "tau3": [0.005, 0.01, 0.02, 0.04, 0.06], "actuator_tau": [0.009, 0.018, 0.036, 0.054]}


# closed_loop.sweep's names (no dots, so that a command line can add or drop one) -> the keys of margins_sweep
SWEEP_NAMES = {"k2": "controller.k2", "k3": "controller.k3", "tau2": "controller.tau2", "tau3": "controller.tau3",
               "actuator_tau": "actuator.tau"}


@dataclass
class ClosedLoopConfig:
    """The closed-loop report (``report=closed_loop`` or ``all``; docs/analysis.md): the loop of ``hsuav-run``'s config
    with the overrides ``run`` (e.g. ``[approximator=none, scenario=paper]``), the vehicle preset and the condition's
    Mach and altitude (level flight), linearised over one controller period at the trim
    (:func:`hsuav_torch.analysis.linearize_closed_loop`). ``weights``: ``init`` (the approximators' initial weights,
    frozen), ``off`` (no approximator, no robust term) or ``adapted`` (the weights after ``adapt_s`` seconds of the
    run's scenario, frozen; linearised at the trim even where it is no longer an equilibrium, its residual reported).
    ``channels``: where the loop is broken for the margins. ``sweep``: name -> values, each swept alone (``k2``,
    ``k3`` 1/s, ``tau2`` s (flight-path mode only), ``tau3`` s, ``actuator_tau`` s; ``+closed_loop.sweep.tau2=[...]``
    adds one, ``~closed_loop.sweep.k2`` drops one). ``step_deg``: the alpha (attitude mode) or gamma (flight-path mode) command step of the
    linear-against-nonlinear check, simulated for ``step_s`` seconds (0: no check)."""

    run: list[str] = field(default_factory=list)
    weights: str = "init"
    adapt_s: float = 5.0
    channels: list[str] = field(default_factory=lambda: ["delta_e", "delta_a", "delta_r", "throttle"])
    sweep: dict[str, list[float]] = field(default_factory=_default_sweeps)
    step_deg: float = 0.05
    step_s: float = 3.0


@dataclass
class AnalyzeConfig:
    """The modes report. ``samples``: uncertain environments drawn (from ``seed``) when the ``uncertainty`` group
    has ranges or overrides (1 otherwise). ``outputs``: the rows of C and D in the exported models (state names
    and :data:`hsuav_torch.analysis.OUTPUTS`). ``control``: ``auto`` checks the python-control round trip when the
    package is installed, ``require`` fails without it (``pip install -e .[analysis]``), ``off`` skips it.
    ``report``: ``modes`` (the open-loop modes), ``closed_loop`` (:class:`ClosedLoopConfig`), ``trim`` (the trim
    envelope: delta_e(alpha), every preset's trimmable alpha range, the spread over the samples; :func:`trim_report`)
    or ``all``."""

    seed: int = 0
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    uncertainty: UncertaintyConfig = field(default_factory=UncertaintyConfig)
    samples: int = 64
    condition: ConditionConfig = field(default_factory=ConditionConfig)
    sweep: SweepConfig = field(default_factory=SweepConfig)
    outputs: list[str] = field(default_factory=lambda: ["mach", "qbar", "n_z", "n_y"])
    control: str = "auto"
    figures: bool = True
    device: str = "cpu"
    report: str = "modes"
    closed_loop: ClosedLoopConfig = field(default_factory=ClosedLoopConfig)


ConfigStore.instance().store(name="analyze_base", node=AnalyzeConfig)


def _condition_error(key: str, value: object, name: str) -> ConfigError | None:
    """The range check of one condition variable (``name``: mach, altitude, gamma, bank; gamma and bank in deg)."""
    lo, hi = _aero.MACH_RANGE
    ranges = {"mach": (lambda v: lo <= v <= hi, f"a Mach number in [{lo:g}, {hi:g}] (the hypersonic fits)"),
              "altitude": (lambda v: H_MIN <= v <= H_MAX, f"an altitude in [{H_MIN:.0f}, {H_MAX:.0f}] m (US-1976)"),
              "gamma": (lambda v: abs(v) < 30, "a flight-path angle in deg with |value| < 30"),
              "bank": (lambda v: abs(v) < 80, "a bank angle in deg with |value| < 80")}
    valid, expected = ranges[name]
    return None if _checks.is_real(value, valid) else ConfigError(key, value, expected)


def validate(cfg: AnalyzeConfig) -> None:
    """Check every value of ``cfg``; raises :class:`~hsuav_torch.errors.ConfigError` naming the key."""
    if not _checks.is_integer(cfg.seed, 0, 2**63):
        raise ConfigError("seed", cfg.seed, "an integer in [0, 2**63)")
    if not _checks.is_integer(cfg.samples, 1, 100_001):
        raise ConfigError("samples", cfg.samples, "an integer in [1, 100000]")
    if cfg.vehicle.preset not in PRESETS:
        raise ConfigError("vehicle.preset", cfg.vehicle.preset, f"one of {sorted(PRESETS)}")
    c = cfg.condition
    for key, name in (("mach", "mach"), ("altitude", "altitude"), ("gamma_deg", "gamma"), ("bank_deg", "bank")):
        err = _condition_error(f"condition.{key}", getattr(c, key), name)
        if err is not None:
            raise err
    s = cfg.sweep
    if s.variable != "none":
        if s.variable not in SWEEP_VARIABLES:
            raise ConfigError("sweep.variable", s.variable, f"one of {sorted(SWEEP_VARIABLES)} or 'none'")
        if not s.values:
            raise ConfigError("sweep.values", list(s.values), "a non-empty list of values (or sweep.variable=none)")
        name = SWEEP_VARIABLES[s.variable][0]
        for i, v in enumerate(s.values):
            err = _condition_error(f"sweep.values[{i}]", v, name)
            if err is not None:
                raise err
    if s.against not in ("value", "alpha"):
        raise ConfigError("sweep.against", s.against, "'value' or 'alpha'")
    bad = [o for o in cfg.outputs if o not in STATE_NAMES and o not in OUTPUTS]
    if bad or len(set(cfg.outputs)) != len(cfg.outputs):
        raise ConfigError("outputs", list(cfg.outputs),
                          f"distinct names among the states {list(STATE_NAMES)} and the outputs {sorted(OUTPUTS)}")
    if cfg.control not in CONTROL_MODES:
        raise ConfigError("control", cfg.control, f"one of {list(CONTROL_MODES)}")
    _checks.device("device", cfg.device)
    if cfg.report not in REPORTS:
        raise ConfigError("report", cfg.report, f"one of {list(REPORTS)}")
    cl = cfg.closed_loop
    if cl.weights not in CLOSED_LOOP_WEIGHTS:
        raise ConfigError("closed_loop.weights", cl.weights, f"one of {list(CLOSED_LOOP_WEIGHTS)}")
    if not _checks.is_real(cl.adapt_s, lambda v: v >= 0):
        raise ConfigError("closed_loop.adapt_s", cl.adapt_s, "a duration >= 0 s")
    if not cl.channels or any(c not in CHANNELS for c in cl.channels) or len(set(cl.channels)) != len(cl.channels):
        raise ConfigError("closed_loop.channels", list(cl.channels), f"distinct names among {list(CHANNELS)}")
    for key, values in cl.sweep.items():
        if key not in SWEEP_NAMES:
            raise ConfigError(f"closed_loop.sweep.{key}", list(values), f"a name among {list(SWEEP_NAMES)}")
        if not values or not all(_checks.is_real(v, lambda x: x > 0) for v in values):
            raise ConfigError(f"closed_loop.sweep.{key}", list(values), "a non-empty list of positive numbers")
    if not _checks.is_real(cl.step_deg, lambda v: 0 <= abs(v) <= 0.5):
        raise ConfigError("closed_loop.step_deg", cl.step_deg, "a small command step in deg, |value| <= 0.5")
    if not _checks.is_real(cl.step_s, lambda v: 0 <= v <= 60):
        raise ConfigError("closed_loop.step_s", cl.step_s, "a duration in [0, 60] s")
    if cfg.report != "modes" and (c.gamma_deg != 0 or c.bank_deg != 0):
        raise ConfigError("condition.gamma_deg" if c.gamma_deg != 0 else "condition.bank_deg",
                          c.gamma_deg if c.gamma_deg != 0 else c.bank_deg,
                          "0 with report=closed_loop: the closed loop is linearised at a level trim")
    # the uncertainty group: UncertaintySpec checks names, ranges and overrides, with their keys
    _uncertainty(cfg)


def _uncertainty(cfg: AnalyzeConfig) -> UncertaintySpec:
    return build_uncertainty(cfg.uncertainty)


def _condition(cfg: AnalyzeConfig) -> dict:
    c = cfg.condition
    return {"mach": float(c.mach), "altitude": float(c.altitude), "gamma": math.radians(c.gamma_deg),
            "bank": math.radians(c.bank_deg)}


def _roundtrip(model: LinearModel) -> dict:
    """python-control's poles of environment 0 against the package's eigenvalues (largest distance of each pole
    to the nearest eigenvalue, s^-1)."""
    control = import_control("analyze control=require")
    sys_ = model.to_control(0)
    poles = np.asarray(sys_.poles())
    ev = model.eigenvalues()[0].cpu().numpy()
    err = max(float(np.min(np.abs(ev - p))) for p in poles)
    matrices = max(float(np.max(np.abs(getattr(sys_, k) - getattr(model, k)[0].cpu().numpy())))
                   for k in ("A", "B", "C", "D"))
    return {"package": "control", "version": control.__version__, "n_poles": len(poles),
            "max_pole_error": err, "max_matrix_error": matrices}


def _condition_text(cond: dict) -> str:
    return (f"Mach {cond['mach']:g}, altitude {cond['altitude']:g} m, γ = {math.degrees(cond['gamma']):g}°, "
            f"bank μ = {math.degrees(cond['bank']):g}°")


def analyze(cfg: AnalyzeConfig | DictConfig, out_dir: Path | None = None) -> dict:
    """Run the report of ``cfg`` (``report``: modes, closed_loop or all); write its files under ``out_dir`` (None:
    write nothing) and return the modes.json (closed_loop.json) content, with the markdown report under
    ``"markdown"``."""
    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_object(cfg)
    validate(cfg)
    if cfg.report == "closed_loop":
        return closed_loop_report(cfg, out_dir)
    if cfg.report == "trim":
        return trim_report(cfg, out_dir)
    summary = _modes_report(cfg, out_dir)
    if cfg.report == "all":
        for name, report in (("closed_loop", closed_loop_report), ("trim", trim_report)):
            part = report(cfg, out_dir)
            summary[name] = {k: v for k, v in part.items() if k != "markdown"}
            summary["markdown"] += "\n\n" + part["markdown"]
    return summary


def _modes_report(cfg: AnalyzeConfig, out_dir: Path | None) -> dict:
    """The open-loop modes report of a validated ``cfg`` (:func:`analyze` with ``report=modes``)."""
    cond = _condition(cfg)
    spec = _uncertainty(cfg)
    uncertain = bool(spec.ranges) or bool(spec.overrides)
    B = cfg.samples if uncertain else 1
    plant = WingedCone(cfg.vehicle.preset, B, spec, cfg.seed, cfg.vehicle.aero_corrections, device=cfg.device)
    nominal_plant = plant.nominal(1)
    outputs = list(cfg.outputs)
    nominal = linearize(nominal_plant, outputs=outputs, **cond)
    x0, u0 = named(VehicleState, nominal.x0), named(ControlInput, nominal.u0)
    nominal_modes = modes(nominal)
    samples: LinearModel | None = None
    sample_modes: ModeSet | None = None
    if uncertain:
        samples = linearize(plant, outputs=outputs, **cond)
        sample_modes = modes(samples)
    points = []
    if cfg.sweep.variable != "none":
        points = sweep_modes(plant if (uncertain and cfg.sweep.uncertainty) else nominal_plant, cfg.sweep.variable,
                             cfg.sweep.values, cond)
    roundtrip: dict | None = None
    if cfg.control == "require" or (cfg.control == "auto" and _has_control()):
        roundtrip = _roundtrip(nominal)

    title = (f"vehicle {cfg.vehicle.preset}" + ("" if cfg.vehicle.aero_corrections else " (printed fits)")
             + f", {_condition_text(cond)}")
    md = [f"# Open-loop modes: {title}", "",
          f"Trim: α = {math.degrees(float(x0.alpha[0])):.4f}°, "
          f"δe = {math.degrees(float(u0.delta_e[0])):.4f}°, "
          f"φ = {float(u0.throttle[0]):.4f}, V = {float(x0.V[0]):.2f} m/s. Reduced state "
          f"{', '.join(nominal_modes.states)}; {', '.join(nominal_modes.neutral_states)} are neutral "
          f"(eigenvalue 0: nothing depends on them).", "",
          "## Nominal vehicle", "", mode_table(nominal_modes), "",
          f"Classification score (mean participation of each eigenvalue in its mode's states): "
          f"{float(nominal_modes.score[0]):.3f}.", "",
          "## Literal approximations (from the entries of A)", "",
          approximation_table(nominal, nominal_modes, 0, nominal_plant.gravity), ""]
    if sample_modes is not None:
        md += [f"## Spread over {B} uncertainty samples (seed {cfg.seed}, each trimmed on its own)", "",
               f"Uncertainty: {dict(spec.ranges)} ({spec.distribution})"
               + (f", overrides {spec.overrides}" if spec.overrides else "") + ".", "",
               spread_table(sample_modes), "",
               f"Classification score: min {float(sample_modes.score.min()):.3f}, "
               f"median {float(sample_modes.score.median()):.3f}.", ""]
    if points:
        who = "environment 0 of the samples" if (uncertain and cfg.sweep.uncertainty) else "nominal vehicle"
        md += [f"## Sweep over {cfg.sweep.variable} ({who}; the other variables at the condition above)", "",
               sweep_table(points, cfg.sweep.variable), ""]
    if roundtrip is not None:
        md += [f"python-control {roundtrip['version']}: `LinearModel.to_control()` matrices equal A, B, C, D to "
               f"{roundtrip['max_matrix_error']:.1e}; its {roundtrip['n_poles']} poles equal the eigenvalues to "
               f"{roundtrip['max_pole_error']:.1e} s⁻¹.", ""]
    markdown = "\n".join(md)
    summary = {
        "condition": cond, "vehicle": cfg.vehicle.preset, "samples": B,
        "trim": {"alpha_rad": float(x0.alpha[0]), "delta_e_rad": float(u0.delta_e[0]),
                 "throttle": float(u0.throttle[0])},
        "nominal": mode_summary(nominal_modes),
        "samples_modes": mode_summary(sample_modes) if sample_modes is not None else None,
        "sweep": {"variable": cfg.sweep.variable,
                  "points": [{"value": p.value, "condition": p.condition, "error": p.error or None,
                              "alpha_rad": None if p.alpha is None else p.alpha.tolist(),
                              "modes": None if p.modes is None else mode_summary(p.modes)} for p in points]},
        "control_roundtrip": roundtrip,
        "config": OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True),
    }
    if out_dir is not None:
        _write(out_dir, cfg, summary, markdown, nominal, samples, points, sample_modes, nominal_modes)
    summary["markdown"] = markdown
    return summary


def _has_control() -> bool:
    try:
        import_control("analyze")
    except HsuavError:
        return False
    return True


def _write(out_dir: Path, cfg: AnalyzeConfig, summary: dict, markdown: str, nominal: LinearModel,
           samples: LinearModel | None, points: list, sample_modes: ModeSet | None, nominal_modes: ModeSet) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "modes.json", summary)
    write_atomic(out_dir / "modes.md", lambda tmp: tmp.write_text(markdown + "\n"))

    def savez(model: LinearModel):
        def write(tmp: Path) -> None:
            with open(tmp, "wb") as fh:
                np.savez(fh, **model.to_numpy())
        return write

    write_atomic(out_dir / "linear_model.npz", savez(nominal))
    write_atomic(out_dir / "linear_model_reduced.npz", savez(nominal.reduced()))
    if samples is not None:
        write_atomic(out_dir / "linear_models_samples.npz", savez(samples))
    if cfg.figures:
        import matplotlib.pyplot as plt

        from .analysis.plots import real_parts_figure, root_locus_figure
        fig_dir = out_dir / "figures"
        fig_dir.mkdir(exist_ok=True)
        title = f"vehicle {cfg.vehicle.preset}, {_condition_text(_condition(cfg))}"
        figs = {"root_locus": root_locus_figure(points, cfg.sweep.variable if points else "mach", sample_modes,
                                                nominal_modes, title=f"Open-loop eigenvalues: {title}")}
        if points:
            figs["real_parts"] = real_parts_figure(points, cfg.sweep.variable, cfg.sweep.against,
                                                   title=f"Real parts over {cfg.sweep.variable}: {title}")
        for name, fig in figs.items():
            write_atomic(fig_dir / f"{name}.png", lambda tmp, f=fig: f.savefig(tmp, format="png", dpi=120))
            plt.close(fig)

def run_config(cfg: AnalyzeConfig):
    """The :class:`~hsuav_torch.experiment.config.ExperimentConfig` of the closed-loop report: ``hsuav-run``'s config
    composed with ``closed_loop.run``, the vehicle preset and the condition's Mach and altitude (the user's overrides
    last, so that they win)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from .experiment.app import CONF_DIR as _run_conf  # noqa: F401 - registers the run's schema (base_config)
    from .experiment.simulation import as_experiment_config
    overrides = [f"vehicle.preset={cfg.vehicle.preset}", f"vehicle.aero_corrections={cfg.vehicle.aero_corrections}",
                 f"scenario.mach={float(cfg.condition.mach)}", f"scenario.altitude={float(cfg.condition.altitude)}",
                 *cfg.closed_loop.run]
    try:
        if GlobalHydra.instance().is_initialized():  # inside the Hydra app: its search path holds CONF_DIR
            composed = compose("config", overrides=overrides)
        else:
            with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
                composed = compose("config", overrides=overrides)
    except Exception as err:  # hydra's override and missing-option errors name the override
        raise ConfigError("closed_loop.run", list(cfg.closed_loop.run),
                          f"overrides of hsuav-run's config ({str(err).splitlines()[0]})") from None
    return as_experiment_config(composed)


def closed_loop_report(cfg: AnalyzeConfig, out_dir: Path | None = None) -> dict:
    """The closed-loop report of a validated ``cfg``: the linear model's slow eigenvalues, the margins table, the
    sweeps and the step-response check; writes closed_loop.md, closed_loop.json, closed_loop_model.npz under
    ``out_dir`` (None: nothing) and returns the json content with the markdown under ``"markdown"``."""
    cl = cfg.closed_loop
    run = run_config(cfg)
    weights: str | dict = cl.weights
    if cl.weights == "adapted":
        weights = adapted_approximators(run, cl.adapt_s)
    model = linearize_closed_loop(run, weights=weights, check_equilibrium=cl.weights != "adapted")
    margins = loop_margins(model, list(cl.channels))
    modes_ = slow_modes(model, 6)
    ev = model.eigenvalues()[0]
    what = {"init": "the approximators' initial weights, frozen (robust terms on)",
            "off": "no approximator and no robust term (the nominal DSC)",
            "adapted": f"the weights after {cl.adapt_s:g} s of the scenario, frozen"}[cl.weights]
    c = run.controller
    md = [f"# Closed loop, linearised: vehicle {cfg.vehicle.preset}, {_condition_text(_condition(cfg))}", "",
          f"Mode {model.mode} (scenario {run.scenario.name}), approximators {run.approximator.name}: {what}. "
          f"k1 = {c.k1:g}, k2 = {c.k2:g}, k3 = {c.k3:g} 1/s, tau2 = {c.tau2:g}, tau3 = {c.tau3:g} s, actuator tau = "
          f"{run.actuator.tau:g} s. Discrete time, dt = {model.dt:g} s; {len(model.state_names)} states. "
          f"Largest residual |F(s0) - s0| = {float(model.residual.abs().max()):.2e}.", "",
          f"Spectral radius max |z| = {float(ev.abs().max()):.9f}; the eigenvalues nearest the unit circle:", "",
          "| z | \\|z\\| − 1 | s = ln z / dt [1/s] | states (participation) |", "|---|---|---|---|"]
    for m in modes_:
        md.append(f"| {m['z'].real:.8f}{m['z'].imag:+.2e}j | {m['abs'] - 1:+.3e} | {m['s'].real:.4g}{m['s'].imag:+.4g}j | "
                  + ", ".join(f"{n} {p:.2f}" for n, p in m["states"]) + " |")
    md += ["", "## Loop-at-a-time margins at the actuator inputs", "", margins_table(margins), ""]
    sweeps = {}
    for name, values in cl.sweep.items():
        key = SWEEP_NAMES[name]
        if key == "controller.tau2" and model.mode != "flight_path":
            md += [f"(sweep of {key} skipped: tau2 acts in flight-path mode only)", ""]
            continue
        rows = margins_sweep(run, key, list(values), weights=weights if cl.weights != "adapted" else "init",
                             channels=list(cl.channels))
        sweeps[key] = rows
        md += [f"## Sweep of {key}", "", margins_sweep_table(rows, key), ""]
        md += [f"* {key} = {r['value']:g}: {r['error']}" for r in rows if "error" in r]
    step = None
    if cl.step_s > 0 and cl.step_deg != 0 and cl.weights != "adapted":
        command = "alpha_c" if model.mode == "attitude" else "gamma_c"
        outs = ("alpha", "q", "V", "delta_e_cmd") + (("gamma",) if model.mode == "flight_path" else ())
        chk = step_response_check(run, model, command, math.radians(cl.step_deg), cl.step_s, outs)
        step = {"command": command, "step_deg": cl.step_deg, "duration_s": cl.step_s, "error": chk.error,
                "peak": chk.peak}
        md += [f"## Step response: linear model against the nonlinear loop ({command} + {cl.step_deg:g}°, "
               f"{cl.step_s:g} s)", "", "| output | peak \\|nonlinear\\| | max \\|nonlinear − linear\\| | ratio |",
               "|---|---|---|---|"]
        md += [f"| {o} | {chk.peak[o]:.4g} | {chk.error[o]:.3g} | {chk.error[o] / chk.peak[o]:.2e} |"
               for o in outs if chk.peak[o] > 0]
        md.append("")
    markdown = "\n".join(md)

    def mdict(m):
        return {k: (v if not isinstance(v, float) or math.isfinite(v) else str(v)) for k, v in
                dataclasses.asdict(m).items()}

    summary = {"mode": model.mode, "weights": cl.weights, "dt": model.dt, "states": list(model.state_names),
               "spectral_radius": float(ev.abs().max()),
               "eigenvalues": {"re": ev.real.tolist(), "im": ev.imag.tolist()},
               "margins": {k: mdict(m) for k, m in margins.items()},
               "sweeps": {k: [{**{a: b for a, b in r.items() if a != "margins"},
                               **({"margins": {c: mdict(m) for c, m in r["margins"].items()}} if "margins" in r else {})}
                              for r in rows] for k, rows in sweeps.items()},
               "step_check": step, "run_overrides": list(cl.run)}
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        write_json(out_dir / "closed_loop.json", summary)
        write_atomic(out_dir / "closed_loop.md", lambda tmp: tmp.write_text(markdown + "\n"))

        def savez(tmp: Path) -> None:
            with open(tmp, "wb") as fh:
                np.savez(fh, **model.to_numpy())
        write_atomic(out_dir / "closed_loop_model.npz", savez)
    summary["markdown"] = markdown
    return summary


TRIM_TABLE_ALPHAS_DEG = (1.5, 2.0, 2.5, 3.0, 4.0, 5.0)
"""The angles of attack (deg) of the trim report's delta_e(alpha) table, after the level trim's own."""


def _range_text(r: dict[str, Tensor], i: int) -> str:
    lo, hi = float(r["low"][i]), float(r["high"][i])
    if not math.isfinite(lo):
        return "none"
    return f"{lo:.2f}…{hi:.2f}°" + ("" if bool(r["contiguous"][i]) else " (not contiguous)")


def trim_report(cfg: AnalyzeConfig, out_dir: Path | None = None) -> dict:
    """The trim-envelope report of a validated ``cfg`` (``report=trim``; docs/results.md "Flight envelope"): the
    nominal vehicle's moment-trim elevon over alpha, each preset's level trim and trimmable alpha range (|delta_e|
    <= the surface limit), and, with an uncertainty group, the spread of both over ``samples`` vehicles. Writes
    trim.md and trim.json under ``out_dir`` (None: nothing); returns the json content with the markdown under
    ``"markdown"``."""
    cond = _condition(cfg)
    mach, alt = cond["mach"], cond["altitude"]
    limit = _aero.DELTA_MAX_DEG
    spec = _uncertainty(cfg)
    nominal = WingedCone(cfg.vehicle.preset, 1, aero_corrections=cfg.vehicle.aero_corrections, device=cfg.device)
    level = trim(nominal, mach, alt)
    alphas = [math.degrees(float(level.alpha[0])), *TRIM_TABLE_ALPHAS_DEG]
    curve = elevon_curve(nominal, alphas, mach, alt)[0].tolist()
    md = [f"# Trim envelope: vehicle {cfg.vehicle.preset}, Mach {mach:g}, altitude {alt:g} m", "",
          f"Moment-trim elevon δe(α) (wings level, no rates, unclipped fits; "
          f"`hsuav_torch.analysis.trim_envelope.elevon_curve`); the first column is the level trim:", "",
          "| α [deg] | " + " | ".join(f"{a:.3f}" for a in alphas) + " |",
          "|---|" + "---|" * len(alphas),
          "| δe [deg] | " + " | ".join(f"{d:.2f}" for d in curve) + " |", "",
          f"## Presets: level trim and the α range the elevons trim (|δe| ≤ {limit:g}°, α within the fits' "
          f"{_aero.ALPHA_RANGE_DEG[0]:g}…{_aero.ALPHA_RANGE_DEG[1]:g}°, grid {TRIM_GRID_STEP_DEG:g}°)", "",
          "| preset | level trim α [deg] | level trim δe [deg] | trimmable α |", "|---|---|---|---|"]
    presets = {}
    for name in PRESETS:  # the report's own preset: its checked trim above; the others reported as they come out
        if name == cfg.vehicle.preset:
            p, t = nominal, level
        else:
            p = WingedCone(name, 1, aero_corrections=cfg.vehicle.aero_corrections, device=cfg.device)
            t = trim(p, mach, alt, check_validity=False, check_convergence=False)
        r = trimmable_range(p, limit, mach, alt)
        a, d = math.degrees(float(t.alpha[0])), math.degrees(float(t.delta_e[0]))
        presets[name] = {"level_alpha_deg": a, "level_delta_e_deg": d, "alpha_low_deg": float(r["low"][0]),
                         "alpha_high_deg": float(r["high"][0]), "contiguous": bool(r["contiguous"][0])}
        md.append(f"| {name} | {a:.4f} | {d:.4f} | {_range_text(r, 0)} |")
    md.append("")
    samples = None
    if spec.ranges or spec.overrides:
        B = cfg.samples
        plant = WingedCone(cfg.vehicle.preset, B, spec, cfg.seed, cfg.vehicle.aero_corrections, device=cfg.device)
        t = trim(plant, mach, alt, check_validity=False, check_convergence=False)
        converged = torch.stack([v.abs() for v in t.residuals.values()]).amax(0) < 1e-8
        r = trimmable_range(plant, limit, mach, alt)
        a, d, high = t.alpha.rad2deg(), t.delta_e.rad2deg(), r["high"]
        samples = {"n": B, "level_converged": int(converged.sum()), "level_alpha_deg": a.tolist(),
                   "level_delta_e_deg": d.tolist(), "alpha_low_deg": r["low"].tolist(), "alpha_high_deg": high.tolist(),
                   "contiguous": r["contiguous"].tolist()}
        md += [f"## Spread over {B} uncertainty samples (seed {cfg.seed})", "",
               f"Uncertainty: {dict(spec.ranges)} ({spec.distribution})"
               + (f", structured errors {sorted(spec.errors)}" if spec.errors else "") + ".", "",
               "| | min | median | max |", "|---|---|---|---|",
               f"| level trim α [deg] | {float(a.min()):.3f} | {float(a.median()):.3f} | {float(a.max()):.3f} |",
               f"| level trim δe [deg] | {float(d.min()):.2f} | {float(d.median()):.2f} | {float(d.max()):.2f} |",
               f"| highest trimmable α [deg] | {float(high.nanquantile(0)):.2f} | {float(high.nanmedian()):.2f} | "
               f"{float(high.nanquantile(1)):.2f} |", "",
               f"{int(converged.sum())} of {B} trim level flight; the trimmable α range is contiguous for "
               f"{int(r['contiguous'].sum())} of {B}.", ""]
    markdown = "\n".join(md)
    summary = {"condition": cond, "vehicle": cfg.vehicle.preset, "limit_deg": limit,
               "curve": {"alpha_deg": alphas, "delta_e_deg": curve}, "presets": presets, "samples": samples,
               "config": OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)}
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        write_json(out_dir / "trim.json", summary)
        write_atomic(out_dir / "trim.md", lambda tmp: tmp.write_text(markdown + "\n"))
    summary["markdown"] = markdown
    return summary


class AnalyzeError(CompactHydraException):
    """A report that failed on a known error (an invalid config, an untrimmable condition, a singular
    linearisation, a missing optional dependency): Hydra prints its one-line message, without a traceback unless
    ``HYDRA_FULL_ERROR=1``."""


@hydra.main(version_base=None, config_path=CONF_DIR, config_name="analyze")
def main(cfg: DictConfig) -> None:
    """Hydra entry point: writes the report to the run directory (``runs/analyze/<date>/<time>/``) and prints it."""
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        summary = analyze(cfg, out_dir)
    except HsuavError as err:
        raise AnalyzeError(f"{type(err).__name__}: {err}") from err
    sys.stdout.write(summary["markdown"] + "\n")
    log.info("wrote %s", out_dir)


if __name__ == "__main__":
    main()
