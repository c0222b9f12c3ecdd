"""Structured configuration: the schema of every Hydra config group (dataclasses, nothing else).

The dataclasses are registered in Hydra's ConfigStore by :mod:`hsuav_torch.experiment.app`, so a
typo or a wrong type is rejected at start-up with the key named; :func:`hsuav_torch.experiment.validation.validate`
checks ranges and :func:`hsuav_torch.experiment.plan.resolve` turns a config into the run's plan.
Angles in configs are in degrees where the name says ``_deg``; everything else is SI.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..control.dsc import ControllerParams
from ..sim.closed_loop import Envelope
from ..sim.faults import FaultSpec
from ..vehicle.actuators import ActuatorParams

__all__ = ["LoopApproximatorConfig", "ApproximatorConfig", "ScenarioConfig", "SimConfig", "FeasibilityConfig",
           "VehicleConfig", "UncertaintyConfig", "LoggerConfig", "ObjectiveConfig", "ExperimentConfig",
           "OBJECTIVE_CHANNELS"]


@dataclass
class LoopApproximatorConfig:
    """Approximator of one backstepping step (see :mod:`hsuav_torch.approximators`).

    ``inputs`` name the features X (see ``hsuav_torch.control.dsc.FEATURES``), each divided by its
    ``scales`` entry (SI units, rad) so that X is O(1); the RBF centres lie on a grid over [-1, 1].
    """

    kind: str = "mlp"
    # Any Approximator subclass by its dotted path (e.g. my_module.MyApprox), instead of a registered kind; it gets the
    # keys below that its constructor names, and those of params (hsuav_torch.experiment.instantiate).
    _target_: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    inputs: list[str] = field(default_factory=lambda: ["alpha", "beta", "mu"])
    scales: list[float] = field(default_factory=lambda: [0.035, 0.0175, 0.35])
    hidden: int = 8
    activation: str = "sigmoid"
    init_scale: float = 0.5
    centres_per_dim: int = 3
    width: float = 1.0
    gamma_w: float = 10.0
    gamma_v: float = 1.0
    gamma_c: float = 0.5
    gamma_s: float = 0.1
    sigma_w: float = 0.01
    sigma_v: float = 0.01
    sigma_c: float = 0.01
    sigma_s: float = 0.01
    modification: str = "sigma"
    normalize: bool = False
    freeze_on_saturation: bool = False
    adapt: bool = True  # False: the weights stay at their initial values (a baseline: robust term, no learning)
    robust: bool = True
    eta: float = 1.0
    c0: float = 0.5


def _loop1() -> LoopApproximatorConfig:
    return LoopApproximatorConfig(inputs=["z_gamma", "z_chi", "alpha", "mu"], scales=[0.0035, 0.0035, 0.035, 0.35],
                                  gamma_w=1.0, gamma_v=0.1, c0=0.5)


def _loop3() -> LoopApproximatorConfig:
    return LoopApproximatorConfig(inputs=["alpha", "beta", "delta_e"], scales=[0.035, 0.0175, 0.087], c0=2.0)


@dataclass
class ApproximatorConfig:
    """One approximator per step: loop1 (flight path -> alpha_d, mu_d), loop2 (attitude), loop3 (rates)."""

    name: str = "mlp"
    loop1: LoopApproximatorConfig = field(default_factory=_loop1)
    loop2: LoopApproximatorConfig = field(default_factory=LoopApproximatorConfig)
    loop3: LoopApproximatorConfig = field(default_factory=_loop3)


@dataclass
class ScenarioConfig:
    """A command scenario from :data:`hsuav_torch.sim.scenarios.SCENARIOS`, with its own parameters, or the user's own
    by ``_target_`` (a callable taking ``params`` as keywords and returning a Scenario; ``name`` then labels it and
    must not be a built-in's; :func:`~hsuav_torch.experiment.instantiate.build_scenario`).

    The scenario fixes the controller mode: ``attitude`` ([alpha, beta, mu] commands) or
    ``flight_path`` ([gamma, chi] commands through step 1)."""

    name: str = "manoeuvre"
    _target_: str = ""
    mach: float = 15.0
    altitude: float = 33_528.0
    duration: float = 30.0
    params: dict[str, Any] = field(default_factory=dict)


@dataclass
class FeasibilityConfig:
    """The feasibility screen run before a simulation (:mod:`hsuav_torch.sim.feasibility`)."""

    screen: bool = True  # trim every sampled vehicle over the scenario's commands before the run
    # What to do with an infeasible vehicle: "keep" flies it (reported apart in metrics.json, left out of the
    # statistics and the objective); "resample" replaces it by the next environment indices past the batch's
    # (metrics.json's feasibility.env_ids records the ones flown) until a feasible one is found.
    infeasible: str = "keep"
    # deg of every surface's travel that a vehicle must keep beyond the steady trims the screen computes (the pitch
    # trim at every commanded alpha; the steady flight, turn and sideslip trims): the authority the controller needs
    # for the transients, since the alpha steps and the +-15 deg bank reversals take up to ~7-10 deg of differential
    # elevon for a moment (nominal vehicle: peak |delta_a| 9.9 deg). A vehicle that trims only within the last 3 deg
    # of its 20 deg cannot fly the manoeuvre whatever the controller, and is screened out rather than counted as a
    # controller failure. The one declared margin: README and docs/benchmark_method.md say the same.
    margin_deg: float = 3.0
    max_resample_rounds: int = 20


@dataclass
class SimConfig:
    dt: float = 0.002  # plant step (s)
    duration: float | None = None  # s, a multiple of controller.dt; None: the scenario's duration
    batch_size: int = 1
    # Environment indices of the batch (empty: 0 .. batch_size - 1). Every draw of environment i (its
    # uncertainty multipliers, its sensor noise) is a function of (seed, i) alone, so sim.env_ids=[24]
    # sim.batch_size=1 reruns environment 24 of a Monte-Carlo batch on its own (see its divergence record).
    env_ids: list[int] = field(default_factory=list)
    device: str = "cpu"
    dtype: str = "float64"
    log_dt: float = 0.02  # s between logged samples, a multiple of controller.dt; 0 disables trajectory logging
    integrator: str = "rk4"
    # Fast path: the controller period as one compiled graph, kept on disk (docs/performance.md). "auto": compiled
    # when a compiled period of this structure is on disk, or when the run's eager time (measured over its first
    # periods) would exceed a compile; true: always; false: never (eager).
    compile: str = "auto"
    progress: bool = True  # a tqdm bar while a run goes, when its stderr is a terminal (the app)
    progress_interval_s: float = 30.0  # s of wall time between progress log lines when stderr is not a terminal
    # Per period, the true lumped uncertainty Delta_i of steps 2, 3 against the approximators' N_i (metrics.json:
    # delta<i>_rms, n<i>_error_rms, n<i>_error_ratio; Delta2/Delta3 signals): one more plant evaluation per period.
    approximation_metrics: bool = True
    envelope: Envelope = field(default_factory=Envelope)
    feasibility: FeasibilityConfig = field(default_factory=FeasibilityConfig)


@dataclass
class VehicleConfig:
    preset: str = "light"
    aero_corrections: bool = True


@dataclass
class UncertaintyConfig:
    """Relative ranges per parameter group, amplitudes of structured errors (see :class:`hsuav_torch.UncertaintySpec`
    and :data:`hsuav_torch.vehicle.uncertainty.STRUCTURED_ERRORS`), and explicit values for chosen environments
    (``overrides: {"3": {"Cm_control": 0.1}}``). ``_target_``: an uncertainty family of one's own, a subclass of
    UncertaintySpec built with these keys and ``params`` (:func:`~hsuav_torch.experiment.instantiate.build_uncertainty`)."""

    ranges: dict[str, float] = field(default_factory=dict)
    distribution: str = "uniform"
    overrides: dict[str, dict[str, float]] = field(default_factory=dict)
    errors: dict[str, float] = field(default_factory=dict)
    _target_: str = ""
    params: dict[str, Any] = field(default_factory=dict)


@dataclass
class LoggerConfig:
    """What a run writes besides metrics.json."""

    tensorboard: bool = True
    figures: bool = True
    trajectory: bool = True  # trajectory.npz: the logged signals, redrawn by hsuav-plot without simulating
    histograms: int = 50  # W3 histograms over the run
    flush_s: float = 5.0  # s of wall time between writes of the TensorBoard events while a run goes
    weight_elements: bool = True  # a trace per adapted weight (the multi-line W3 charts); false: histograms, norms
    figure_processes: int = 0  # processes drawing the figures (forked, Linux): 0, one per CPU the run may use
    figure_format: str = "png"  # png, pdf, svg or eps (pdf, svg, eps: vector); hsuav_torch.experiment.figures
    figure_dpi: float | None = None  # dots per inch; null: the style's savefig.dpi, else 110
    figure_titles: bool = True  # the run's description over each figure; false for a paper (its caption says it)
    figure_style: str = ""  # a matplotlib style name or the path of an .mplstyle / rcParams file; "": the defaults


OBJECTIVE_CHANNELS = ("alpha", "beta", "mu", "gamma", "chi")  # tracked angles (deg); gamma, chi in flight-path mode


@dataclass
class ObjectiveConfig:
    """The run's scalar objective (lower is better): what the app's ``main`` returns, what an Optuna study minimises
    (``+tune=gains``), and metrics.json's ``objective`` (per grid point too); docs/tuning.md.

    ``J = (1/B) sum_i J_i`` over the run's B environments, with ``J_i = sum_c RMS_c,i + effort_weight * effort_i +
    rate_weight * rate_i`` for an environment that stayed in the envelope (RMS_c,i: the tracking error of channel c in
    ``channels``, deg; effort_i, rate_i: the RMS surface deflection from trim (deg) and its rate (deg/s) over the
    three surfaces: metrics ``<c>_rms_deg``, ``effort_rms_deg``, ``rate_rms_deg_s``) and ``J_i = divergence_value``
    for one that diverged. ``prune``: in an Optuna sweep with a study storage, stop a run once its objective is
    certain to exceed the study's best (a lower bound from every controller period so far; needs ``sim.log_dt`` =
    ``controller.dt``); the trial's value is then that bound (hsuav_torch.experiment.objective)."""

    channels: list[str] = field(default_factory=lambda: ["alpha"])
    effort_weight: float = 0.0  # per deg of effort RMS
    rate_weight: float = 5e-4  # per deg/s of surface-rate RMS: at the paper's gains, about the alpha RMS term
    divergence_value: float = 1000.0  # J_i of a diverged environment
    prune: bool = False


@dataclass
class ExperimentConfig:
    """A run. ``grid`` (optional) varies controller and approximator numbers in one batch: ``{"controller.k2": [8, 11,
    14], ...}`` (or nested, ``{"controller": {"k2": [...]}}``) flies every combination with ``sim.batch_size``
    environments each (:mod:`hsuav_torch.experiment.grid`)."""

    seed: int = 0
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    uncertainty: UncertaintyConfig = field(default_factory=UncertaintyConfig)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    approximator: ApproximatorConfig = field(default_factory=ApproximatorConfig)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    faults: FaultSpec = field(default_factory=FaultSpec)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    grid: dict[str, Any] = field(default_factory=dict)
