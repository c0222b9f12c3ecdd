"""The closed loop linearised: controller + DSC filters + prefilter + actuators + plant at trim, as one discrete-time
linear model per environment, its eigenvalues and loop-at-a-time stability margins at the actuator inputs.

Why discrete time. The closed loop that :func:`~hsuav_torch.simulate` flies is a sampled-data system: every controller
period dtc (2 ms) the controller measures, computes the actuator commands and advances its filters and prefilter
exactly (zero-order hold); the commands are then held while the plant and actuators are integrated by RK4
(``dtc / sim.dt`` steps). The exact map of one period,

    s[k+1] = F(s[k], r[k], w[k]),   y[k] = G(s[k], r[k])

with s = (vehicle, actuators, controller states), r the command row and w an additive input at the actuator commands,
is what the simulation computes; its Jacobian at the trim is the exact linear model (no continuous-time surrogate of
the ZOH, the filters' discretisation or the integrator): ``x[k+1] = A x[k] + B u[k]``, ``y[k] = C x[k] + D u[k]`` with
python-control's ``dt = dtc``. Its Nyquist frequency (pi/dtc = 1571 rad/s) is two decades above the loops' crossovers.

The Jacobian is taken by forward-mode autodiff (:func:`torch.func.jacfwd`) of a pure function written around the
package's own pieces: :meth:`~hsuav_torch.control.dsc.DynamicSurfaceController.step` on a copy of the controller
whose filter and prefilter states are set from s (adaptation off: the weights are constants) and
:meth:`~hsuav_torch.sim.plant.ActuatedPlant.advance`. The running objects are never touched. As in
:func:`~hsuav_torch.analysis.linearize`, every environment is elementwise, so one perturbation shared by every
environment gives each environment's own Jacobian.

States (attitude mode; flight-path mode adds chi, the step-2 filter x2d and the inversion's warm starts alpha_d, mu_d,
and its prefilter runs on gamma, chi): h, V, gamma, alpha, beta, mu, p, q, r (m, m/s, rad, rad/s); the actuators
delta_left, delta_right, delta_rudder (rad), throttle (-), throttle_rate (1/s); the prefilter's references and their
rates (rad, rad/s), the step-3 filter x3d (rad/s), the low-passed deflections delta_bar (rad, -) and the speed loop's
integral v_int (m). x_north, x_east (and chi in attitude mode) are neutral: nothing depends on them, so they would
only add eigenvalues z = 1; they are dropped after checking that their columns vanish on the kept rows.
Inputs: the commands (``alpha_c, beta_c, mu_c, V_c`` or ``gamma_c, chi_c, beta_c, V_c``; rad, m/s) and the
injections ``w_delta_e, w_delta_a, w_delta_r, w_throttle`` added to the actuator commands. Outputs: the kept vehicle
states and the actuator commands ``delta_e_cmd, delta_a_cmd, delta_r_cmd, throttle_cmd``.

Approximators. ``weights="init"`` (default): the configured approximators at their initial weights, frozen (the MLP's
W = 0, so N(X) = 0, but its robust term v = z (|S' V^T X|^2 + c0)/eta is a gain on z that the model includes);
``"off"``: no approximator and no robust term (the nominal DSC); a mapping loop -> Approximator (or its state dict):
those weights, e.g. :func:`adapted_approximators` after some seconds of a scenario. With weights for which N(0) != 0
the trim is no longer an equilibrium of the loop; :func:`linearize_closed_loop` then refuses (the residual
F(s0) - s0 is reported) unless ``check_equilibrium=False``.

Margins at the actuator inputs, loop at a time: with channel i broken and the others closed, the loop transfer from
the actuator input i back to the controller's command i is L_i(z) = -C_i (zI - A + B_i C_i)^-1 B_i (the minus sign
makes the actual positive connection a negative-feedback loop 1/(1 + L_i), python-control's convention).
:func:`loop_margins` evaluates L_i exactly on a dense frequency grid (python-control's ``stability_margins`` is
ill-conditioned on these models: see its docstring): the gain margins above and below 1 from the eigenvalues of the
loop with its gain scaled (the broken loop of an unstable airframe is open-loop unstable, so it has a lower gain
margin), the phase margin at the loop's crossover, the delay margin min_i PM_i / w_gc,i (s) and the stability
(vector) margin min |1 + L|.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from .. import _checks
from ..approximators import Approximator, Zero
from ..control.dsc import LOOP_OUTPUTS, ControllerState, DynamicSurfaceController
from ..errors import ArgumentError, ConfigError, LinearizationError, TrimError
from ..experiment.config import ExperimentConfig
from ..experiment.instantiate import build_scenario
from ..experiment.plan import resolve
from ..experiment.simulation import as_experiment_config, build, controller_period
from ..sim.closed_loop import commands_from_row
from ..sim.faults import FaultSpec
from ..sim.plant import ActuatedPlant, PlantState
from ..vehicle.state import INPUT_NAMES, STATE_NAMES, ActuatorState, ControlInput, VehicleState
from .linearize import import_control

__all__ = ["ClosedLoopLinear", "Margins", "linearize_closed_loop", "loop_margins", "margins_sweep",
           "adapted_approximators", "loop_frequency_response", "margins_table", "margins_sweep_table", "slow_modes", "CHANNELS", "SWEEP_KEYS", "step_response_check", "StepCheck"]

# Actuator-command channels where a loop can be broken: name -> index into the commands [de, da, dr, phi].
CHANNELS = {"delta_e": 0, "delta_a": 1, "delta_r": 2, "throttle": 3}
# Keys a margins sweep can vary (one at a time, the others at the config's values).
SWEEP_KEYS = ("controller.k2", "controller.k3", "controller.tau2", "controller.tau3", "actuator.tau")
_ACTUATOR_NAMES = ActuatorState._fields
_COMMAND_NAMES = tuple(f"{n}_cmd" for n in INPUT_NAMES)
# Dropped from every model (attitude mode: chi as well) once their columns are checked to vanish on the kept rows.
_NEUTRAL = ("x_north", "x_east")
# |F(s0) - s0| above this (SI units, rad, per period) on a kept state: s0 is not an equilibrium of the loop.
EQUILIBRIUM_TOL = 1e-9
# An eigenvalue with |z| - 1 below this counts as a slow drift, not an instability, in the margins: at dt = 2 ms a
# growth rate below 1e-4 1/s, a time to double above 1.9 h. These are the path and altitude modes the loops leave
# open: attitude mode holds alpha, not gamma (the gamma-h pair sits at |z| - 1 = +4.7e-8), flight-path mode holds
# gamma, not h (z = 1 to rounding, moving to either side as a loop gain changes).
NEUTRAL_TOL = 2e-7


def _controller_parts(ctrl: DynamicSurfaceController) -> list[tuple[str, tuple[str, ...]]]:
    """(field of ControllerState, component names) of every controller state, in the order of the state vector."""
    ch = ("gamma", "chi") if ctrl.flight_path else ("alpha", "beta", "mu")
    parts = [("ref", tuple(f"ref_{c}" for c in ch)), ("ref_rate", tuple(f"ref_rate_{c}" for c in ch))]
    if ctrl.flight_path:
        parts.append(("x2d", ("x2d_alpha", "x2d_beta", "x2d_mu")))
    parts += [("x3d", ("x3d_p", "x3d_q", "x3d_r")),
              ("delta_bar", ("delta_bar_e", "delta_bar_a", "delta_bar_r", "delta_bar_throttle")),
              ("v_int", ("v_int",))]
    if ctrl.flight_path:
        parts += [("alpha_d", ("alpha_d",)), ("mu_d", ("mu_d",))]
    return parts


def _read_controller(ctrl: DynamicSurfaceController, state: ControllerState) -> list[Tensor]:
    """The controller's states as columns [B], in :func:`_controller_parts` order."""
    out: list[Tensor] = []
    for part, names in _controller_parts(ctrl):
        v = getattr(state, part)
        out += [v] if len(names) == 1 else list(v)
    return out


def _write_controller(ctrl: DynamicSurfaceController, state: ControllerState, cols: Sequence[Tensor]
                      ) -> ControllerState:
    """``state`` with the controller's states set from columns [B] (in :func:`_controller_parts` order)."""
    i, values = 0, {}
    for part, names in _controller_parts(ctrl):
        c = cols[i:i + len(names)]
        i += len(names)
        values[part] = c[0] if len(names) == 1 else ControlInput(*c) if part == "delta_bar" else tuple(c)
    return state._replace(**values)


@dataclass(frozen=True)
class Margins:
    """Loop-at-a-time margins of one actuator-command channel (the loop broken there, the others closed).

    Attributes
    ----------
    channel : str, ``delta_e``, ``delta_a``, ``delta_r`` or ``throttle``.
    gain_up : float, the smallest loop-gain factor > 1 past which the loop has more unstable eigenvalues than at 1
        (inf: none).
    gain_down : float, the largest factor < 1 below which it has (0: none; > 0 where the broken loop is open-loop
        unstable, e.g. the elevator's, since the airframe is unstable in pitch).
    phase_margin_deg : float, 180 deg + arg L at the loop's crossover, its highest-frequency gain crossover (deg;
        inf: no crossover).
    crossover_rad_s : float, that crossover (rad/s; nan: none).
    delay_margin_s : float, the smallest PM_i / w_gc,i over the crossovers (s; a pure delay at the actuator input
        that the loop tolerates; inf: no crossover).
    stability_margin : float, min over frequency of |1 + L| (the vector margin, -).
    phase_crossovers_rad_s : tuple of float, frequencies (rad/s) where L crosses the negative real axis.
    gain_crossovers : tuple of (omega rad/s, phase margin deg), every gain crossover, by frequency (in attitude mode
        the elevator's lowest sits at the uncontrolled path mode, 0.04 rad/s).
    open_loop_unstable : int, eigenvalues of the broken loop outside the unit circle (by more than NEUTRAL_TOL).
    """

    channel: str
    gain_up: float
    gain_down: float
    phase_margin_deg: float
    crossover_rad_s: float
    delay_margin_s: float
    stability_margin: float
    phase_crossovers_rad_s: tuple[float, ...]
    gain_crossovers: tuple[tuple[float, float], ...]
    open_loop_unstable: int

    @property
    def gain_up_db(self) -> float:
        """20 log10 gain_up (dB)."""
        return 20 * math.log10(self.gain_up) if math.isfinite(self.gain_up) else math.inf

    @property
    def gain_down_db(self) -> float:
        """20 log10 gain_down (dB; -inf where there is no lower margin)."""
        return 20 * math.log10(self.gain_down) if self.gain_down > 0 else -math.inf


@dataclass(frozen=True)
class ClosedLoopLinear:
    """The closed loop linearised over one controller period, one discrete-time model per environment (float64).

    ``x[k+1] = A x[k] + B u[k]``, ``y[k] = C x[k] + D u[k]`` for deviations from the operating point: A [B, n, n],
    B [B, n, m], C [B, p, n], D [B, p, m]; states, inputs and outputs named (module docstring), in SI units and rad.

    Attributes
    ----------
    dt : float, s, the controller period (the sample time of the model).
    x0 : Tensor [B, n], the operating point (the trim, the actuators at the trim deflections, the controller's
        filters and prefilter at rest there).  u0 : Tensor [m], the commands at the point (the trim's) and zero
        injections.
    residual : Tensor [B, n], F(s0) - s0: zero (to rounding) at an equilibrium.
    mode : ``attitude`` or ``flight_path``.  weights : what the approximators are (``init``, ``off``, ``given``).
    command_rows : (index of each actuator command in the outputs), the rows of C that :meth:`loop` closes.
    """

    A: Tensor
    B: Tensor
    C: Tensor
    D: Tensor
    dt: float
    x0: Tensor
    u0: Tensor
    residual: Tensor
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    mode: str
    weights: str
    condition: dict = field(default_factory=dict)

    @property
    def batch_size(self) -> int:
        return self.A.shape[0]

    def eigenvalues(self) -> Tensor:
        """The closed-loop eigenvalues z [B, n] (complex128, per sample; stable where |z| < 1)."""
        return torch.linalg.eigvals(self.A)

    def spectral_radius(self) -> Tensor:
        """max |z| [B]: below 1 where the loop is stable."""
        return self.eigenvalues().abs().amax(-1)

    def _env(self, env: int) -> int:
        if not _checks.is_integer(env, -self.batch_size, self.batch_size):
            raise ArgumentError("env", _checks.describe(env), f"an environment index in [0, {self.batch_size - 1}]")
        return env % self.batch_size

    def _channel(self, channel: str) -> int:
        if channel not in CHANNELS:
            raise ArgumentError("channel", repr(channel), f"one of {list(CHANNELS)}")
        return CHANNELS[channel]

    def broken(self, channel: str, env: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A_i [n, n], B_i [n, 1], C_i [1, n]) of environment ``env`` with the loop broken at ``channel``: the
        actuator input i is the injection alone, C_i reads the controller's command i (deviation). Closing it
        (injection = command) gives A back: A = A_i + B_i C_i."""
        e, i = self._env(env), self._channel(channel)
        a, b, c = (m[e].detach().cpu().numpy() for m in (self.A, self.B, self.C))
        bi = b[:, [self.input_names.index(f"w_{INPUT_NAMES[i]}")]]
        ci = c[[self.output_names.index(_COMMAND_NAMES[i])], :]
        return a - bi @ ci, bi, ci

    def loop(self, channel: str, env: int = 0):
        """The loop transfer L_i(z) at ``channel``'s actuator input (others closed) as a python-control
        ``StateSpace`` with ``dt``, in the negative-feedback convention (closed loop 1/(1 + L_i))."""
        control = import_control("ClosedLoopLinear.loop")
        a, b, c = self.broken(channel, env)
        return control.ss(a, b, -c, np.zeros((1, 1)), self.dt, name=f"L_{channel}_env{self._env(env)}",
                          states=list(self.state_names), inputs=[f"w_{channel}"], outputs=[f"-{channel}_cmd"])

    def to_control(self, env: int = 0):
        """Environment ``env``'s model as a discrete-time python-control ``StateSpace`` (``dt`` = the controller
        period) with named states, inputs and outputs. Needs the optional dependency (``pip install -e .[analysis]``);
        raises :class:`~hsuav_torch.errors.MissingDependencyError` otherwise."""
        control = import_control("ClosedLoopLinear.to_control")
        e = self._env(env)
        a, b, c, d = (m[e].detach().cpu().numpy() for m in (self.A, self.B, self.C, self.D))
        return control.ss(a, b, c, d, self.dt, states=list(self.state_names), inputs=list(self.input_names),
                          outputs=list(self.output_names), name=f"closed_loop_env{e}")

    def simulate(self, u: Tensor, env: int = 0) -> Tensor:
        """The response y [T, p] from rest (x = x0) to input deviations u [T, m] (commands in rad, m/s;
        injections in rad, -): y[k] = C x[k] + D u[k], x[k+1] = A x[k] + B u[k]. Plain recursion, no python-control."""
        e = self._env(env)
        a, b, c, d = self.A[e], self.B[e], self.C[e], self.D[e]
        u = torch.as_tensor(u, dtype=torch.float64)
        x = torch.zeros(a.shape[0], dtype=torch.float64)
        ys = []
        for uk in u:
            ys.append(c @ x + d @ uk)
            x = a @ x + b @ uk
        return torch.stack(ys)

    def to_numpy(self) -> dict:
        """A, B, C, D, x0, u0, residual as arrays and the name lists (what ``numpy.savez`` writes)."""
        out = {k: getattr(self, k).detach().cpu().numpy() for k in ("A", "B", "C", "D", "x0", "u0", "residual")}
        out.update(dt=self.dt, state_names=list(self.state_names), input_names=list(self.input_names),
                   output_names=list(self.output_names))
        return out


def _linear_config(cfg: ExperimentConfig | Any) -> ExperimentConfig:
    """A validated float64, eager copy of ``cfg``; refuses what the nominal-trim equilibrium cannot have."""
    cfg = copy.deepcopy(as_experiment_config(cfg))
    if cfg.uncertainty.ranges or cfg.uncertainty.overrides:
        raise ConfigError("uncertainty", "ranges" if cfg.uncertainty.ranges else "overrides",
                          "none (uncertainty=none): the closed loop is linearised about the nominal trim, which is an "
                          "equilibrium of the nominal vehicle only")
    if cfg.faults != FaultSpec(envs=list(cfg.faults.envs)):
        raise ConfigError("faults", "a fault or sensor error", "none (faults=none): the linear model is the fault-free "
                          "loop's (sensor noise, biases, stuck surfaces and gusts are no part of it)")
    cfg.sim.dtype, cfg.sim.compile, cfg.sim.approximation_metrics = "float64", False, False
    return as_experiment_config(cfg)


def _build(cfg: ExperimentConfig):
    """(plan, :func:`~hsuav_torch.experiment.simulation.build` of it) of a validated config."""
    try:
        plan = resolve(cfg)
        return plan, build(plan)
    except TrimError as err:
        raise TrimError(
            f"linearize_closed_loop: cannot trim the nominal vehicle at scenario.mach={cfg.scenario.mach:g}, "
            f"scenario.altitude={cfg.scenario.altitude:g} m, so there is no operating point to linearise the closed "
            f"loop about ({err}). Choose a condition the vehicle can trim (the +-20 deg elevons bound the trim angle "
            f"of attack: a low Mach number or a high altitude fails; docs/plant.md, docs/analysis.md)") from err


def _approximators(ctrl: DynamicSurfaceController, weights: str | Mapping[str, Any]) -> tuple[nn.ModuleDict, str]:
    """The frozen approximators of the linear model and a word for them."""
    B, dtype, dev = ctrl.model.batch_size, ctrl.model.dtype, ctrl.model.device
    if isinstance(weights, str):
        if weights == "init":
            return copy.deepcopy(ctrl.approx), "init"
        if weights == "off":
            return nn.ModuleDict({k: Zero(len(ctrl.loop_cfg[k].inputs), n, B, dtype, dev)
                                  for k, n in LOOP_OUTPUTS.items()}), "off"
    if not isinstance(weights, Mapping) or not set(weights) <= set(LOOP_OUTPUTS):
        raise ConfigError("weights", _checks.describe(weights), "'init' (the approximators' initial weights, frozen), "
                          f"'off' (no approximator, no robust term) or a mapping of loops {list(LOOP_OUTPUTS)} to "
                          "Approximators or their state dicts")
    out = copy.deepcopy(ctrl.approx)
    for loop, w in weights.items():
        if isinstance(w, Approximator):
            a = ctrl.approx[loop]
            if (w.batch_size, w.n_in, w.n_out) != (a.batch_size, a.n_in, a.n_out):
                raise ConfigError(f"weights.{loop}", f"{type(w).__name__}({w.n_in} -> {w.n_out}, B = {w.batch_size})",
                                  f"an approximator ({a.n_in} -> {a.n_out}, B = {a.batch_size}) like the config's")
            out[loop] = copy.deepcopy(w).to(dtype=dtype, device=dev)
        elif isinstance(w, Mapping):
            try:
                out[loop].load_state_dict({k: torch.as_tensor(v) for k, v in w.items()})
            except (RuntimeError, KeyError) as err:
                raise ConfigError(f"weights.{loop}", sorted(w), f"the state dict of the config's {loop} approximator "
                                  f"{type(out[loop]).__name__} ({str(err).splitlines()[0]})") from None
        else:
            raise ConfigError(f"weights.{loop}", _checks.describe(w), "an Approximator or its state dict")
    return out, "given"


def _trim_row(names: Sequence[str], tr) -> list[float]:
    """The command row at the trim (the operating point's commands)."""
    values = {"alpha_c": float(tr.alpha), "beta_c": 0.0, "mu_c": 0.0, "V_c": float(tr.x[0, 3]),
              "gamma_c": float(tr.x[0, 4]), "chi_c": float(tr.x[0, 5])}
    return [values[n] for n in names]


def linearize_closed_loop(cfg: ExperimentConfig | Any = None, *, weights: str | Mapping[str, Any] = "init",
                          check_equilibrium: bool = True) -> ClosedLoopLinear:
    """Linearise one controller period of the closed loop of ``cfg`` at the nominal trim (forward-mode autodiff).

    Parameters
    ----------
    cfg : an :class:`~hsuav_torch.experiment.config.ExperimentConfig` (or a dict / DictConfig merged onto the
        defaults) of ``hsuav-run``: vehicle, scenario (its mode, Mach and altitude: the trim), controller, actuator,
        approximator, ``sim.dt``; a parameter grid gives one model per point (``sim.batch_size`` environments
        each). None: the defaults (manoeuvre scenario, attitude mode, MLP approximators). Uncertainty and faults
        must be ``none``.
    weights : ``"init"`` (the configured approximators at their initial weights, frozen; robust terms on), ``"off"``
        (no approximator and no robust term) or a mapping loop -> Approximator / state dict (given weights, frozen).
    check_equilibrium : refuse a point that is not an equilibrium of the loop (|F(s0) - s0| > 1e-9 on a kept state).

    Returns
    -------
    ClosedLoopLinear, discrete time with dt = ``controller.dt`` (s), float64.

    Raises
    ------
    TrimError : the condition cannot be trimmed (the message says what to change).
    LinearizationError : a non-finite derivative, a neutral state that is not neutral, or (with
        ``check_equilibrium``) a point that is not an equilibrium.
    ConfigError : an invalid config, uncertainty or faults, or bad ``weights``.
    """
    cfg = _linear_config(cfg if cfg is not None else ExperimentConfig())
    _, (vehicle, plant, ctrl, scenario, tr) = _build(cfg)
    dtc, dt = cfg.controller.dt, cfg.sim.dt
    n_sub = round(dtc / dt)
    B = vehicle.batch_size
    approx, word = _approximators(ctrl, weights)
    work = copy.deepcopy(ctrl)  # the running controller is never touched
    work.approx = approx
    work.loop_cfg = {k: dataclasses.replace(v, adapt=False, freeze_on_saturation=False)
                     for k, v in ctrl.loop_cfg.items()}
    names = tuple(scenario.commands(0.0, tr))
    row0 = torch.tensor(_trim_row(names, tr), dtype=torch.float64)
    x0 = tr.x.double().expand(B, 12).clone()
    u_trim = tr.u.double().expand(B, 4).clone()
    s_init = plant.initial_state(x0, u_trim)
    with torch.no_grad():  # the controller at rest at the trim, after one period has started its filters
        x, u_meas = plant.split(s_init)
        state, _, _ = work.step(work.initial_state(x0, u_trim), plant.faults.measure(x), u_meas,
                                commands_from_row(names, row0, scenario.mode, B))
    s0 = torch.stack([*s_init.vehicle, *s_init.actuators, *_read_controller(work, state)], -1)
    ctrl_names = tuple(n for _, ns in _controller_parts(work) for n in ns)
    full_names = (*STATE_NAMES, *_ACTUATOR_NAMES, *ctrl_names)
    n, nr, nw = s0.shape[-1], len(names), len(INPUT_NAMES)

    def period(z: Tensor) -> tuple[Tensor, Tensor]:
        s = s0 + z[:n]
        row, w = row0 + z[n:n + nr], z[n + nr:]
        cols = s.unbind(-1)
        ps = PlantState(VehicleState(*cols[:12]), ActuatorState(*cols[12:17]))
        x, u_meas = plant.split(ps)
        nxt_state, u_cmd, _ = work.step(_write_controller(work, state, cols[17:]), plant.faults.measure(x), u_meas,
                                        commands_from_row(names, row, scenario.mode, B))
        u_in = ControlInput(*(c + w[i] for i, c in enumerate(u_cmd)))
        for _ in range(n_sub):
            ps, _ = plant.advance(ps, u_in, dt)
        nxt = torch.stack([*ps.vehicle, *ps.actuators, *_read_controller(work, nxt_state)], -1)
        return nxt, torch.stack(tuple(u_cmd), -1)

    z0 = torch.zeros(n + nr + nw, dtype=torch.float64)
    (jf, jy), (f0, y0) = torch.func.jacfwd(period, has_aux=False)(z0), _primal(period, z0)
    for name, M, rows in (("A|B", jf, full_names), ("C|D", jy, _COMMAND_NAMES)):
        bad = ~torch.isfinite(M)
        if bool(bad.any()):
            e, i, j = (int(v) for v in torch.nonzero(bad)[0])
            col = (*full_names, *names, *(f"w_{u}" for u in INPUT_NAMES))[j]
            raise LinearizationError(
                f"singular linearisation of the closed loop: d({rows[i]})/d({col}) is {float(M[e, i, j])} in "
                f"environment {e} ({name}). The controller inverts b1 (1/cos beta) and b2 (the control effectiveness) "
                f"and the plant divides by V, cos gamma, cos beta: linearise at a trim with |beta|, |gamma| < 90 deg "
                f"where every surface is effective (scenario.mach, scenario.altitude, vehicle)")
    neutral = _NEUTRAL + (("chi",) if scenario.mode == "attitude" else ())
    keep = [i for i, s in enumerate(full_names) if s not in neutral]
    drop = [full_names.index(s) for s in neutral]
    Af, Bf, Cf, Df = jf[..., :n], jf[..., n:], jy[..., :n], jy[..., n:]
    for M, what in ((Af[:, keep][:, :, drop], "next state"), (Cf[:, :, drop], "actuator command")):
        if bool((M != 0).any()):
            e, i, j = (int(v) for v in torch.nonzero(M)[0])
            raise LinearizationError(f"the {what} depends on the neutral state {neutral[j]} (entry {float(M[e, i, j]):.3g} "
                                     f"in environment {e}): the reduced closed-loop model would not be exact")
    residual = (f0 - s0)[:, keep]
    kept = tuple(full_names[i] for i in keep)
    if check_equilibrium:
        worst = residual.abs().max(-1)
        e = int(worst.values.argmax())
        if float(worst.values[e]) > EQUILIBRIUM_TOL:
            j = int(worst.indices[e])
            raise LinearizationError(
                f"the trim is not an equilibrium of the closed loop: one period moves {kept[j]} by "
                f"{float(residual[e, j]):.3g} in environment {e} (tolerance {EQUILIBRIUM_TOL:g}). With frozen weights "
                f"whose N(0) != 0 (weights after adaptation) the loop settles elsewhere: linearise with weights='init' "
                f"or 'off', or pass check_equilibrium=False to take the Jacobian at the trim anyway")
    in_names = (*names, *(f"w_{u}" for u in INPUT_NAMES))
    vehicle_kept = tuple(s for s in kept if s in STATE_NAMES)
    C_states = torch.zeros(B, len(vehicle_kept), len(keep), dtype=torch.float64)
    for r, s in enumerate(vehicle_kept):
        C_states[:, r, kept.index(s)] = 1.0
    A = Af[:, keep][:, :, keep]
    return ClosedLoopLinear(
        A=A, B=Bf[:, keep], C=torch.cat((C_states, Cf[:, :, keep]), 1),
        D=torch.cat((torch.zeros(B, len(vehicle_kept), len(in_names), dtype=torch.float64), Df), 1), dt=dtc,
        x0=s0[:, keep], u0=torch.cat((row0, torch.zeros(nw, dtype=torch.float64))), residual=residual,
        state_names=kept, input_names=in_names, output_names=(*vehicle_kept, *_COMMAND_NAMES), mode=scenario.mode,
        weights=word, condition={"mach": cfg.scenario.mach, "altitude": cfg.scenario.altitude})


def _primal(fn, z: Tensor) -> tuple[Tensor, Tensor]:
    with torch.no_grad():
        return fn(z)


def loop_frequency_response(model: ClosedLoopLinear, channel: str, omega: np.ndarray, env: int = 0) -> np.ndarray:
    """L_i(e^{j omega dt}) [K] at the frequencies ``omega`` [K] (rad/s) of the loop broken at ``channel`` (others
    closed; negative-feedback convention), from the state-space model by one linear solve per frequency."""
    a, b, c = model.broken(channel, env)
    return _response(a, b, c, model.dt, np.asarray(omega, dtype=float))


def _response(a: np.ndarray, b: np.ndarray, c: np.ndarray, dt: float, omega: np.ndarray) -> np.ndarray:
    n = a.shape[0]
    z = np.exp(1j * omega * dt)
    m = z[:, None, None] * np.eye(n) - a[None]
    x = np.linalg.solve(m, np.broadcast_to(b.astype(complex), (omega.shape[0], n, 1)))
    return -(c @ x)[:, 0, 0]


def _unstable(a: np.ndarray) -> int:
    """Eigenvalues of a outside the unit circle by more than :data:`NEUTRAL_TOL` (the rest count as stable or as a
    slow drift)."""
    return int((np.abs(np.linalg.eigvals(a)) > 1.0 + NEUTRAL_TOL).sum())


def _gain_margins(a: np.ndarray, b: np.ndarray, c: np.ndarray, limit: float = 1e4, points: int = 240
                  ) -> tuple[float, float]:
    """(up, down): the loop-gain factors g nearest 1, above and below, past which the loop with its gain scaled
    (A_i + g B_i C_i) has more unstable eigenvalues than at g = 1 (inf / 0: none within [1/limit, limit]). A scan of
    ``points`` factors per direction (logarithmic), then bisection to 1e-9 relative."""
    n1 = _unstable(a + b @ c)

    def worse(g: float) -> bool:
        return _unstable(a + g * (b @ c)) > n1

    out = []
    for end in (limit, 1.0 / limit):
        grid = np.geomspace(1.0, end, points)[1:]
        bad = next((i for i, g in enumerate(grid) if worse(g)), None)
        if bad is None:
            out.append(math.inf if end > 1 else 0.0)
            continue
        ok, no = (1.0 if bad == 0 else float(grid[bad - 1])), float(grid[bad])
        while abs(math.log(no / ok)) > 1e-9:
            mid = math.sqrt(ok * no)
            ok, no = (mid, no) if not worse(mid) else (ok, mid)
        out.append(math.sqrt(ok * no))
    return out[0], out[1]


def _bisect(f, lo: float, hi: float, iters: int = 60) -> float:
    """A root of the real function f in [lo, hi] (f(lo), f(hi) of opposite signs), by bisection in log omega."""
    flo = f(lo)
    for _ in range(iters):
        mid = math.sqrt(lo * hi)
        fm = f(mid)
        if (fm > 0) == (flo > 0):
            lo, flo = mid, fm
        else:
            hi = mid
    return math.sqrt(lo * hi)


def loop_margins(model: ClosedLoopLinear, channels: Sequence[str] = tuple(CHANNELS), env: int = 0,
                 points: int = 6000, omega_min: float = 1e-4) -> dict[str, Margins]:
    """Loop-at-a-time margins of environment ``env`` at each of ``channels`` (:class:`Margins`).

    The loop transfer is evaluated exactly from the state-space model on a logarithmic grid of ``points``
    frequencies from ``omega_min`` to the Nyquist frequency pi/dt (rad/s), densified about the broken loop's
    lightly damped poles; every crossing (|L| = 1, and L crossing the negative real axis, also at omega = 0 and at
    Nyquist where L is real) is refined by bisection. A crossing of the negative real axis at L = -1/g means the
    loop with its gain scaled by g is marginally stable: the gain margins are the nearest such g above and below 1.
    The phase margin is 180 deg + arg L at a gain crossover (the smallest over the crossovers), the delay margin
    min_i (PM_i mod 360 deg) / omega_i, the stability margin min |1 + L| over the grid.

    python-control's :func:`control.stability_margins` is not used for the numbers: on these 28-state discrete
    models with a dozen poles within 0.4 % of z = 1 its polynomial method is ill-conditioned and its FRD fallback
    reports hundreds of spurious crossings (docs/analysis.md); :meth:`ClosedLoopLinear.loop` exports the same L_i
    to python-control for its plots and tools, and tests/test_closed_loop_linear.py checks this response against
    python-control's evaluation of that object and every gain margin against the eigenvalues of the loop with the
    gain scaled."""
    nyq = math.pi / model.dt
    out = {}
    for ch in channels:
        a, b, c = model.broken(ch, env)
        with np.errstate(divide="ignore", invalid="ignore"):  # an eigenvalue z = 0 (a state that is overwritten)
            poles = np.log(np.linalg.eigvals(a).astype(complex)) / model.dt
        extra = [abs(p.imag) * (1 + d) for p in poles if omega_min < abs(p.imag) < nyq and abs(p.real) < 0.1 * abs(p.imag)
                 for d in np.linspace(-5, 5, 41) * max(abs(p.real) / abs(p.imag), 1e-6)]
        w = np.unique(np.concatenate((np.geomspace(omega_min, nyq * (1 - 1e-9), points), extra)))
        w = w[(w >= omega_min) & (w < nyq)]
        L = _response(a, b, c, model.dt, w)

        def at(x: float) -> complex:
            return complex(_response(a, b, c, model.dt, np.array([x]))[0])

        # gain crossovers: |L| = 1
        mag = np.log(np.abs(L))
        gc = [_bisect(lambda x: math.log(abs(at(x))), w[i], w[i + 1])
              for i in np.nonzero(np.sign(mag[:-1]) != np.sign(mag[1:]))[0]]
        # crossings of the negative real axis, and the real ends (omega = 0: z = 1; Nyquist: z = -1)
        im = L.imag
        pc = [_bisect(lambda x: at(x).imag, w[i], w[i + 1])
              for i in np.nonzero((np.sign(im[:-1]) != np.sign(im[1:])) & (L.real[:-1] < 0) & (L.real[1:] < 0))[0]]
        a_open_unstable = _unstable(a)
        gain_up, gain_down = _gain_margins(a, b, c)
        pms = sorted((x, math.degrees(math.remainder(math.pi + np.angle(at(x)), 2 * math.pi))) for x in gc)
        if pms:
            wc, pm = pms[-1]
            dm = min(math.radians(p % 360.0) / x for x, p in pms)
        else:
            pm, wc, dm = math.inf, math.nan, math.inf
        out[ch] = Margins(ch, gain_up, gain_down, pm, wc, dm, float(np.abs(1 + L).min()), tuple(sorted(pc)),
                          tuple(pms), a_open_unstable)
    return out


def _set_key(cfg: ExperimentConfig, key: str, value: float) -> ExperimentConfig:
    if key not in SWEEP_KEYS:
        raise ConfigError("sweep key", key, f"one of {list(SWEEP_KEYS)}")
    group, name = key.split(".")
    out = copy.deepcopy(cfg)
    setattr(out, group, dataclasses.replace(getattr(out, group), **{name: float(value)}))
    return out


def margins_sweep(cfg: ExperimentConfig | Any, key: str, values: Sequence[float], *,
                  weights: str | Mapping[str, Any] = "init", channels: Sequence[str] = tuple(CHANNELS)
                  ) -> list[dict]:
    """Margins and the spectral radius with ``key`` (one of :data:`SWEEP_KEYS`: ``controller.k2`` 1/s,
    ``controller.k3`` 1/s, ``controller.tau2`` s, ``controller.tau3`` s, ``actuator.tau`` s) set to each of
    ``values``, the rest of ``cfg`` as it is. ``controller.tau2`` acts in flight-path mode only (in attitude mode
    the step-2 reference is the prefilter's output): a sweep of it in attitude mode is refused.

    Returns one dict per value: ``value``, ``spectral_radius`` (max |z| of environment 0), ``margins``
    (channel -> :class:`Margins`), or ``error`` (the message of a value whose model could not be made)."""
    base = as_experiment_config(cfg if cfg is not None else ExperimentConfig())
    if key not in SWEEP_KEYS:
        raise ConfigError("sweep key", key, f"one of {list(SWEEP_KEYS)}")
    if key == "controller.tau2":
        if build_scenario(base.scenario).mode != "flight_path":
            raise ConfigError("sweep key", key, "a key that acts in this scenario's mode: tau2 filters step 2's "
                              "virtual control in flight-path mode only (e.g. scenario=paper)")
    rows = []
    for v in values:
        try:
            m = linearize_closed_loop(_set_key(base, key, v), weights=weights)
        except (LinearizationError, TrimError, ConfigError) as err:
            rows.append({"value": float(v), "error": f"{type(err).__name__}: {err}"})
            continue
        rows.append({"value": float(v), "spectral_radius": float(m.spectral_radius()[0]),
                     "margins": loop_margins(m, channels)})
    return rows


def adapted_approximators(cfg: ExperimentConfig | Any, duration_s: float) -> dict[str, Approximator]:
    """The approximators of ``cfg``'s closed loop after flying ``duration_s`` seconds of its scenario with
    adaptation on (the nonlinear loop, :class:`~hsuav_torch.sim.closed_loop.ControllerPeriod`, float64), as copies:
    the ``weights`` of :func:`linearize_closed_loop` 'after some adaptation'."""
    if not _checks.is_real(duration_s, lambda v: v >= 0):
        raise ArgumentError("duration_s", repr(duration_s), "a duration >= 0 s")
    cfg = _linear_config(cfg if cfg is not None else ExperimentConfig())
    plan, (vehicle, plant, ctrl, scenario, tr) = _build(cfg)
    n = round(duration_s / cfg.controller.dt)
    period, carry, table = controller_period(plan, plant, ctrl, tr, n + 1, outputs="state")
    with torch.no_grad():
        for k in range(n):
            carry, _ = period(carry, period.inputs(carry, k * cfg.controller.dt, table[k]))
    ctrl.load_weights(carry.controller)
    return {k: copy.deepcopy(a) for k, a in ctrl.approx.items()}


@dataclass(frozen=True)
class StepCheck:
    """The linear model's step response against the nonlinear closed loop's (see :func:`step_response_check`).

    time : Tensor [T] (s).  nonlinear, linear : Tensor [T, p], output deviations from the trim (rad, rad/s, m/s, -).
    outputs : the p names.  step : float, the command step (SI, rad).  command : the stepped command's name.
    error : dict output -> max_k |nonlinear - linear| (SI).  peak : dict output -> max_k |nonlinear| (SI).
    """

    time: Tensor
    nonlinear: Tensor
    linear: Tensor
    outputs: tuple[str, ...]
    command: str
    step: float
    error: dict
    peak: dict


def step_response_check(cfg: ExperimentConfig | Any, model: ClosedLoopLinear, command: str = "alpha_c",
                        step: float = math.radians(0.05), duration_s: float = 3.0,
                        outputs: Sequence[str] = ("alpha", "beta", "mu", "q", "V", "delta_e_cmd")) -> StepCheck:
    """A command step of ``step`` (rad, m/s) on ``command`` at t = 0 through the nonlinear closed loop of ``cfg``
    (:class:`~hsuav_torch.sim.closed_loop.ControllerPeriod`: the controller, filters, actuators and RK4 plant of a
    run, adaptation off, environment 0) and through ``model`` (:meth:`ClosedLoopLinear.simulate`), over
    ``duration_s`` seconds. ``model`` must be the linear model of ``cfg`` with its approximators (``weights`` 'off'
    for ``cfg`` with approximator none, 'init' with adaptation off)."""
    if command not in model.input_names[:-len(INPUT_NAMES)]:
        raise ArgumentError("command", repr(command), f"one of {list(model.input_names[:-len(INPUT_NAMES)])}")
    cfg = _linear_config(cfg if cfg is not None else ExperimentConfig())
    for loop in ("loop1", "loop2", "loop3"):
        getattr(cfg.approximator, loop).adapt = False
    plan, (vehicle, plant, ctrl, scenario, tr) = _build(cfg)
    n = round(duration_s / cfg.controller.dt)
    period, carry, _ = controller_period(plan, plant, ctrl, tr, n + 1)
    names = period.names
    row = torch.tensor(_trim_row(names, tr), dtype=torch.float64)
    row[names.index(command)] += step
    x0 = {nm: float(v) for nm, v in zip(STATE_NAMES, tr.x[0].double())}
    c0 = dict(zip(_COMMAND_NAMES, (float(v) for v in tr.u[0].double())))
    nl = []
    with torch.no_grad():
        for k in range(n):
            carry, out = period(carry, period.inputs(carry, k * cfg.controller.dt, row))
            x, u_cmd = out["x"], out["u_cmd"]
            now = {**{nm: float(getattr(x, nm)[0]) - x0[nm] for nm in STATE_NAMES},
                   **{nm: float(c[0]) - c0[nm] for nm, c in zip(_COMMAND_NAMES, u_cmd)}}
            nl.append([now[o] for o in outputs])
    u = torch.zeros(n, len(model.input_names), dtype=torch.float64)
    u[:, model.input_names.index(command)] = step
    lin = model.simulate(u)[:, [model.output_names.index(o) for o in outputs]]
    nl_t = torch.tensor(nl, dtype=torch.float64)
    err = {o: float((nl_t[:, j] - lin[:, j]).abs().max()) for j, o in enumerate(outputs)}
    peak = {o: float(nl_t[:, j].abs().max()) for j, o in enumerate(outputs)}
    return StepCheck(torch.arange(n, dtype=torch.float64) * cfg.controller.dt, nl_t, lin, tuple(outputs), command,
                     float(step), err, peak)


# --- tables -----------------------------------------------------------------------------------------------------------
def _db(v: float) -> str:
    return "∞" if v == math.inf else "−∞" if v == -math.inf else f"{v:.1f}"


def margins_table(margins: Mapping[str, Margins]) -> str:
    """A markdown table of :func:`loop_margins`' result, one row per channel."""
    rows = ["| channel | gain margin up [dB] | gain margin down [dB] | phase margin [deg] | crossover [rad/s] | "
            "delay margin [ms] | min \\|1 + L\\| | broken-loop unstable poles |", "|---|---|---|---|---|---|---|---|"]
    for m in margins.values():
        rows.append(f"| {m.channel} | {_db(m.gain_up_db)} | {_db(m.gain_down_db)} | {m.phase_margin_deg:.1f} | "
                    f"{m.crossover_rad_s:.3g} | {m.delay_margin_s * 1e3:.1f} | {m.stability_margin:.3f} | "
                    f"{m.open_loop_unstable} |")
    return "\n".join(rows)


def margins_sweep_table(rows: Sequence[Mapping[str, Any]], key: str) -> str:
    """A markdown table of :func:`margins_sweep`' rows: per value, max |z| and per channel GM up / PM / DM."""
    channels = next((list(r["margins"]) for r in rows if "margins" in r), [])
    head = f"| {key} | max \\|z\\| | " + " | ".join(f"{c}: GM↑ dB / PM deg / DM ms" for c in channels) + " |"
    out = [head, "|" + "---|" * (2 + len(channels))]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['value']:g} | – | " + " | ".join("–" for _ in channels) + " |")
            continue
        cells = [f"{_db(m.gain_up_db)} / {m.phase_margin_deg:.1f} / {m.delay_margin_s * 1e3:.1f}"
                 for m in r["margins"].values()]
        out.append(f"| {r['value']:g} | {r['spectral_radius']:.9f} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def slow_modes(model: ClosedLoopLinear, count: int = 6, env: int = 0) -> list[dict]:
    """The ``count`` eigenvalues nearest the unit circle: z, |z|, the equivalent s = ln z / dt (1/s) and the two
    states with the largest participation (|l_k r_k|, normalised)."""
    a = model.A[model._env(env)].detach().cpu().numpy()
    z, r = np.linalg.eig(a)
    left = np.linalg.inv(r)
    part = np.abs(left.T * r)  # [state, mode]
    part = part / part.sum(0, keepdims=True)
    out = []
    for i in np.argsort(-np.abs(z))[:count]:
        top = np.argsort(-part[:, i])[:2]
        with np.errstate(divide="ignore"):
            s = complex(np.log(complex(z[i])) / model.dt)
        out.append({"z": complex(z[i]), "abs": float(abs(z[i])), "s": s,
                    "states": [(model.state_names[k], float(part[k, i])) for k in top]})
    return out
