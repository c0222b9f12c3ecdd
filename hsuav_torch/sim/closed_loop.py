"""The closed loop for a batch: one controller period (measure, control, adapt, integrate the plant, check the
envelope) and the scenario's commands at every period. Plain arguments; the run from a config is
:func:`hsuav_torch.experiment.simulation.simulate`."""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass
from typing import Any, Mapping, NamedTuple

import torch
from torch import Tensor
from torch.utils import _pytree as pytree

from .._lowering import small_sum
from ..control.dsc import ControllerState, ControllerTelemetry, DynamicSurfaceController
from ..errors import ConfigError
from ..vehicle.atmosphere import atmosphere
from ..vehicle.dynamics import mix_elevons
from ..vehicle.state import INPUT_NAMES, STATE_NAMES, ControlInput, VehicleState, named, stacked
from ..vehicle.trim import TrimResult
from .faults import FaultInputs
from .metrics import StreamingMetrics
from .plant import ActuatedPlant, PlantState
from .scenarios import Scenario

__all__ = ["ControllerPeriod", "PeriodCarry", "PeriodInputs", "own", "CommandStream", "Envelope", "command_table",
           "commands_from_row", "lumped_uncertainty", "tracking_errors", "pack_sample"]


@dataclass
class Envelope:
    """Where an environment counts as diverged; it is then frozen and reported (time, reason, state)."""

    alpha_max_deg: float = 30.0
    beta_max_deg: float = 20.0
    rate_max_rad_s: float = 3.0
    mach_min: float = 2.0
    mach_max: float = 30.0
    altitude_min: float = 0.0
    altitude_max: float = 86_000.0


def command_table(scenario, tr, times: list[float], like: Tensor) -> tuple[tuple[str, ...], Tensor]:
    """The scenario's commands at ``times`` (s) as (names, table [len(times), n]) on ``like``'s device and dtype."""
    names = tuple(scenario.commands(times[0], tr))
    rows = [[float(c[n]) for n in names] for c in (scenario.commands(t, tr) for t in times)]
    return names, torch.tensor(rows, dtype=like.dtype, device=like.device)


class CommandStream:
    """The scenario's commands at every controller period k (t = k dt) of a run, ``stream[k]`` [n] (names in
    ``names``), evaluated a chunk of periods at a time as the run reaches them, so that a controller period reads
    one row and runs no Python per command, and a long run tabulates nothing up front.

    Every row is checked against the flight envelope the controller can fly when it is evaluated
    (:class:`ConfigError` naming ``scenario.params`` if not). The constructor evaluates and checks the first
    ``check_periods`` periods (all of a run up to ~9 min of simulated time at 500 Hz), so that a bad scenario
    fails at start-up; the run then reads those chunks instead of evaluating them again.

    Parameters
    ----------
    scenario, tr : the scenario and the nominal trim its commands are relative to.
    dt : s, the controller period.  n_periods : int, periods of the run.  like : a tensor of the run's dtype and device.
    limits : command name -> (lo, hi) (rad): the envelope each command must stay inside (others are not checked).
    params : the scenario's parameters (``scenario.params``), named in the error.
    """

    def __init__(self, scenario: Scenario, tr: TrimResult, dt: float, n_periods: int, like: Tensor,
                 limits: Mapping[str, tuple[float, float]], params: Mapping[str, Any] | None = None,
                 chunk: int = 4096, check_periods: int = 2**18) -> None:
        self.scenario, self.tr, self.like, self.chunk = scenario, tr, like, chunk
        self.dt, self.n_periods, self.limits, self.params = dt, n_periods, dict(limits), dict(params or {})
        self.names = tuple(scenario.commands(0.0, tr))
        self._index, self._rows = -1, like.new_empty(0)
        self._checked = {i: self._evaluate(i) for i in range(math.ceil(min(n_periods, check_periods) / chunk))}

    def __getitem__(self, k: int) -> Tensor:
        if not 0 <= k < self.n_periods:
            raise IndexError(f"controller period {k} outside [0, {self.n_periods})")
        i = k // self.chunk
        if i != self._index:
            rows = self._checked.pop(i, None)  # checked at start-up: not evaluated again, and released once read
            self._index, self._rows = i, rows if rows is not None else self._evaluate(i)
        return self._rows[k - i * self.chunk]

    def _evaluate(self, i: int) -> Tensor:
        """The rows [chunk, n] of chunk ``i``, checked against the envelope."""
        ks = range(i * self.chunk, min((i + 1) * self.chunk, self.n_periods))
        times = [k * self.dt for k in ks]
        names, rows = command_table(self.scenario, self.tr, times, self.like)
        lo = torch.tensor([self.limits.get(n, (-math.inf, math.inf))[0] for n in names], dtype=rows.dtype)
        hi = torch.tensor([self.limits.get(n, (-math.inf, math.inf))[1] for n in names], dtype=rows.dtype)
        cpu = rows.cpu()
        bad = ~(torch.isfinite(cpu) & (cpu >= lo) & (cpu <= hi))
        if bool(bad.any()):
            r, j = (int(v) for v in torch.nonzero(bad)[0])
            name, v, t = names[j], float(cpu[r, j]), times[r]
            raise ConfigError("scenario.params", self.params,
                              f"commands inside the flight envelope: {name} = {math.degrees(v):.4g} deg at "
                              f"t = {t:.3f} s is outside [{math.degrees(lo[j]):.4g}, {math.degrees(hi[j]):.4g}] deg "
                              f"(controller.alpha_min_deg/alpha_max_deg, mu_max_deg; |beta|, |gamma| <= 5 deg)")
        return rows


def commands_from_row(names: tuple[str, ...], row: Tensor, mode: str, B: int) -> dict[str, Tensor]:
    """The controller's command dict (``V_c``, ``beta_c`` [B] and ``x2c`` [B, 3] or ``x1c`` [B, 2]) from one
    row [n] of :class:`CommandStream`."""
    c = dict(zip(names, row.unbind(-1)))
    out = {"V_c": c["V_c"].expand(B), "beta_c": c["beta_c"].expand(B)}
    if mode == "attitude":
        out["x2c"] = torch.stack((c["alpha_c"], c["beta_c"], c["mu_c"])).expand(B, 3)
    else:
        out["x1c"] = torch.stack((c["gamma_c"], c["chi_c"])).expand(B, 2)
    return out


def _divergence(x: VehicleState, env: Envelope) -> tuple[Tensor, Tensor]:
    """(diverged [B] bool, index into DIVERGENCE_REASONS [B] of the first failed check, -1 if none) from the envelope
    checks of the state x. Elementwise over the state's components (no [B, 6] stack of the checks)."""
    mach = x.V / atmosphere(x.h.clamp(0.0, 86_000.0), check=False)["speed_of_sound"]
    rate_max = env.rate_max_rad_s
    checks = (~functools.reduce(operator.and_, (torch.isfinite(c) for c in x)),
              x.alpha.abs() > math.radians(env.alpha_max_deg),
              x.beta.abs() > math.radians(env.beta_max_deg),
              (x.p.abs() > rate_max) | (x.q.abs() > rate_max) | (x.r.abs() > rate_max),
              (mach < env.mach_min) | (mach > env.mach_max),
              (x.h < env.altitude_min) | (x.h > env.altitude_max))
    reason = torch.full_like(x.h, -1, dtype=torch.long)
    for i in reversed(range(len(checks))):  # the first failed check wins
        reason = torch.where(checks[i], i, reason)
    return reason >= 0, reason


def tracking_errors(x: VehicleState, cmd: dict[str, Tensor], tel: ControllerTelemetry) -> dict[str, Tensor]:
    """The tracking error [B] of every channel the metrics follow: alpha, beta, mu against step 2's reference x2d
    (rad), V against its command (m/s) and, in flight-path mode, gamma, chi as step 1's errors z1 (rad)."""
    alpha_d, beta_d, mu_d = tel.x2d.unbind(-1)
    errs = {"alpha": x.alpha - alpha_d, "beta": x.beta - beta_d, "mu": x.mu - mu_d, "V": x.V - cmd["V_c"]}
    if tel.z1 is not None:
        errs["gamma"], errs["chi"] = tel.z1.unbind(-1)
    return errs


def lumped_uncertainty(plant: ActuatedPlant, ctrl: DynamicSurfaceController, x: VehicleState, u0: ControlInput,
                       tel: ControllerTelemetry, faults: FaultInputs | None = None) -> tuple[Tensor, Tensor]:
    """(Delta2 [B, 3] rad/s, Delta3 [B, 3] rad/s^2): what the controller's nominal model leaves out of steps 2 and 3 in
    this period, the terms its approximators N2, N3 estimate (docs/controller.md#adaptive-laws)::

        Delta2 = f2(x, u) - f2,nom(x^, u0)                      f2 = [alpha, beta, mu]_dot - b1 [p, q, r]
        Delta3 = f3(x, u) - f3,nom(x^, u0) - b2,nom(x^, u0) du  f3 = [p, q, r]_dot

    with f from the true plant (its uncertainty, the period's faults and disturbances ``faults``) at the true state
    ``x`` and the input the airframe feels with the surfaces at the controller's commands u = u0 + du (throttle as
    measured), and the nominal terms as the controller ``ctrl`` computed them at its measurement x^ (``tel``:
    ``f2_nom``, ``f3_nom``, ``b2``, ``du``).
    Since the error dynamics are z2_dot = -k2 z2 + b1 z3 + Delta2 - N2 - r2 + (filter error) and z3_dot = -k3 z3 -
    b1^T z2 + Delta3 - N3 - v3 + (actuator lag), N_i - Delta_i is what the approximator leaves uncancelled."""
    du = tel.du.unbind(-1)
    left, right = mix_elevons(u0.delta_e + du[0], u0.delta_a + du[1])
    dx = plant.vehicle_derivatives(x, plant.airframe_input((left, right, u0.delta_r + du[2]), u0.throttle, faults),
                                   faults)
    delta3 = torch.stack((dx.p, dx.q, dx.r), -1) - tel.f3_nom - small_sum(tel.b2 * tel.du.unsqueeze(1), -1)
    return ctrl.attitude_drift(x, dx) - tel.f2_nom, delta3


def pack_sample(layout: Mapping[str, tuple[str, ...]], signals: Mapping[str, Tensor]) -> Tensor:
    """The signals named by ``layout`` (name -> component names), each [B, ...] in ``signals``, as one tensor [B, n]:
    their columns in the layout's order (what a run logs per sample, :attr:`ControllerPeriod.layout`)."""
    parts = [signals[k] for k in layout]
    B = parts[0].shape[0]
    return torch.cat([t.reshape(B, -1) for t in parts], -1)


class PeriodInputs(NamedTuple):
    """What one controller period reads besides its carry, made by :meth:`ControllerPeriod.inputs` on the host:
    ``commands``, one row [n] of :class:`CommandStream`, and ``faults``, the period's faults, disturbance and sensor
    noise time (:class:`~hsuav_torch.sim.faults.FaultInputs`). Tensors, so that a compiled period serves every value."""

    commands: Tensor
    faults: FaultInputs


class PeriodCarry(NamedTuple):
    """What one controller period hands the next (a pytree of tensors [B]): the joint plant state ``s``
    (PlantState), the surfaces measured in the previous period ``u_prev`` (ControlInput, for the rate metric), the
    controller's state (:class:`~hsuav_torch.control.dsc.ControllerState`, its adapted weights included), the
    metrics' accumulators (:meth:`~hsuav_torch.sim.metrics.StreamingMetrics.initial`, the divergence record
    included) and ``exits``, the plant steps each environment spent outside the aerodynamic fits' range (int64)."""

    s: PlantState
    u_prev: ControlInput
    controller: ControllerState
    metrics: dict[str, Tensor]
    exits: Tensor


class ControllerPeriod:
    """One controller period of the closed loop for the whole batch, a pure function ``period(carry, inputs) ->
    (carry, out)``; the unit the fast path compiles.

    Measure, run the controller (its adaptation and filters included), accumulate the metrics, integrate the
    plant over the period in ``n_sub`` steps of ``dt`` with the commands held, count fit-range exits, and check
    the flight envelope, freezing diverged environments. Everything that evolves is in the :class:`PeriodCarry`;
    what varies with time (the commands, the faults, the disturbance, the sensor noise's time) is in the
    :class:`PeriodInputs` (:meth:`inputs`, the host's part of the period); the numbers a run may vary (gains, time
    constants, adaptation gains, uncertainty draws) are tensors of the objects it holds (``plant``, ``ctrl``), read
    as inputs. No host synchronisation and no Python that depends on the data, so that ``torch.compile`` makes one
    graph of it, from the first period on (:class:`~hsuav_torch._lowering.PrecompiledStep`).

    Returns the next carry (the plant state frozen where diverged) and a dict: ``new`` (bool [B], diverged in this
    period), ``reason`` (index into DIVERGENCE_REASONS [B]), ``alarm`` (bool []: an environment diverged or left the
    fits' range in this period, so that a run checks one flag per period on the host) and, by ``outputs``:

    * ``"telemetry"``: ``x`` (VehicleState), ``u_meas``, ``u_cmd`` (ControlInput), ``cmd``, ``tel`` (the controller's
      :class:`~hsuav_torch.control.dsc.ControllerTelemetry`), ``lyapunov`` ([B], the composite Lyapunov value) and,
      with ``approximation``, ``Delta2``, ``Delta3`` (:func:`lumped_uncertainty`), for an analysis that reads them;
    * ``"sample"``: ``sample``, the signals a run logs in one tensor [B, n] (:func:`pack_sample`; :attr:`layout`
      names its columns), and ``weights``, the adapted tensors of each grid point's first environment [G, k]
      (:attr:`weight_layout`): what a run that logs trajectories records, in two outputs, since a compiled period's
      output tensors cost more than computing them (docs/performance.md);
    * ``"state"``: nothing more (a run without trajectory logging).
    """

    OUTPUTS = ("telemetry", "sample", "state")

    def __init__(self, plant: ActuatedPlant, ctrl: DynamicSurfaceController, metrics: StreamingMetrics,
                 envelope: Envelope, dt: float, dtc: float, mode: str, names: tuple[str, ...], u_trim: ControlInput,
                 outputs: str = "telemetry", approximation: bool = True, point_size: int | None = None) -> None:
        if outputs not in self.OUTPUTS:
            raise ValueError(f"outputs={outputs!r}: expected one of {self.OUTPUTS}")
        if plant.faults is None:
            raise ValueError("the closed loop's plant needs its Faults (none active: Faults of an empty FaultSpec)")
        self.plant, self.ctrl, self.metrics, self.faults = plant, ctrl, metrics, plant.faults
        self.mode, self.names, self.u_trim, self.outputs = mode, names, u_trim, outputs
        self.approximation = approximation
        self.point_size = point_size or plant.vehicle.batch_size
        self.layout = self._sample_layout()
        self.weight_layout = self._weight_layout()
        self.envelope, self.dt, self.dtc = envelope, dt, dtc
        self.n_sub = round(self.dtc / self.dt)

    @classmethod
    def at_trim(cls, plant: ActuatedPlant, ctrl: DynamicSurfaceController, scenario: Scenario, tr: TrimResult,
                n_periods: int, *, dt: float, dtc: float, envelope: Envelope,
                limits: Mapping[str, tuple[float, float]], params: Mapping[str, Any] | None = None,
                outputs: str = "telemetry", approximation: bool = True, point_size: int | None = None
                ) -> tuple["ControllerPeriod", PeriodCarry, CommandStream]:
        """(period, initial carry, the commands of periods 0 .. n_periods - 1) for a run of ``scenario`` that starts
        with every environment at the nominal trim ``tr`` and the controller at rest there. ``dt``: s, the plant step;
        ``dtc``: s, the controller period; ``limits``, ``params``: :class:`CommandStream`'s; ``outputs``: what each
        period returns (the class's doc); ``approximation``: compute the lumped uncertainty and the approximators'
        error against it every period; ``point_size``: environments per grid point (default: the batch), whose first
        environment's adapted tensors a logged sample holds."""
        B, dev, dtype = plant.vehicle.batch_size, plant.vehicle.device, plant.vehicle.dtype
        x0 = tr.x.to(dev, dtype).expand(B, 12).contiguous()
        u_trim = tr.u.to(dev, dtype).expand(B, 4).contiguous()
        channels = ("alpha", "beta", "mu", "V") if scenario.mode == "attitude" else (
            "gamma", "chi", "alpha", "beta", "mu", "V")
        loops = ("loop2", "loop3") if scenario.mode == "attitude" else ("loop1", "loop2", "loop3")
        commands = CommandStream(scenario, tr, dtc, n_periods, x0, limits, params)
        metrics = StreamingMetrics(channels, B, dev, approximation, loops)
        period = cls(plant, ctrl, metrics, envelope, dt, dtc, scenario.mode, commands.names,
                     own(named(ControlInput, u_trim)), outputs, approximation, point_size)
        carry = PeriodCarry(plant.initial_state(x0, u_trim), named(ControlInput, u_trim),
                            ctrl.initial_state(x0, u_trim), metrics.initial(),
                            torch.zeros(B, dtype=torch.int64, device=dev))
        return period, own(carry), commands

    def _sample_layout(self) -> dict[str, tuple[str, ...]]:
        """:attr:`layout`, the signals of a logged sample in the order of the columns of ``sample``: name -> component
        names.
        The state, the measured and commanded inputs, the references, errors, approximator outputs and robust terms
        of steps 2 and 3, the composite Lyapunov value, the lumped uncertainty (with ``approximation``), the
        commands with, in flight-path mode, step 1's reference, error and approximator output, and the norm of each
        approximator's adapted tensors (``weight_norm_<loop>``). Angles in rad."""
        x2, x3 = ("alpha", "beta", "mu"), ("p", "q", "r")
        layout = {"x": STATE_NAMES, "u": INPUT_NAMES, "u_cmd": INPUT_NAMES, "x2d": x2, "x3d": x3, "z2": x2, "z3": x3,
                  "N2": x2, "N3": x3, "r2": x2, "v3": x3, "lyapunov": ("V",)}
        if self.approximation:
            layout.update(Delta2=x2, Delta3=x3)
        if self.mode == "attitude":
            layout["x2c"] = x2
        else:
            layout.update(x1c=("gamma", "chi"), ref1=("gamma", "chi"), z1=("gamma", "chi"), N1=("alpha", "mu"))
        for loop, a in self.ctrl.approx.items():
            if a.adaptation_gains():
                layout[f"weight_norm_{loop}"] = tuple(a.adaptation_gains())
        return layout

    def _weight_layout(self) -> dict[str, tuple[str, ...]]:
        """:attr:`weight_layout`, the columns of :meth:`weights_sample`: ``<tensor><step>_env0`` -> ``<tensor
        lowercased><row>_<col>`` (every adapted tensor of each approximator, a matrix [rows, cols] per environment;
        step 1's in flight-path mode only). W3_env0 is the paper's Fig. 7."""
        layout = {}
        for i, (loop, a) in enumerate(self.ctrl.approx.items(), start=1):
            if loop == "loop1" and self.mode == "attitude":
                continue
            for name, w in a.adapted().items():
                rows, cols = w.shape[1], w[0].numel() // w.shape[1]
                layout[f"{name}{i}_env0"] = tuple(f"{name.lower()}{r}_{c}" for r in range(rows) for c in range(cols))
        return layout

    def weights_sample(self, state: ControllerState) -> Tensor:
        """The adapted tensors of the controller's ``state`` for the first environment of each grid point, in one
        tensor [G, k] (columns as :attr:`weight_layout`; centres and widths as their change from the initial ones)."""
        parts = []
        for i, (loop, a) in enumerate(self.ctrl.approx.items(), start=1):
            for name, w in state.weights[loop].items():
                if f"{name}{i}_env0" in self.weight_layout:
                    w = a.deviation(name, w) if name in ("C", "Wd") else w
                    parts.append(w[::self.point_size].reshape(w.shape[0] // self.point_size, -1))
        return torch.cat(parts, -1)

    def sample(self, out: dict[str, Any]) -> Tensor:
        """The logged signals of a period's telemetry (``out`` as :meth:`control` returns it) in one tensor [B, n],
        columns as :attr:`layout` orders them (:func:`pack_sample`)."""
        signals = {"x": stacked(out["x"]), "u": stacked(out["u_meas"]), "u_cmd": stacked(out["u_cmd"]),
                   "lyapunov": out["lyapunov"], "Delta2": out["Delta2"], "Delta3": out["Delta3"], **out["cmd"],
                   **{k: v for k, v in out["tel"]._asdict().items() if v is not None}}
        weights = out["controller"].weights
        for loop, a in self.ctrl.approx.items():
            if f"weight_norm_{loop}" in self.layout:
                signals[f"weight_norm_{loop}"] = torch.stack(list(a.weight_norms(weights[loop]).values()), -1)
        return pack_sample(self.layout, signals)

    def inputs(self, carry: PeriodCarry, t: float, commands: Tensor, previous: PeriodInputs | None = None
               ) -> PeriodInputs:
        """The host's part of the period at ``t`` (s): its inputs, from the commands ``commands`` (a row of
        :class:`CommandStream`) and the faults at ``t`` (:meth:`~hsuav_torch.sim.faults.Faults.inputs`: a surface
        sticks where ``carry`` has it at the onset; ``previous``, the inputs of the period before, keep it there)."""
        faults = self.faults.inputs(t, carry.s.actuators[:3], previous.faults if previous is not None else None)
        return PeriodInputs(commands, faults)

    def control(self, carry: PeriodCarry, inputs: PeriodInputs) -> dict[str, Any]:
        """The controller's half of the period (no plant step): also what the run's last sample does. Returns the
        telemetry (as ``outputs="telemetry"``) with the controller's next state (``controller``) and the metrics'
        accumulators with this period (``metrics``)."""
        x, u_meas = self.plant.split(carry.s)
        cmd = commands_from_row(self.names, inputs.commands, self.mode, x.h.shape[0])
        state, u_cmd, tel = self.ctrl.step(carry.controller, self.faults.measure(x, inputs.faults.time), u_meas, cmd)
        errs = tracking_errors(x, cmd, tel)
        surfaces = range(3)  # delta_e, delta_a, delta_r
        acc = self.metrics.update(carry.metrics, errs, [u_meas[i] - self.u_trim[i] for i in surfaces],
                                  [(u_meas[i] - carry.u_prev[i]) / self.dtc for i in surfaces], tel.saturated)
        # The theory's quantities: the composite Lyapunov value, and whether each approximator's inputs left the box
        # [-1, 1]^n their scaling and the RBF grids are made for (the approximation set Omega).
        lyapunov = self.ctrl.lyapunov(tel, state)
        acc = self.metrics.update_stability(acc, lyapunov, {
            loop: small_sum((getattr(tel, f"X{loop[-1]}").abs() > 1.0).to(x.h.dtype), -1) > 0
            for loop in self.metrics.loops})
        delta2 = delta3 = None
        if self.approximation:  # the true lumped uncertainty against the approximators' estimates
            delta2, delta3 = lumped_uncertainty(self.plant, self.ctrl, x, u_meas, tel, inputs.faults)
            acc = self.metrics.update_approximation(acc, {"2": (tel.N2, delta2), "3": (tel.N3, delta3)})
        return {"x": x, "u_meas": u_meas, "u_cmd": u_cmd, "cmd": cmd, "tel": tel, "lyapunov": lyapunov,
                "Delta2": delta2, "Delta3": delta3, "controller": state, "metrics": acc}

    def _logged(self, out: dict[str, Any]) -> dict[str, Tensor]:
        """What ``outputs="sample"`` returns of a period's telemetry: ``sample`` and, with adapted tensors,
        ``weights``."""
        logged = {"sample": self.sample(out)}
        if self.weight_layout:
            logged["weights"] = self.weights_sample(out["controller"])
        return logged

    def finish(self, carry: PeriodCarry, inputs: PeriodInputs) -> tuple[PeriodCarry, dict[str, Any]]:
        """The run's last sample: measured, controlled (the weights adapt once more) and accumulated, not integrated.
        Returns the final carry and the telemetry (:meth:`control`), with what ``outputs="sample"`` logs."""
        carry = carry._replace(s=self.plant.hold_stuck(carry.s, inputs.faults))
        out = self.control(carry, inputs)
        if self.outputs == "sample":
            out.update(self._logged(out))
        return carry._replace(controller=out["controller"], metrics=out["metrics"]), out

    def __call__(self, carry: PeriodCarry, inputs: PeriodInputs) -> tuple[PeriodCarry, dict[str, Any]]:
        carry = carry._replace(s=self.plant.hold_stuck(carry.s, inputs.faults))
        out = self.control(carry, inputs)
        u_cmd, s = out["u_cmd"], carry.s
        s_next, exits = s, torch.zeros_like(carry.exits)
        for _ in range(self.n_sub):
            s_next, outside = self.plant.advance(s_next, u_cmd, self.dt, inputs.faults)
            exits = exits + outside
        div, reason = _divergence(s_next.vehicle, self.envelope)
        diverged = carry.metrics["diverged"]
        new = div & ~diverged
        frozen = div | diverged
        s_next = pytree.tree_map(lambda held, moved: torch.where(frozen, held, moved), s, s_next)
        nxt = PeriodCarry(s_next, out["u_meas"], out["controller"], out["metrics"], carry.exits + exits)
        if self.outputs == "telemetry":
            kept = {k: out[k] for k in ("x", "u_meas", "u_cmd", "cmd", "tel", "lyapunov", "Delta2", "Delta3")}
        else:
            kept = self._logged(out) if self.outputs == "sample" else {}
        return nxt, {**kept, "new": new, "reason": reason, "alarm": (new | (exits > 0)).any()}


def own(tree: Any) -> Any:
    """``tree`` (a pytree of tensors) with every tensor a fresh copy in its own storage, of unit stride where it is a
    column view (other layouts, e.g. batch-last weights, are kept). A carry made so keeps one layout from the first
    period on, as a compiled period's outputs have it, so that its tensor guards (strides, which inputs share
    storage) always hold. A clone, not ``.contiguous()``: at B = 1 a column view counts as contiguous but keeps the
    stride of its row."""
    return pytree.tree_map(lambda t: (t.clone(memory_format=torch.contiguous_format) if t.dim() <= 1 else
                                      t.clone(memory_format=torch.preserve_format)) if isinstance(t, Tensor) else t,
                           tree)
