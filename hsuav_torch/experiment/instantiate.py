"""The approximators and the scenario of a config, built by Hydra's ``instantiate``: built-in or any callable by
``_target_``.

``approximator.loop3.kind=rbf`` selects a registered class (:data:`hsuav_torch.approximators.APPROXIMATORS`);
``approximator.loop3._target_=my_module.MyApprox`` selects any importable
:class:`~hsuav_torch.approximators.Approximator` subclass, the user's own included, with no edit to the package
(``examples/approximators/`` has one). The constructor gets (n_in, n_out, batch_size, dtype, device), every config
key of the loop that its signature names (following ``**kwargs`` to the base classes: gamma_w, sigma_w, eta, c0,
...; ``seed`` when it takes one), the free-form keys of ``approximator.<loop>.params``, and a grid's
per-environment values as tensors [B]. The constructors validate their arguments; an error names the loop's key
(``approximator.loop3.gamma_w``).

``uncertainty._target_=my_module.MyFamily`` selects an uncertainty family of one's own, a subclass of
:class:`~hsuav_torch.UncertaintySpec` whose ``draw_multipliers`` / ``draw_errors`` draw the vehicles
(:func:`build_uncertainty`; ``examples/uncertainty/`` has one).

``scenario.name=paper`` selects a built-in scenario (:data:`hsuav_torch.sim.scenarios.SCENARIOS`);
``scenario._target_=my_module.my_scenario`` any callable that takes ``scenario.params`` as keywords and returns a
:class:`~hsuav_torch.sim.scenarios.Scenario` (``examples/scenarios/`` has one; :func:`build_scenario`).
"""

from __future__ import annotations

import inspect
from dataclasses import asdict
from typing import Any, Mapping, Sequence

import torch
from hydra.errors import InstantiationException
from hydra.utils import get_object, instantiate
from torch import Tensor, nn

from .._checks import describe
from ..approximators import APPROXIMATOR_PARAMETERS, Approximator, get_approximator
from ..control.dsc import LOOP_OUTPUTS
from ..errors import ConfigError, HsuavError
from ..sim.scenarios import SCENARIOS, Scenario, get_scenario
from ..vehicle.uncertainty import UncertaintySpec
from .config import LoopApproximatorConfig, ScenarioConfig, UncertaintyConfig

__all__ = ["approximator_class", "approximator_arguments", "keyword_parameters", "build_approximators",
           "build_scenario", "build_uncertainty"]

# Keys of a loop's config that the controller reads, not the approximator.
_CONTROLLER_KEYS = {"kind", "_target_", "inputs", "scales", "freeze_on_saturation", "adapt", "params"}
_GIVEN = {"self", "n_in", "n_out", "batch_size", "dtype", "device"}  # passed by the builder


def approximator_class(cfg: LoopApproximatorConfig, key: str = "approximator.<loop>") -> type[Approximator]:
    """The class of a loop's approximator: ``_target_`` (a dotted path) when set, else the registered ``kind``.
    Raises :class:`ConfigError` naming ``<key>._target_`` for a path that does not import or is no Approximator."""
    if not cfg._target_:
        return get_approximator(cfg.kind)
    cls = _imported(key, cfg._target_, "class (module.Class)")
    if not (isinstance(cls, type) and issubclass(cls, Approximator)):
        raise ConfigError(f"{key}._target_", cfg._target_, "a subclass of hsuav_torch.approximators.Approximator")
    return cls


def keyword_parameters(cls: type) -> dict[str, inspect.Parameter]:
    """The keyword arguments ``cls(...)`` accepts beyond those the builder passes, following ``**kwargs`` up the base
    classes' constructors: {name: its parameter, with its default, as the most derived constructor that names it
    declares it}."""
    out: dict[str, inspect.Parameter] = {}
    for klass in cls.__mro__:
        if "__init__" not in vars(klass) or klass in (nn.Module, object):
            continue
        params = inspect.signature(vars(klass)["__init__"]).parameters.values()
        for p in params:
            if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name not in _GIVEN:
                out.setdefault(p.name, p)
        if not any(p.kind == p.VAR_KEYWORD for p in params):
            break
    return out


def approximator_arguments(cfg: LoopApproximatorConfig, seed: int, key: str = "approximator.<loop>"
                           ) -> tuple[type[Approximator], dict[str, Any]]:
    """(class, keyword arguments) of one loop's approximator: the loop's config keys its constructor names, ``seed``
    if it takes one, and ``params`` (each must be a keyword the constructor takes)."""
    cls = approximator_class(cfg, key)
    accepted = set(keyword_parameters(cls))
    kw = {k: v for k, v in asdict(cfg).items() if k in accepted and k not in _CONTROLLER_KEYS}
    for name, value in cfg.params.items():
        if name not in accepted:
            raise ConfigError(f"{key}.params.{name}", value,
                              f"a keyword of {cls.__qualname__}: one of {sorted(accepted)}")
        kw[name] = value
    if "seed" in accepted:
        kw["seed"] = seed
    return cls, kw


def build_approximators(loops: Mapping[str, LoopApproximatorConfig], batch_size: int, seed: int | Sequence[int],
                        dtype: torch.dtype, device: torch.device, parameters: Mapping[str, Tensor] | None = None
                        ) -> dict[str, Approximator]:
    """One approximator per loop (loop1, loop2, loop3), instantiated by Hydra from its config.

    ``parameters``: per-environment values [B] keyed ``approximator.<loop>.<name>`` (a key of
    :data:`APPROXIMATOR_PARAMETERS` that the loop's class takes), e.g. a grid's points. Loop i's ``seed`` is
    ``seed + i`` (i = 0, 1, 2); ``seed`` may be one per environment (a grid over seeds), passed to the class as an
    int64 tensor [B]."""
    parameters = dict(parameters or {})
    out = {}
    for i, (loop, n_out) in enumerate(LOOP_OUTPUTS.items()):
        cfg, prefix = loops[loop], f"approximator.{loop}"
        per_env = not isinstance(seed, int)
        cls, kw = approximator_arguments(cfg, 0 if per_env else seed + i, prefix)
        tensors = {}
        if per_env and "seed" in kw:
            kw.pop("seed")
            tensors["seed"] = torch.as_tensor([s + i for s in seed], dtype=torch.int64)
        for key, value in parameters.items():
            if key.startswith(prefix + "."):
                name = key[len(prefix) + 1:]
                if name not in kw or name not in APPROXIMATOR_PARAMETERS:
                    raise ConfigError(key, describe(value), f"a per-environment parameter of {cls.__qualname__} "
                                      f"(one of {sorted(set(kw) & set(APPROXIMATOR_PARAMETERS))})")
                tensors[name] = value
                del kw[name]
        node = {"_target_": f"{cls.__module__}.{cls.__qualname__}", **kw}
        try:
            out[loop] = instantiate(node, len(cfg.inputs), n_out, batch_size, dtype=dtype, device=device, **tensors)
        except InstantiationException as err:  # the constructor's own error, with the loop's key
            cause = err.__cause__
            if isinstance(cause, ConfigError):  # a key of the loop's params is named where the user set it
                name = cause.key.rpartition(".")[2]
                where = f"{prefix}.params.{name}" if name in cfg.params else f"{prefix}.{name}"
                raise ConfigError(where, cause.value, cause.expected) from None
            if isinstance(cause, HsuavError):
                raise cause from None
            raise
    return out


def build_scenario(cfg: ScenarioConfig) -> Scenario:
    """The scenario of ``cfg`` (the config's ``scenario`` node): the built-in ``name`` with its checked ``params``
    (:func:`~hsuav_torch.sim.scenarios.get_scenario`), or, with ``_target_``, that callable instantiated by Hydra
    with ``params`` as keywords. Errors name ``scenario._target_`` (does not import, raises, returns no Scenario),
    ``scenario.params`` (a keyword it does not take) or ``scenario.name`` (a built-in's name on a user's scenario,
    which would mislabel the run)."""
    if not cfg._target_:
        return get_scenario(cfg.name, cfg.params)
    if cfg.name in SCENARIOS:
        raise ConfigError("scenario.name", cfg.name, f"a name of its own for scenario._target_={cfg._target_} (not a "
                          f"built-in's, {sorted(SCENARIOS)}), e.g. scenario.name=mine")
    _imported("scenario", cfg._target_, "callable (module.function)")
    scenario = _called("scenario", cfg._target_, {}, dict(cfg.params))
    if not isinstance(scenario, Scenario):
        raise ConfigError("scenario._target_", cfg._target_, f"a callable returning a hsuav_torch.sim.scenarios."
                          f"Scenario, not {type(scenario).__name__}")
    return scenario


def build_uncertainty(cfg: UncertaintyConfig) -> UncertaintySpec:
    """The uncertainty family of ``cfg`` (the config's ``uncertainty`` node): an :class:`UncertaintySpec` of its
    ranges, distribution, overrides and structured errors, or, with ``_target_``, that subclass built by Hydra's
    ``instantiate`` with those keys and ``params``. Errors name ``uncertainty.<key>`` (the spec's own checks),
    ``uncertainty._target_`` (does not import, is no UncertaintySpec subclass) or ``uncertainty.params``."""
    try:
        overrides = {int(k): dict(v) for k, v in cfg.overrides.items()}
    except ValueError:
        raise ConfigError("uncertainty.overrides", dict(cfg.overrides), "environment indices as keys") from None
    kw = {"ranges": dict(cfg.ranges), "distribution": cfg.distribution, "overrides": overrides,
          "errors": dict(cfg.errors)}
    if not cfg._target_:
        if cfg.params:
            raise ConfigError("uncertainty.params", dict(cfg.params), "empty without uncertainty._target_ (keywords "
                              "of a family of one's own)")
        return UncertaintySpec(**kw)
    cls = _imported("uncertainty", cfg._target_, "class (module.Class)")
    if not (isinstance(cls, type) and issubclass(cls, UncertaintySpec)):
        raise ConfigError("uncertainty._target_", cfg._target_, "a subclass of hsuav_torch.UncertaintySpec")
    return _called("uncertainty", cfg._target_, kw, dict(cfg.params))


def _imported(key: str, target: str, what: str) -> Any:
    """The object at the dotted path ``target`` of ``<key>._target_``; ConfigError naming that key if it does not
    import (Hydra's ImportError / ValueError say what is missing)."""
    try:
        return get_object(target)
    except Exception as err:
        raise ConfigError(f"{key}._target_", target, f"an importable {what} on the Python path: "
                          f"{str(err).splitlines()[0]}") from None


def _called(key: str, target: str, given: dict[str, Any], params: dict[str, Any]) -> Any:
    """``target`` instantiated by Hydra with the keywords ``given`` and ``params`` (``<key>.params``). A package error
    it raises keeps its own key; a TypeError (a keyword it does not take, or one it needs) names ``<key>.params``;
    anything else ``<key>._target_``."""
    try:
        return instantiate({"_target_": target, **given, **params}, _convert_="all")
    except InstantiationException as err:
        cause = err.__cause__
        if isinstance(cause, HsuavError):
            raise cause from None
        if isinstance(cause, TypeError):
            raise ConfigError(f"{key}.params", params, f"the keywords of {target}: {cause}") from None
        raise ConfigError(f"{key}._target_", target, f"a callable that builds it: it raised "
                          f"{type(cause).__name__}: {cause}") from None
