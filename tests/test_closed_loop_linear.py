"""The closed loop linearised (hsuav_torch.analysis.closed_loop_linear): the linear model's step response against the
nonlinear closed loop (and a broken model failing the same check), the closed-loop eigenvalues, python-control's
poles and loop evaluation against the package's, the margins against independent eigenvalue checks (gain scaled,
actuator delay in samples), the sweep and the errors on bad input."""

from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np
import pytest
import torch

import hsuav_torch as H
from hsuav_torch.analysis.closed_loop_linear import (CHANNELS, NEUTRAL_TOL, ClosedLoopLinear, linearize_closed_loop,
                                                     loop_frequency_response, loop_margins, margins_sweep,
                                                     step_response_check)
from hsuav_torch.errors import ConfigError, LinearizationError, MissingDependencyError, TrimError

NONE = {"approximator": {"name": "none", "loop1": {"kind": "none"}, "loop2": {"kind": "none"},
                         "loop3": {"kind": "none"}}}
PAPER = {"scenario": {"name": "paper"}}
STEP = math.radians(0.05)
# The step-response tolerance: max_k |nonlinear - linear| over the horizon, relative to the output's peak response.
# Measured (2 s, alpha_c + 0.05 deg, approximators off): alpha 3e-6, q 2e-5, delta_e_cmd 1.6e-3, V 1.1e-2 (V's
# first-order response to an alpha step is small, so its quadratic remainder weighs more).
TOLERANCE = {"alpha": 1e-4, "q": 1e-3, "delta_e_cmd": 1e-2, "V": 5e-2}


@pytest.fixture(scope="module")
def off() -> ClosedLoopLinear:
    return linearize_closed_loop(NONE, weights="off")


@pytest.fixture(scope="module")
def frozen() -> ClosedLoopLinear:
    return linearize_closed_loop(weights="init")  # the default MLPs at their initial weights, robust terms on


@pytest.fixture(scope="module")
def flight_path() -> ClosedLoopLinear:
    return linearize_closed_loop(PAPER, weights="init")


def _relative_errors(chk, lin: torch.Tensor | None = None) -> dict[str, float]:
    lin = chk.linear if lin is None else lin
    return {o: float((chk.nonlinear[:, j] - lin[:, j]).abs().max()) / chk.peak[o] for j, o in enumerate(chk.outputs)}


def _step_input(model: ClosedLoopLinear, n: int, command: str = "alpha_c") -> torch.Tensor:
    u = torch.zeros(n, len(model.input_names), dtype=torch.float64)
    u[:, model.input_names.index(command)] = STEP
    return u


def _with_elevator_feedback(model: ClosedLoopLinear, factor: float) -> ClosedLoopLinear:
    """The model with the elevator command's feedback scaled by ``factor`` (0: the channel dropped, -1: its sign
    flipped): A - (1 - factor) B_w C_cmd."""
    b = model.B[:, :, [model.input_names.index("w_delta_e")]]
    c = model.C[:, [model.output_names.index("delta_e_cmd")], :]
    return dataclasses.replace(model, A=model.A - (1.0 - factor) * b @ c)


def test_step_response_matches_the_nonlinear_loop_and_a_broken_model_does_not(off) -> None:
    """alpha_c + 0.05 deg at t = 0, 2 s: the linear model against ControllerPeriod (approximators off) within
    TOLERANCE; the same check fails by orders of magnitude with the elevator channel dropped, its sign flipped, or
    one entry of A with its sign flipped."""
    outputs = tuple(TOLERANCE)
    chk = step_response_check(NONE, off, "alpha_c", STEP, 2.0, outputs)
    assert chk.peak["alpha"] > 0.5 * STEP  # the response is there (the prefilter's 2 rad/s reaches 60 % in 2 s)
    rel = _relative_errors(chk)
    assert all(rel[o] <= TOLERANCE[o] for o in outputs), rel
    n = chk.nonlinear.shape[0]
    cols = [off.output_names.index(o) for o in outputs]
    k = off.state_names.index("x3d_q")
    flipped_entry = off.A.clone()
    flipped_entry[:, off.state_names.index("q"), k] *= -1
    for broken in (_with_elevator_feedback(off, 0.0), _with_elevator_feedback(off, -1.0),
                   dataclasses.replace(off, A=flipped_entry)):
        bad = _relative_errors(chk, broken.simulate(_step_input(broken, n))[:, cols])
        assert bad["alpha"] > 100 * TOLERANCE["alpha"], bad


def test_step_response_with_frozen_weights(frozen) -> None:
    """The same check with the MLPs frozen at their initial weights (their robust terms are gains the model holds):
    1 s; and the model without the robust terms misses it (measured: alpha 9e-4, q 9e-3 of the peak)."""
    outputs = ("alpha", "q", "delta_e_cmd")
    chk = step_response_check({}, frozen, "alpha_c", STEP, 1.0, outputs)
    rel = _relative_errors(chk)
    assert all(rel[o] <= TOLERANCE[o] for o in outputs), rel
    without = linearize_closed_loop(NONE, weights="off")
    bad = _relative_errors(chk, without.simulate(_step_input(without, chk.nonlinear.shape[0]))[
        :, [without.output_names.index(o) for o in outputs]])
    assert bad["alpha"] > 5 * TOLERANCE["alpha"] and bad["q"] > 5 * TOLERANCE["q"], bad


def test_eigenvalues_inside_the_unit_circle_at_the_paper_gains(flight_path, frozen) -> None:
    """Flight-path mode (paper scenario): every |z| < 1 - 1e-5 but the altitude's root (h integrates gamma and
    nothing holds h: z = 1 to rounding, |z| - 1 = +-4e-14). Attitude mode: every |z| < 1 - 1e-4 but the path pair
    (gamma, h: the phugoid at constant alpha, which attitude commands leave open; |z| - 1 < 1e-7, time to double
    > 8 h)."""
    z = flight_path.eigenvalues()[0].abs()
    assert int((z >= 1 - 1e-5).sum()) == 1 and float((z - 1).abs().min()) < 1e-12, float(z.max())
    a = flight_path.A[0].numpy()
    w, r = np.linalg.eig(a)
    i = int(np.argmax(np.abs(w)))
    assert flight_path.state_names[int(np.argmax(np.abs(np.linalg.inv(r)[i] * r[:, i])))] == "h"
    z = frozen.eigenvalues()[0]
    outside = z[z.abs() >= 1]
    assert outside.shape[0] == 2 and float(outside.abs().max()) - 1 < 1e-7
    s = torch.log(outside) / frozen.dt
    assert abs(float(s[0].imag)) == pytest.approx(0.0394, rel=0.01)  # sqrt(g / H_rho): the path mode
    assert float((z.abs()[z.abs() < 1]).max()) < 1 - 1e-4


def test_python_control_poles_and_loops_equal_the_package(frozen) -> None:
    control = pytest.importorskip("control")
    sys_ = frozen.to_control(0)
    assert sys_.dt == frozen.dt == 0.002 and sys_.nstates == len(frozen.state_names)
    ev = frozen.eigenvalues()[0].numpy()
    poles = np.asarray(sys_.poles())
    # 1e-7: the prefilter's critically damped pairs are Jordan blocks, whose eigenvalues rounding moves by sqrt(eps)
    assert max(float(np.min(np.abs(ev - p))) for p in poles) < 1e-7
    assert max(float(np.min(np.abs(poles - e))) for e in ev) < 1e-7
    w = np.array([0.3, 5.0, 22.0, 300.0])
    for ch in CHANNELS:
        L = frozen.loop(ch)
        ref = np.array([complex(L(np.exp(1j * x * frozen.dt))[0, 0]) if np.ndim(L(1.0)) else complex(
            L(np.exp(1j * x * frozen.dt))) for x in w])
        np.testing.assert_allclose(loop_frequency_response(frozen, ch, w), ref, rtol=1e-9)
        assert isinstance(L, control.StateSpace) and L.dt == frozen.dt


def _unstable(a: np.ndarray) -> int:
    return int((np.abs(np.linalg.eigvals(a)) > 1 + NEUTRAL_TOL).sum())


def _delayed(a: np.ndarray, b: np.ndarray, c: np.ndarray, n: int) -> np.ndarray:
    """The loop closed through an n-sample delay of the actuator command (n extra states)."""
    m = a.shape[0]
    out = np.zeros((m + n, m + n))
    out[:m, :m] = a + (b @ c if n == 0 else 0)
    if n:
        out[:m, m + n - 1:] = b
        out[m, :m] = c[0]
        for j in range(1, n):
            out[m + j, m + j - 1] = 1.0
    return out


def test_margins_against_the_eigenvalues(frozen, flight_path) -> None:
    """Each channel's gain margins: the loop with its gain scaled just inside keeps the unstable count of the nominal
    loop, just outside it has more; the delay margin: a delay of floor(DM/dt) samples keeps it, ceil(DM/dt) adds."""
    for model in (frozen, flight_path):
        margins = loop_margins(model)
        for ch, m in margins.items():
            a, b, c = model.broken(ch)
            n1 = _unstable(a + b @ c)
            if math.isfinite(m.gain_up):
                assert _unstable(a + m.gain_up * 0.999 * b @ c) == n1
                assert _unstable(a + m.gain_up * 1.001 * b @ c) > n1, ch
            if m.gain_down > 0:
                assert _unstable(a + m.gain_down * 1.001 * b @ c) == n1
                assert _unstable(a + m.gain_down * 0.999 * b @ c) > n1, ch
            assert 0 < m.phase_margin_deg < 90 and m.crossover_rad_s > 0
            samples = m.delay_margin_s / model.dt
            if samples < 40:
                assert _unstable(_delayed(a, b, c, math.floor(samples))) == n1, ch
                assert _unstable(_delayed(a, b, c, math.ceil(samples))) > n1, ch
    # independently of the eigenvalues: the aileron's upper margin is where the Nyquist curve crosses the negative real
    # axis (L = -1/g at its phase crossover)
    ma = loop_margins(frozen)["delta_a"]
    (w_pc,) = ma.phase_crossovers_rad_s
    assert -1.0 / loop_frequency_response(frozen, "delta_a", np.array([w_pc]))[0].real == pytest.approx(ma.gain_up, rel=1e-4)
    fm = loop_margins(flight_path)
    assert fm["delta_e"].gain_up_db < loop_margins(frozen)["delta_e"].gain_up_db  # x2d's tau2 filter costs margin


def test_sweep(frozen) -> None:
    rows = margins_sweep({}, "controller.k3", [8.0, 13.0], channels=["delta_a"])
    assert [r["value"] for r in rows] == [8.0, 13.0]
    at13 = loop_margins(frozen, ["delta_a"])["delta_a"]
    assert rows[1]["margins"]["delta_a"].phase_margin_deg == pytest.approx(at13.phase_margin_deg, rel=1e-9)
    assert rows[0]["margins"]["delta_a"].crossover_rad_s < at13.crossover_rad_s  # a lower k3, a lower bandwidth
    with pytest.raises(ConfigError, match="flight-path mode"):
        margins_sweep({}, "controller.tau2", [0.01])
    with pytest.raises(ConfigError, match="sweep key"):
        margins_sweep({}, "controller.k9", [1.0])


def test_errors_say_what_to_do(frozen) -> None:
    with pytest.raises(TrimError, match="scenario.mach=6"):
        linearize_closed_loop({"scenario": {"mach": 6.0}})
    with pytest.raises(ConfigError, match="uncertainty=none"):
        linearize_closed_loop({"uncertainty": {"ranges": {"aero": 0.2}}})
    with pytest.raises(ConfigError, match="faults=none"):
        linearize_closed_loop({"faults": {"sensor_noise": {"alpha": 0.01}}})
    with pytest.raises(ConfigError, match="weights"):
        linearize_closed_loop(weights="adapted")
    approx = H.MLP(3, 3, 1, seed=0)
    approx.W += 0.1  # N(0) != 0: the trim is no longer an equilibrium
    with pytest.raises(LinearizationError, match="check_equilibrium=False"):
        linearize_closed_loop(weights={"loop3": approx})
    moved = linearize_closed_loop(weights={"loop3": approx}, check_equilibrium=False)
    assert float(moved.residual.abs().max()) > 1e-6
    approx.W.fill_(float("nan"))  # step 2's N2 not finite: the virtual control x3_bar and the filter x3d with it
    with pytest.raises(LinearizationError, match="singular linearisation"):
        linearize_closed_loop(weights={"loop2": approx}, check_equilibrium=False)


def test_missing_python_control_names_the_extra(monkeypatch, frozen) -> None:
    monkeypatch.setitem(sys.modules, "control", None)  # import control -> ImportError
    with pytest.raises(MissingDependencyError, match=r"pip install -e \.\[analysis\]"):
        frozen.to_control(0)
    with pytest.raises(MissingDependencyError, match="ClosedLoopLinear.loop"):
        frozen.loop("delta_e")
    assert math.isfinite(loop_margins(frozen, ["delta_a"])["delta_a"].phase_margin_deg)  # margins need no control


def test_report_files_and_errors(tmp_path) -> None:
    """report=closed_loop through analyze(): the files, the margins equal the Python API's; bad keys are named."""
    from hsuav_torch.analyze import AnalyzeConfig, analyze

    cfg = AnalyzeConfig()
    cfg.report, cfg.closed_loop.channels, cfg.closed_loop.sweep = "closed_loop", ["delta_a"], {"k3": [13.0]}
    cfg.closed_loop.step_s = 0.1
    summary = analyze(cfg, tmp_path)
    for name in ("closed_loop.md", "closed_loop.json", "closed_loop_model.npz"):
        assert (tmp_path / name).stat().st_size > 0, name
    ref = loop_margins(linearize_closed_loop(), ["delta_a"])["delta_a"]
    assert summary["margins"]["delta_a"]["phase_margin_deg"] == pytest.approx(ref.phase_margin_deg, rel=1e-9)
    assert "## Sweep of controller.k3" in summary["markdown"]
    cfg.closed_loop.sweep = {"controller.k3": [13.0]}
    with pytest.raises(ConfigError, match="closed_loop.sweep.controller.k3"):
        analyze(cfg)
    cfg.closed_loop.sweep, cfg.closed_loop.run = {}, ["scenario=nosuch"]
    with pytest.raises(ConfigError, match="closed_loop.run"):
        analyze(cfg)
