"""Gain tuning with Optuna through Hydra's Optuna sweeper plugin (``+tune=gains``; docs/tuning.md).

The plugin (hydra-optuna-sweeper) asks the study for trials, flies each as a job of the app and tells the study the
value the job returns: the run's objective (:mod:`~hsuav_torch.experiment.objective`). This module is what a job adds
to that: it finds the study the sweep writes to (``hydra.sweeper.storage``, ``hydra.sweeper.study_name``), refuses to
add its trial to a study of another setting (a study compares one scenario, batch, duration, seed, objective), reads
the study's best value for the pruning of ``objective.prune``, and records on its trial where its outputs are and
whether it was pruned (trial user attributes ``run_dir``, ``n_diverged``, ``pruned``, ``pruned_at_s``,
``best_at_start``). The plugin cannot mark a trial PRUNED (a job only returns a value): a pruned trial is COMPLETE,
its value the certain lower bound on its objective that exceeded the best, and ``pruned`` true.

Optuna is imported here only, and only in an Optuna sweep; without it (or without the plugin) ``+tune=gains`` stops
at once with the pip command that installs it (:func:`check_dependencies`).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import logging
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from .config import ExperimentConfig
from ..errors import ConfigError, MissingDependencyError
from .grid import flatten_grid
from .objective import RunningBound
from .plan import RunPlan

__all__ = ["check_dependencies", "StudyStorage", "Study", "sweep_study", "Pruner", "AnyEvent", "SETTING_ATTR"]

log = logging.getLogger(__name__)
SETTING_ATTR = "hsuav_setting"  # the study's user attribute: the config its trials share, as JSON
_SWEEPER = "hydra_plugins.hydra_optuna_sweeper"
# Config keys that do not change a trial's value: they may differ between the jobs of one study.
_NOT_SETTING = ("logger", "sim.progress", "sim.progress_interval_s", "objective.prune")


def _optuna_sweep_requested(argv: Sequence[str]) -> str | None:
    """The command-line argument that selects the Optuna sweeper (``+tune=...``, ``hydra/sweeper=optuna`` or ``gains``), or None."""
    for arg in argv:
        key, _, value = arg.lstrip("+~").partition("=")
        if key == "tune" and value not in ("", "null") or key == "hydra/sweeper" and value in ("optuna", "gains"):
            return arg
    return None


def check_dependencies(argv: Sequence[str]) -> None:
    """Raise :class:`~hsuav_torch.errors.MissingDependencyError` (the extra ``tune``) when ``argv`` asks for an Optuna
    sweep and the sweeper plugin or Optuna is missing, or does not import; a plain run imports neither."""
    arg = _optuna_sweep_requested(argv)
    if arg is None:
        return
    for module, package in ((_SWEEPER, "hydra-optuna-sweeper"), ("optuna", "optuna")):
        if importlib.util.find_spec(module) is None:
            raise MissingDependencyError(package, arg, "tune")
    try:
        importlib.import_module(f"{_SWEEPER}._impl")
    except ImportError as err:  # installed, but an Optuna the plugin cannot use (1.3.0 declares optuna < 3)
        raise MissingDependencyError(f"optuna>=2.10,<3 (the installed one does not import in hydra-optuna-sweeper: "
                                     f"{err})", arg, "tune") from err


class StudyStorage(Callback):
    """Hydra callback of ``+tune=gains``: creates the directory of a SQLite study storage (``sqlite:///runs/tune/...``)
    before the sweeper opens it (SQLite creates the file, not its directories)."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        """Create the parent directory of ``hydra.sweeper.storage`` when it is a SQLite file."""
        url = OmegaConf.select(config, "hydra.sweeper.storage")
        if isinstance(url, str) and url.startswith("sqlite:///") and url != "sqlite:///:memory:":
            Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)


@dataclass
class Study:
    """The Optuna study that a job of an Optuna sweep belongs to: its storage URL, its name, and the keys of
    ``hydra.sweeper.params`` (the tuned keys when the job's own trial cannot be found)."""

    storage: str
    name: str
    params: tuple[str, ...] = ()
    _study: Any = field(default=None, repr=False)

    def load(self):
        """The ``optuna.Study`` (loaded once)."""
        if self._study is None:
            import optuna

            self._study = optuna.load_study(study_name=self.name, storage=self.storage)
        return self._study

    def best_value(self) -> float | None:
        """The least value of the study's completed trials (None before the first). A pruned trial's value is a
        bound above the best when it was pruned, so it never is the least."""
        from optuna.trial import TrialState

        values = [t.value for t in self.load().get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
                  if t.value is not None and math.isfinite(t.value)]
        return min(values) if values else None

    def own_trial(self, cfg: ExperimentConfig):
        """This job's trial: the RUNNING trial whose parameters all have this job's values (None if none has). The
        sweeper writes a parameter's override as ``key=repr(value)``, so the values compare exactly."""
        from optuna.trial import TrialState

        node = OmegaConf.structured(cfg)
        choices = HydraConfig.get().runtime.choices if HydraConfig.initialized() else {}
        for t in self.load().get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            if t.params and all((choices[k] if k in choices else OmegaConf.select(node, k, default=None)) == v
                                for k, v in t.params.items()):
                return t
        return None

    def check_setting(self, cfg: ExperimentConfig, tuned: Sequence[str]) -> None:
        """Record this job's setting (its resolved config, less the tuned keys and the outputs' options) on the study,
        or check it against the one recorded: a trial of another setting would not be comparable (nor would the
        pruning's best). Raises :class:`ConfigError` naming ``hydra.sweeper.study_name`` and the first key that
        differs."""
        grid = [k for k in flatten_grid(cfg.grid) if k != "seed"]
        if grid:
            raise ConfigError(f"grid.{grid[0]}", flatten_grid(cfg.grid)[grid[0]],
                              "no gain grid in an Optuna study (a trial's value would pool several gains; a seed grid "
                              "is a Monte-Carlo set and fine): tune the key with the sweeper instead")
        setting = _setting(cfg, tuned)
        study = self.load()
        recorded = study.user_attrs.get(SETTING_ATTR)
        if recorded is None:
            study.set_user_attr(SETTING_ATTR, json.dumps(setting, sort_keys=True))
            return
        recorded = json.loads(recorded)
        for key in sorted(set(recorded) | set(setting)):
            if recorded.get(key) != setting.get(key):
                raise ConfigError("hydra.sweeper.study_name", self.name,
                                  f"a study of this job's setting: its trials have {key}={recorded.get(key)!r}, this "
                                  f"job {key}={setting.get(key)!r}; name another study (hydra.sweeper.study_name=...) "
                                  "or fly the recorded setting")

    def record(self, trial, attrs: dict[str, Any]) -> None:
        """Set user attributes on ``trial`` (a FrozenTrial of this study)."""
        import optuna

        t = optuna.trial.Trial(self.load(), trial._trial_id)
        for k, v in attrs.items():
            t.set_user_attr(k, v)


def _setting(cfg: ExperimentConfig, tuned: Sequence[str]) -> dict[str, Any]:
    """The flattened resolved config of ``cfg`` without the tuned keys and the keys of ``_NOT_SETTING``."""
    flat: dict[str, Any] = {}

    def walk(prefix: str, node: Any) -> None:
        if isinstance(node, dict) and node:
            for k, v in node.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            flat[prefix] = node

    walk("", OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True))
    return {k: v for k, v in flat.items()
            if k not in tuned and not any(k == p or k.startswith(p + ".") for p in _NOT_SETTING)}


def sweep_study(cfg: DictConfig) -> Study | None:
    """The study of this job when it runs in an Optuna sweep with a storage; None otherwise (a plain run, another
    sweeper). Raises :class:`ConfigError` where ``objective.prune=true`` cannot read a study: a sweep of another
    sweeper, or an Optuna sweep whose study lives in the sweep's memory (``hydra.sweeper.storage=null``)."""
    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        return None
    sweeper = HydraConfig.get().sweeper
    prune = bool(OmegaConf.select(cfg, "objective.prune", default=False))
    if "optuna" not in str(sweeper.get("_target_", "")).lower():
        if prune:
            raise ConfigError("objective.prune", True, "an Optuna sweep (+tune=gains) that stores its study "
                              f"(hydra.sweeper is {sweeper.get('_target_')}): set objective.prune=false")
        return None
    storage, name = sweeper.get("storage"), sweeper.get("study_name")
    if not storage or not name:
        if prune:
            key, value = ("hydra.sweeper.storage", storage) if not storage else ("hydra.sweeper.study_name", name)
            raise ConfigError(key, value, "a study storage URL and name (e.g. hydra.sweeper.storage=sqlite:///runs/"
                              "tune/optuna.db hydra.sweeper.study_name=gains), so that objective.prune=true can read "
                              "the study's best trial; or objective.prune=false")
        return None
    if str(sweeper.get("direction", "minimize")).lower() not in ("minimize", "direction.minimize"):
        raise ConfigError("hydra.sweeper.direction", sweeper.get("direction"),
                          "minimize: the run's objective is lower for better gains")
    return Study(str(storage), str(name), tuple(str(k) for k in (sweeper.get("params") or {})))


class Pruner:
    """Stops a run once its objective is certain to exceed ``best`` (the study's best value when the job started).

    ``on_sample`` feeds a :class:`~hsuav_torch.experiment.objective.RunningBound` with every controller period's
    sample and, every ``check_every`` of them, compares its bound on the run's J with ``best``: above it (by more
    than a relative 1e-9, for the order of the sums), it records ``pruned`` ({"at_s", "bound", "best_at_start"}) and
    sets ``event``, which ends the run after the current period as a stop request does.
    """

    def __init__(self, plan: RunPlan, best: float | None, check_every: int = 25) -> None:
        self.bound = RunningBound(plan, [slice(None)])
        self.best, self.check_every = best, check_every
        self.event = threading.Event()
        self.pruned: dict[str, float] | None = None

    def on_sample(self, t: float, signals: dict) -> None:
        """Add the sample of the period at ``t`` (s); prune when the bound exceeds the best (see the class)."""
        self.bound.update(t, signals)
        if self.best is None or self.pruned is not None or self.bound.samples % self.check_every:
            return
        b = self.bound.bounds()[0]
        if b > self.best * (1.0 + 1e-9):
            self.pruned = {"at_s": t, "bound": b, "best_at_start": self.best}
            self.event.set()
            log.info("pruned at t = %.3f s: the objective is at least %.6g, above the study's best %.6g", t, b,
                     self.best)


class AnyEvent:
    """Set when any of ``events`` is (what :func:`~hsuav_torch.experiment.simulation.simulate` polls as its ``stop``)."""

    def __init__(self, *events: threading.Event | None) -> None:
        self.events = [e for e in events if e is not None]

    def is_set(self) -> bool:
        """True when any of the events is set."""
        return any(e.is_set() for e in self.events)
