"""The ideal approximation error eps*: how well an architecture *can* represent the lumped uncertainty Delta(X) that
the closed loop meets, against how well its adaptive law *did* (docs/benchmark_method.md).

Along a closed-loop run the controller computes, every period and for each step i = 2, 3, the approximator's
scaled input X_i, its estimate N_i(X_i) and the true lumped uncertainty Delta_i (the terms the nominal model leaves
out, :func:`~hsuav_torch.sim.closed_loop.lumped_uncertainty`). Fitting the architecture offline to those samples,
per environment, gives the best RMS error its span allows, eps*:

* linear in its output weights (N = W^T S(X) with fixed inner parameters: the bias, S = 1; the RBF, S(X) at its
  fixed centres and widths; any approximator whose output is linear in its weight ``W``): least squares of Delta on
  the regressor S(X), the global optimum;
* every weight with an adaptation gain (the MLP's V and W, the fully tuned RBF's W, centres and widths): L-BFGS on
  the inner weights from their initial values, with W eliminated by least squares at every step (variable
  projection), a local optimum (a bound from above on the best error).

Beside it: RMS(N - Delta) of the adaptive law over the same samples, RMS(Delta) (eps* / RMS(Delta) = 1 is no better
than N = 0), and the regressor's excitation, the smallest eigenvalue of the time average of S S^T per environment.

The fit needs two things of an approximator, both parts of the :class:`~hsuav_torch.approximators.Approximator`
contract: ``output(weights, X)`` as a differentiable function of its adapted weights, linear in the output weight
``W`` [B, n_c, n_out] at the others (N = W^T S(X; inner), zero at W = 0). Both fits read the regressor S = dN/dW by
autograd (:func:`regressor`), so a new class of that form needs nothing more.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, NamedTuple

import torch
from torch import Tensor

from ..approximators.base import Approximator
from ..errors import ConfigError

__all__ = ["LoopSamples", "IdealError", "FITS", "loop_signals", "regressor", "excitation", "ideal_error",
           "closed_loop_samples", "ideal_error_of_config"]

FITS = ("auto", "linear", "nonlinear")
_LOOPS = ("loop2", "loop3")  # the steps whose Delta the closed loop computes


class LoopSamples(NamedTuple):
    """One step's signals along a run, sampled every few controller periods.

    Attributes
    ----------
    X : Tensor [T, B, n_in], the approximator's scaled input.
    delta : Tensor [T, B, n_out], the true lumped uncertainty Delta(X) (rad/s for step 2, rad/s^2 for step 3).
    N : Tensor [T, B, n_out], the adaptive approximator's estimate at those periods (same unit).
    valid : Tensor [T, B] bool, the samples that count (feasible environments, before any divergence).
    """

    X: Tensor
    delta: Tensor
    N: Tensor
    valid: Tensor


@dataclasses.dataclass(frozen=True)
class IdealError:
    """eps* of one step's approximator beside its adaptive law's error (units of Delta: rad/s or rad/s^2).

    Per channel: the RMS over every valid sample of every environment of that component; overall (``*_all``): the
    RMS over the samples of the Euclidean norm over the channels, as the run's metrics define ``n<i>_error_rms``
    (so ``eps_star_all / delta_rms_all`` compares with metrics.json's ``n<i>_error_ratio``).

    Attributes
    ----------
    fit : ``"linear"`` or ``"nonlinear"``, how eps* was found.
    delta_rms, delta_rms_all : RMS(Delta) [n_out] and overall.
    eps_star, eps_star_all : the fit's RMS error [n_out] and overall.
    eps_star_env : Tensor [B], each environment's overall fit error (NaN where it has no valid sample).
    eps_linear_all : float, overall error of the least-squares W at the initial inner weights (= eps_star_all for a
        linear fit; for a nonlinear one, what L-BFGS improved on).
    adaptive_rms, adaptive_rms_all : RMS(N - Delta) of the adaptive law [n_out] and overall.
    lambda_min : Tensor [B], the smallest eigenvalue of (1/T) sum_t S S^T per environment, S the regressor at the
        initial inner weights (NaN where it has no valid sample).
    lambda_min_median : float, its median over the environments with samples.
    n_samples : int, valid samples (periods x environments).
    """

    fit: str
    delta_rms: Tensor
    delta_rms_all: float
    eps_star: Tensor
    eps_star_all: float
    eps_star_env: Tensor
    eps_linear_all: float
    adaptive_rms: Tensor
    adaptive_rms_all: float
    lambda_min: Tensor
    lambda_min_median: float
    n_samples: int

    @property
    def ratio(self) -> float:
        """eps* / RMS(Delta), overall."""
        return self.eps_star_all / self.delta_rms_all

    @property
    def adaptive_ratio(self) -> float:
        """RMS(N - Delta) / RMS(Delta), overall."""
        return self.adaptive_rms_all / self.delta_rms_all

    def summary(self) -> dict[str, Any]:
        """The result as plain numbers and lists (JSON)."""
        return {k: (v.tolist() if isinstance(v, Tensor) else v) for k, v in dataclasses.asdict(self).items()} | {
            "ratio": self.ratio, "adaptive_ratio": self.adaptive_ratio}


def loop_signals(out: Mapping[str, Any], loop: str) -> tuple[Tensor, Tensor, Tensor]:
    """(X [B, n_in], Delta [B, n_out], N [B, n_out]) of step ``loop`` ("loop2", "loop3") in one period's output, as
    :class:`~hsuav_torch.sim.closed_loop.ControllerPeriod` returns it with ``outputs="telemetry"`` and
    ``approximation=True``: the one place this module reads the telemetry."""
    i = loop[-1]
    tel = out["tel"]
    return getattr(tel, f"X{i}"), out[f"Delta{i}"], getattr(tel, f"N{i}")


def _repeat(weights: Mapping[str, Tensor], T: int) -> dict[str, Tensor]:
    """Per-environment weights [B, ...] repeated for T periods, [T B, ...] in the order of a flattened [T, B]."""
    return {k: w.unsqueeze(0).expand(T, *w.shape).reshape(T * w.shape[0], *w.shape[1:]) for k, w in weights.items()}


def regressor(approx: Approximator, weights: Mapping[str, Tensor], X: Tensor, create_graph: bool = False) -> Tensor:
    """The regressor S(X) [T, B, n_c] of an approximator whose output is linear in its weight ``W``: N = W^T S(X).

    Read as dN_0/dW[:, :, 0] by autograd at the other weights of ``weights`` (name -> [B, ...], e.g. the initial
    ones), so every class with an output linear in ``W`` [B, n_c, n_out] is served without a method of its own.

    Parameters
    ----------
    approx : the approximator (its ``output(weights, X)``).
    weights : its adapted weights, per environment [B, ...]; ``W`` must be among them.
    X : Tensor [T, B, n_in], inputs.
    create_graph : bool, keep S a differentiable function of the other weights (the nonlinear fit's variable
        projection); else they are held as constants.

    Raises
    ------
    ConfigError
        ``approximator.kind`` when the output is not zero at W = 0 (not of the form W^T S(X)).
    """
    T, B = X.shape[:2]
    if "W" not in weights:
        raise ConfigError("approximator.kind", type(approx).__name__, "an approximator with an output weight W "
                                                                      "(N = W^T S(X)) for a linear fit")
    with torch.enable_grad():
        W = torch.zeros(T * B, *weights["W"].shape[1:], dtype=X.dtype, device=X.device, requires_grad=True)
        rest = {k: w if create_graph else w.detach() for k, w in _repeat(weights, T).items() if k != "W"}
        n = approx.output({**rest, "W": W}, X.detach().reshape(T * B, -1))
        if n.detach().abs().max() > 0:
            raise ConfigError("approximator.kind", type(approx).__name__,
                              "an output linear in W (N = W^T S(X), zero at W = 0) for a linear fit")
        (grad,) = torch.autograd.grad(n[:, 0].sum(), W, create_graph=create_graph)
    return grad[:, :, 0].reshape(T, B, -1)


def excitation(S: Tensor, valid: Tensor | None = None) -> Tensor:
    """The smallest eigenvalue [B] of the time-averaged S S^T, (1/T_b) sum_t S_t S_t^T over environment b's valid
    samples, of a regressor S [T, B, n_c] (NaN where an environment has none): how persistently the run excites
    every direction of the weights (0: a direction the samples never move)."""
    m = torch.ones(S.shape[:2], dtype=torch.bool, device=S.device) if valid is None else valid
    w = m.to(S.dtype).unsqueeze(-1)
    count = m.sum(0).to(S.dtype)  # [B]
    gram = torch.einsum("tbi,tbj->bij", S * w, S) / count.clamp(min=1.0).view(-1, 1, 1)
    lam = torch.linalg.eigvalsh(gram)[:, 0].clamp(min=0.0)  # S S^T >= 0: a negative value is round-off
    return torch.where(count > 0, lam, torch.full_like(lam, math.nan))


def _rms(r: Tensor, valid: Tensor) -> tuple[Tensor, float]:
    """(per-channel RMS [n_out], RMS of the norm over channels) of residuals r [T, B, n_out] over valid [T, B]."""
    w = valid.to(r.dtype).unsqueeze(-1)
    n = valid.sum().clamp(min=1).to(r.dtype)
    per = (r.pow(2) * w).sum((0, 1)) / n
    return per.sqrt(), float(per.sum().sqrt())


def _env_rms(r: Tensor, valid: Tensor) -> Tensor:
    """RMS over time of the norm over channels [B] of residuals r [T, B, n_out] (NaN without a valid sample)."""
    w = valid.to(r.dtype)
    n = w.sum(0)
    e = ((r.pow(2).sum(-1) * w).sum(0) / n.clamp(min=1.0)).sqrt()
    return torch.where(n > 0, e, torch.full_like(e, math.nan))


def _least_squares(S: Tensor, delta: Tensor, valid: Tensor) -> Tensor:
    """W [B, n_c, n_out] minimising sum_t |W^T S_t - Delta_t|^2 per environment over its valid samples (the
    minimum-norm solution where S S^T is singular: SVD-based least squares)."""
    w = valid.to(S.dtype).unsqueeze(-1)
    A, Y = (S * w).transpose(0, 1), (delta * w).transpose(0, 1)  # [B, T, n_c], [B, T, n_out]
    driver = "gelsd" if A.device.type == "cpu" else None  # CUDA has only "gels" (full-rank): pinv there
    if driver is None:
        return torch.linalg.pinv(A) @ Y
    return torch.linalg.lstsq(A, Y, driver=driver).solution


def _fit_kind(fitted: tuple[str, ...], fit: str) -> str:
    """``fit``, with ``"auto"`` resolved: linear where ``W`` is the only weight with a gain (``fitted``)."""
    if fit not in FITS:
        raise ConfigError("fit", fit, f"one of {list(FITS)}")
    if fit == "auto":
        return "linear" if fitted == ("W",) else "nonlinear"
    return fit


def ideal_error(approx: Approximator, samples: LoopSamples, weights: Mapping[str, Tensor] | None = None,
                fit: str = "auto", max_iter: int = 500) -> IdealError:
    """eps* of ``approx`` fitted per environment to ``samples`` (:class:`LoopSamples`), beside its adaptive error.

    Parameters
    ----------
    approx : the approximator of the step (B environments, as in the run).
    samples : the step's X, Delta, N and valid mask [T, B, ...] along the run.
    weights : the initial adapted weights (name -> [B, ...]), the inner parameters of the linear fit and the start
        of the nonlinear one; default: ``approx.adapted()`` (its buffers).
    fit : ``"linear"`` (least squares of W at the other weights held), ``"nonlinear"`` (L-BFGS on every other
        weight with an adaptation gain, ``_gains()``, with W by least squares at every step; carried state other than
        weights is held) or ``"auto"``: linear where ``W`` is the only weight with a gain.
    max_iter : int, L-BFGS iterations (nonlinear fit).

    Returns
    -------
    IdealError
    """
    X, delta, N, valid = (t.detach().clone() for t in samples)
    weights = {k: w.detach().clone() for k, w in (approx.adapted() if weights is None else weights).items()}
    d_rms, d_all = _rms(delta, valid)
    a_rms, a_all = _rms(N - delta, valid)
    if not approx._gains():  # nothing to fit (no approximator): N = 0, eps* = RMS(Delta)
        nan = torch.full((X.shape[1],), math.nan, dtype=X.dtype, device=X.device)
        return IdealError("linear", d_rms, d_all, d_rms, d_all, _env_rms(delta, valid), d_all, a_rms, a_all, nan,
                          math.nan, int(valid.sum()))
    fitted = tuple(approx._gains())  # the weights; other adapted buffers (carried state) stay as they are
    kind = _fit_kind(fitted, fit)
    S = regressor(approx, weights, X)
    lam = excitation(S, valid)
    W = _least_squares(S, delta, valid)
    r = torch.einsum("tbc,bco->tbo", S, W) - delta
    lin_all = _rms(r, valid)[1]
    if kind == "nonlinear":
        refined = _refine(approx, weights, fitted, X, delta, valid, max_iter)
        if _rms(refined, valid)[1] < lin_all:  # the best found: L-BFGS never ends above its start, up to round-off
            r = refined
    e_rms, e_all = _rms(r, valid)
    finite = lam[torch.isfinite(lam)]
    return IdealError(kind, d_rms, d_all, e_rms, e_all, _env_rms(r, valid), lin_all, a_rms, a_all, lam,
                      float(finite.median()) if finite.numel() else math.nan, int(valid.sum()))


def _refine(approx: Approximator, start: dict[str, Tensor], fitted: tuple[str, ...], X: Tensor, delta: Tensor,
            valid: Tensor, max_iter: int) -> Tensor:
    """The residual N - Delta [T, B, n_out] at the inner weights (``fitted`` but W; the others held) that L-BFGS finds
    from ``start`` by variable projection (Golub & Pereyra 1973, "The differentiation of pseudo-inverses and nonlinear
    least squares problems whose variables separate", SIAM J. Numer. Anal. 10, 413-432): W is eliminated by least
    squares at every step, so L-BFGS minimises sum_b min_W mean_t |W^T S(X; inner) - Delta|^2 / mean |Delta|^2 over
    the inner weights alone. The environments' terms share no weight, so the sum's optimum is each environment's.
    Eliminating W matters: the least-squares W of nearly collinear units is large (|W| ~ 1e4 for the MLP of step 3
    on the manoeuvre), and joint L-BFGS on (V, W) then stalls at its start."""
    inner = tuple(k for k in fitted if k != "W")
    w = valid.to(X.dtype).unsqueeze(-1)
    norm = ((delta.pow(2) * w).sum() / w.sum().clamp(min=1.0)).clamp(min=torch.finfo(X.dtype).tiny)
    per_env = w.sum(0).clamp(min=1.0)  # [B, 1]
    fixed = {k: v for k, v in start.items() if k not in inner}
    params = {k: start[k].contiguous().clone().requires_grad_(True) for k in inner}  # LBFGS flattens by view
    opt = torch.optim.LBFGS(list(params.values()), lr=1.0, max_iter=max_iter, history_size=50,
                            tolerance_grad=1e-12, tolerance_change=1e-15, line_search_fn="strong_wolfe")

    def projected() -> Tensor:
        """The residual of the least-squares W at the current inner weights, differentiable in them (normal
        equations with a ridge of 1e-14 of the Gram matrix's mean diagonal: solvable where S S^T is singular, and
        the residual within ~1e-4 of the exact least squares')."""
        A = regressor(approx, {**fixed, **params}, X, create_graph=True) * w
        G = torch.einsum("tbi,tbj->bij", A, A)
        ridge = 1e-14 * G.diagonal(dim1=1, dim2=2).mean(-1).clamp(min=torch.finfo(X.dtype).tiny)
        W = torch.linalg.solve(G + ridge.view(-1, 1, 1) * torch.eye(G.shape[-1], dtype=G.dtype, device=G.device),
                               torch.einsum("tbi,tbo->bio", A, delta * w))
        return torch.einsum("tbc,bco->tbo", A, W) - delta * w

    def closure() -> Tensor:
        opt.zero_grad()
        loss = (projected().pow(2).sum(0) / per_env).sum() / norm
        loss.backward()
        return loss

    with torch.enable_grad():
        opt.step(closure)
    inner_found = {k: v.detach() for k, v in params.items()}
    S = regressor(approx, {**fixed, **inner_found}, X)
    return torch.einsum("tbc,bco->tbo", S, _least_squares(S, delta, valid)) - delta


def closed_loop_samples(cfg: Any, every: int = 10, loops: tuple[str, ...] = _LOOPS
                        ) -> tuple[dict[str, LoopSamples], dict[str, Approximator], dict[str, dict[str, Tensor]]]:
    """Fly ``cfg`` (an :class:`~hsuav_torch.experiment.config.ExperimentConfig`, OmegaConf object or dict, or its
    :class:`~hsuav_torch.experiment.plan.RunPlan`; its feasibility screen as configured) eagerly with the
    lumped-uncertainty telemetry on, and sample each step of ``loops`` every ``every`` controller periods.

    Returns
    -------
    (samples, approximators, initial weights) : dicts by loop: :class:`LoopSamples`, the step's approximator, and
        its adapted weights before the run.
    """
    from ..experiment.plan import RunPlan, resolve
    from ..experiment.simulation import controller_period, intra_op_threads, screened_build

    for loop in loops:
        if loop not in _LOOPS:
            raise ConfigError("loops", loop, f"steps with a lumped uncertainty: {list(_LOOPS)}")
    if not (isinstance(every, int) and every >= 1):
        raise ConfigError("every", every, "an integer >= 1 (controller periods between samples)")
    plan = dataclasses.replace(cfg if isinstance(cfg, RunPlan) else resolve(cfg), approximation=True)
    plan, (vehicle, plant, ctrl, scenario, tr), screened = screened_build(plan)
    B, dtc, n_ctrl = vehicle.batch_size, plan.controller.dt, plan.n_periods
    period, carry, table = controller_period(plan, plant, ctrl, tr, n_ctrl + 1, outputs="telemetry")
    initial = {loop: {k: w.detach().clone() for k, w in carry.controller.weights[loop].items()} for loop in loops}
    feasible = (screened["feasibility"].feasible.to(vehicle.device) if screened is not None
                else torch.ones(B, dtype=torch.bool, device=vehicle.device))
    dead = torch.zeros(B, dtype=torch.bool, device=vehicle.device)
    rows: dict[str, list[tuple[Tensor, ...]]] = {loop: [] for loop in loops}
    inputs = None
    with intra_op_threads(B), torch.no_grad():
        for k in range(n_ctrl):
            inputs = period.inputs(carry, k * dtc, table[k], inputs)
            carry, out = period(carry, inputs)
            if k % every == 0:
                for loop in loops:
                    rows[loop].append((*(t.clone() for t in loop_signals(out, loop)), feasible & ~dead))
            new = out["new"]
            if bool(new.any()):  # frozen from now on: later samples are of a held state
                dead = dead | new
                carry = carry._replace(metrics=period.metrics.mark_diverged(carry.metrics, new, (k + 1) * dtc,
                                                                            out["reason"]))
    samples = {loop: LoopSamples(*(torch.stack(c) for c in zip(*r))) for loop, r in rows.items()}
    return samples, {loop: ctrl.approx[loop] for loop in loops}, initial


def ideal_error_of_config(cfg: Any, every: int = 10, loops: tuple[str, ...] = _LOOPS, fit: str = "auto",
                          max_iter: int = 500) -> dict[str, IdealError]:
    """eps*, the adaptive error and the excitation of every step of ``loops`` for the run of ``cfg``, end to end
    (:func:`closed_loop_samples`, then :func:`ideal_error` per step): loop -> :class:`IdealError`."""
    samples, approx, initial = closed_loop_samples(cfg, every, loops)
    return {loop: ideal_error(approx[loop], samples[loop], initial[loop], fit, max_iter) for loop in loops}
