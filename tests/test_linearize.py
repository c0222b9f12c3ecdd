"""Linearisation and modes (hsuav_torch.analysis): A, B, C, D against reverse-mode autodiff, a hand derivation,
central differences of the plant and of the independent body-axis formulation; batched = per environment; the
python-control round trip; the mode classification; and the errors on bad input."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import TV_U, TV_X
from reference_body_axis import body_derivatives, wind_to_body

import hsuav_torch as H
from hsuav_torch.analysis import (MODES, LinearizationError, MissingDependencyError, approximations, linearize,
                                  mode_summary, mode_table, modes, spread_table, sweep_modes, sweep_table)
from hsuav_torch.vehicle import aero as _aero
from hsuav_torch.vehicle.atmosphere import atmosphere

OUTPUTS = ["alpha", "mach", "qbar", "n_z", "n_y"]
UNCERTAINTY = {"aero": 0.2, "mass": 0.1, "inertia": 0.1}


@pytest.fixture(scope="module")
def nominal() -> H.analysis.LinearModel:
    return linearize(H.WingedCone(), outputs=OUTPUTS)


@pytest.fixture(scope="module")
def uncertain() -> tuple[H.WingedCone, H.analysis.LinearModel]:
    plant = H.WingedCone(batch_size=3, uncertainty=UNCERTAINTY, seed=5)
    return plant, linearize(plant, outputs=OUTPUTS)


def _f(plant: H.WingedCone, outputs=OUTPUTS):
    """(x [B, 12], u [B, 4]) -> (dx/dt [B, 12], y [B, p]) through the plant's public tensor API (checked)."""
    fns = H.analysis.OUTPUTS

    def f(x: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        xs, us = H.named(H.VehicleState, x), H.named(H.ControlInput, u)
        ys = [x[:, H.vehicle.STATE_NAMES.index(o)] if o in H.vehicle.STATE_NAMES else fns[o](plant, xs, us)
              for o in outputs]
        return plant.derivatives(x, u), torch.stack(ys, -1)

    return f


# The scale of each variable (x then u) that sets the finite-difference step.
_SCALES = torch.tensor([1e3, 1e3, 1e3, 1e2] + [1e-2] * 8 + [1e-2, 1e-2, 1e-2, 1e-1], dtype=torch.float64)


def _central(f, x: torch.Tensor, u: torch.Tensor, rel: float = 1e-3) -> tuple[torch.Tensor, torch.Tensor]:
    """[df/dx, df/du] and [dg/dx, dg/du] ([B, 12, 16], [B, p, 16]) by central differences with one Richardson
    extrapolation (step rel * scale and half of it: an O(h^4) error)."""
    z = torch.cat((x, u), -1)

    def d(h: float, j: int) -> tuple[torch.Tensor, torch.Tensor]:
        e = torch.zeros_like(z)
        e[:, j] = h
        (fp, yp), (fm, ym) = f(*(z + e).split([12, 4], -1)), f(*(z - e).split([12, 4], -1))
        return (fp - fm) / (2 * h), (yp - ym) / (2 * h)

    cols_f, cols_y = [], []
    for j in range(16):
        h = rel * float(_SCALES[j])
        (f1, y1), (f2, y2) = d(h, j), d(h / 2, j)
        cols_f.append((4 * f2 - f1) / 3)
        cols_y.append((4 * y2 - y1) / 3)
    return torch.stack(cols_f, -1), torch.stack(cols_y, -1)


def _close(ad: torch.Tensor, fd: torch.Tensor, rtol: float, row_tol: float) -> None:
    """|ad - fd| <= rtol |ad| + row_tol * (largest |entry| of the row), entrywise."""
    row = ad.abs().amax(-1, keepdim=True)
    excess = (ad - fd).abs() - (rtol * ad.abs() + row_tol * row)
    assert float(excess.max()) <= 0, f"worst excess {float(excess.max()):.3e} at {torch.nonzero(excess > 0)[:5]}"


def _classified_eigenvalues(ms) -> torch.Tensor:
    """The 9 classified eigenvalues of every environment [B, 9] (complex128), in MODES order."""
    return torch.cat(list(ms.eigenvalues.values()), -1)


def test_jacobians_equal_central_differences(nominal, uncertain) -> None:
    """A, B, C, D (jacfwd) against central differences of the plant's public derivatives(): within 1e-8 of each entry
    plus 1e-10 of its row's largest entry (the differences' truncation and rounding: the worst entry uses 18 % of
    that)."""
    for model, plant in ((nominal, H.WingedCone()), (uncertain[1], uncertain[0])):
        jf, jy = _central(_f(plant), model.x0, model.u0)
        _close(torch.cat((model.A, model.B), -1), jf, 1e-8, 1e-10)
        _close(torch.cat((model.C, model.D), -1), jy, 1e-8, 1e-10)


def test_forward_mode_equals_reverse_mode(nominal) -> None:
    """jacfwd (the package) and jacrev of the same function agree to round-off."""
    plant = H.WingedCone()
    f = _f(plant)
    z0 = torch.cat((nominal.x0[0], nominal.u0[0]))

    def g(z: torch.Tensor) -> torch.Tensor:
        dx, y = f(z[:12].unsqueeze(0), z[12:].unsqueeze(0))
        return torch.cat((dx[0], y[0]))

    rev = torch.func.jacrev(g)(z0)
    fwd = torch.cat((torch.cat((nominal.A[0], nominal.B[0]), -1), torch.cat((nominal.C[0], nominal.D[0]), -1)))
    _close(fwd, rev, 1e-13, 1e-15)


def test_entries_equal_a_hand_derivation() -> None:
    """At a state away from trim (the shared test vector: gamma, chi, beta, mu, p, q, r all non-zero), the kinematic
    entries, the rate-damping and gyroscopic entries, the surface columns (the plant's analytic b2) and the
    throttle column equal their derivatives written out by hand, to round-off."""
    plant = H.WingedCone()
    x, u = torch.tensor([TV_X], dtype=torch.float64), torch.tensor([TV_U], dtype=torch.float64)
    m = linearize(plant, (x, u))
    A, B = m.A[0], m.B[0]
    n = {s: i for i, s in enumerate(H.vehicle.STATE_NAMES)}
    h, _, _, V, gam, chi, alpha, beta, mu, p, q, r = TV_X
    g = plant.gravity
    atm = atmosphere(torch.tensor(h, dtype=torch.float64))
    rho, a_snd = float(atm["density"]), float(atm["speed_of_sound"])
    qs = 0.5 * rho * V * V * plant.s_ref
    zero = torch.zeros((), dtype=torch.float64)  # the rate-damping fits do not depend on the deflections
    damp = _aero.evaluate_fits(torch.tensor(math.degrees(alpha), dtype=torch.float64),
                               torch.tensor(V / a_snd, dtype=torch.float64), zero, zero, zero)
    Ix, Iy, Iz = float(plant.ixx), float(plant.iyy), float(plant.izz)
    b, c = plant.span, plant.chord
    expected = {
        ("h", "V"): math.sin(gam), ("h", "gamma"): V * math.cos(gam),
        ("x_north", "V"): math.cos(gam) * math.cos(chi), ("x_north", "gamma"): -V * math.sin(gam) * math.cos(chi),
        ("x_north", "chi"): -V * math.cos(gam) * math.sin(chi), ("x_east", "chi"): V * math.cos(gam) * math.cos(chi),
        ("V", "gamma"): -g * math.cos(gam),
        ("alpha", "q"): 1.0, ("alpha", "p"): -math.tan(beta) * math.cos(alpha),
        ("alpha", "r"): -math.tan(beta) * math.sin(alpha),
        ("beta", "p"): math.sin(alpha), ("beta", "r"): -math.cos(alpha),
        ("mu", "p"): math.cos(alpha) / math.cos(beta), ("mu", "r"): math.sin(alpha) / math.cos(beta),
        ("p", "p"): qs * b * float(damp["Clp"]) * b / (2 * V) / Ix,
        ("p", "r"): (qs * b * float(damp["Clr"]) * b / (2 * V) + (Iy - Iz) * q) / Ix,
        ("p", "q"): (Iy - Iz) * r / Ix,
        ("q", "q"): qs * c * float(damp["Cmq"]) * c / (2 * V) / Iy,
        ("q", "p"): (Iz - Ix) * r / Iy, ("q", "r"): (Iz - Ix) * p / Iy,
        ("r", "r"): qs * b * float(damp["Cnr"]) * b / (2 * V) / Iz,
        ("r", "p"): (qs * b * float(damp["Cnp"]) * b / (2 * V) + (Ix - Iy) * q) / Iz,
        ("r", "q"): (Ix - Iy) * p / Iz,
    }
    for (row, col), want in expected.items():
        assert float(A[n[row], n[col]]) == pytest.approx(want, rel=1e-12, abs=1e-15), (row, col)
    b2 = plant.control_effectiveness(x, u)[0]
    assert torch.allclose(B[9:12, :3], b2, rtol=1e-12, atol=1e-15)
    dT = qs * 0.02576  # d T / d phi, Wang-Stengel C_T = 0.02576 phi below phi = 1
    assert float(B[n["V"], 3]) == pytest.approx(dT * math.cos(alpha) * math.cos(beta) / float(plant.mass), rel=1e-12)


def test_eigenvalues_equal_those_of_the_body_axis_formulation(nominal) -> None:
    """The independent body-axis model (tests/reference_body_axis.py: u, v, w, a quaternion, positions), linearised
    by central differences at the same trim, has the same 9 non-zero eigenvalues (the other four are 0: north,
    east, heading and the quaternion's norm); eigenvalues do not depend on the state coordinates."""
    plant = H.WingedCone()
    xb = wind_to_body(nominal.x0)
    u = nominal.u0
    scales = [1e3] * 3 + [1e2, 1.0, 10.0] + [1e-2] * 7
    cols = []
    for j in range(13):
        hj = 1e-4 * scales[j]
        e = torch.zeros_like(xb)
        e[:, j] = hj
        c1 = (body_derivatives(plant, xb + e, u) - body_derivatives(plant, xb - e, u)) / (2 * hj)
        c2 = (body_derivatives(plant, xb + e / 2, u) - body_derivatives(plant, xb - e / 2, u)) / hj
        cols.append((4 * c2 - c1) / 3)
    ev_body = torch.linalg.eigvals(torch.stack(cols, -1)[0]).numpy()
    ours = _classified_eigenvalues(modes(nominal))[0].numpy()
    for lam in ours:
        nearest = ev_body[np.argmin(np.abs(ev_body - lam))]
        assert abs(nearest - lam) <= 1e-6 * abs(lam) + 1e-9, (lam, nearest)
    zeros = np.sort(np.abs(ev_body))[:4]
    assert np.all(zeros < 1e-9), zeros


def test_batched_equals_per_environment(uncertain) -> None:
    """Each environment of a batched linearisation equals the same environment trimmed and linearised alone."""
    plant, model = uncertain
    for e in range(plant.batch_size):
        alone = linearize(plant.select([e]), outputs=OUTPUTS)
        for name in ("A", "B", "C", "D", "x0", "u0"):
            assert torch.allclose(getattr(model, name)[e], getattr(alone, name)[0], rtol=1e-9, atol=1e-12), (e, name)
    # and the environments do differ (the test would pass trivially otherwise)
    assert float((model.A[0] - model.A[1]).abs().max()) > 1e-3


def test_python_control_round_trip(nominal, uncertain) -> None:
    """control.ss of the model: the same matrices and names, and poles equal to the package's eigenvalues."""
    control = pytest.importorskip("control")
    for model in (nominal, uncertain[1]):
        systems = model.to_control(None)
        assert len(systems) == model.batch_size
        for e, sys_ in enumerate(systems):
            assert isinstance(sys_, control.StateSpace)
            for k in ("A", "B", "C", "D"):
                assert np.array_equal(getattr(sys_, k), getattr(model, k)[e].numpy())
            assert sys_.state_labels == list(model.state_names)
            assert sys_.input_labels == list(model.input_names)
            assert sys_.output_labels == list(model.output_names)
            poles = np.sort_complex(np.asarray(sys_.poles()))
            ev = np.sort_complex(model.eigenvalues()[e].numpy())
            assert np.allclose(poles, ev, rtol=1e-12, atol=1e-12)
            ours = _classified_eigenvalues(modes(model))[e].numpy()  # the classified modes are among the poles
            assert all(np.min(np.abs(poles - lam)) < 1e-12 for lam in ours)


def test_missing_python_control_names_the_install_command(nominal, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "control", None)  # import control -> ImportError
    with pytest.raises(MissingDependencyError, match=r"pip install -e \.\[analysis\]") as info:
        nominal.to_control(0)
    assert isinstance(info.value, ImportError)


def test_core_imports_without_python_control() -> None:
    """The package, the analysis module and the modes report need no python-control."""
    code = ("import sys; sys.modules['control'] = None\n"
            "import hsuav_torch as H, hsuav_torch.analysis as A\n"
            "m = A.modes(A.linearize(H.WingedCone()))\n"
            "assert 'control' not in sys.modules or sys.modules['control'] is None\n"
            "print(len(m.roots(0)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "9"


# --- modes --------------------------------------------------------------------------------------------------------

def test_default_condition_modes(nominal) -> None:
    """Mach 15, 33,528 m, light vehicle: the open-loop instability the docs note (about +4.5 s^-1 in pitch, +4.0 s^-1
    in yaw) is the split short period and Dutch roll; each root matches its literal approximation and lives in its
    mode's states."""
    ms = modes(nominal)
    roots = {(r.mode, r.index): r for r in ms.roots(0)}
    sp, dr = roots[("short_period", 0)], roots[("dutch_roll", 0)]
    assert not sp.oscillatory and 4.3 < sp.eigenvalue.real < 4.7
    assert not dr.oscillatory and 3.8 < dr.eigenvalue.real < 4.2
    assert roots[("short_period", 1)].eigenvalue.real < 0 and roots[("dutch_roll", 1)].eigenvalue.real < 0
    approx = approximations(nominal)
    assert np.allclose([sp.eigenvalue, roots[("short_period", 1)].eigenvalue], approx["short_period"], rtol=1e-3)
    assert np.allclose([dr.eigenvalue, roots[("dutch_roll", 1)].eigenvalue], approx["dutch_roll"], rtol=3e-2)
    ph = roots[("phugoid", 0)]
    assert ph.oscillatory and ph.eigenvalue.imag == pytest.approx(approx["phugoid"][0].imag, rel=0.15)
    assert roots[("roll", 0)].eigenvalue.real == pytest.approx(approx["roll"][0].real, rel=0.15)
    assert roots[("spiral", 0)].eigenvalue.real > 0 and abs(roots[("spiral", 0)].eigenvalue) < 0.02
    assert abs(roots[("height", 0)].eigenvalue) < 1e-2
    for r in ms.roots(0):
        assert r.purity > (0.45 if r.mode == "phugoid" else 0.9), (r.mode, r.participation)
        assert sum(r.participation.values()) == pytest.approx(1.0)
    # every eigenvalue of A is either classified or one of the three neutral zeros
    ev = nominal.eigenvalues()[0].numpy()
    ours = _classified_eigenvalues(ms)[0].numpy()
    rest = [z for z in ev if np.min(np.abs(ours - z)) > 1e-12]
    assert len(rest) == 3 and np.allclose(rest, 0.0, atol=1e-12)
    assert ms.neutral_states == ("x_north", "x_east", "chi")
    table = mode_table(ms)
    assert table.count("\n") == 1 + 8  # header, rule, 2 + 1 + 1 + 2 + 1 + 1 rows (the phugoid pair once)
    assert "0.1545" in table  # the short period's time to double, ln 2 / 4.487


def test_classification_does_not_depend_on_units(nominal) -> None:
    """Participation factors are invariant under a rescaling of the states (h in km, V in km/s, angles in deg)."""
    s = torch.ones(12, dtype=torch.float64)
    s[0], s[3], s[4:9] = 1e-3, 1e-3, 180 / math.pi
    S, Si = torch.diag(s), torch.diag(1 / s)
    scaled = dataclasses.replace(nominal, A=S @ nominal.A @ Si, B=S @ nominal.B, C=nominal.C @ Si)
    a, b = modes(nominal), modes(scaled)
    for mode in MODES:
        assert torch.allclose(a.eigenvalues[mode], b.eigenvalues[mode], rtol=1e-9, atol=1e-12), mode
        assert torch.allclose(a.participation[mode], b.participation[mode], atol=1e-7), mode


def test_oscillatory_short_period_and_dutch_roll_are_classified(nominal) -> None:
    """With the signs of M_alpha and N_beta flipped (a statically stable vehicle), the short period and the Dutch roll
    become stable oscillatory pairs, and the classifier still finds them (and the other modes) in their places."""
    n = {s: i for i, s in enumerate(nominal.state_names)}
    A = nominal.A.clone()
    A[0, n["q"], n["alpha"]] *= -1
    A[0, n["r"], n["beta"]] *= -1
    ms = modes(dataclasses.replace(nominal, A=A))
    for mode in ("short_period", "dutch_roll"):
        z = ms.eigenvalues[mode][0]
        assert z[0].imag > 0 and z[1] == z[0].conj() and z[0].real < 0, (mode, z)
    omega = math.sqrt(float(nominal.A[0, n["q"], n["alpha"]]))  # |M_alpha|^(1/2): the undamped frequency
    assert abs(complex(ms.eigenvalues["short_period"][0, 0]).imag - omega) < 0.05
    assert ms.eigenvalues["phugoid"][0, 0].imag > 0
    assert float(ms.score[0]) > 0.8


def test_spread_over_uncertainty_and_sweep(uncertain) -> None:
    plant, model = uncertain
    ms = modes(model)
    assert ms.batch_size == 3
    table = spread_table(ms)
    assert "| 3 | 0 |" in table.splitlines()[2]  # short period (a): unstable in all 3, oscillatory in none
    summary = mode_summary(ms)
    assert len(summary["modes"]["short_period"]["roots"][0]["re"]) == 3
    cond = {"mach": 15.0, "altitude": 33_528.0, "gamma": 0.0, "bank": 0.0}
    points = sweep_modes(plant.nominal(1), "mach", [6.0, 15.0], cond)
    assert points[0].modes is None and "TrimError" in points[0].error  # Mach 6 at 33.5 km does not trim
    sp = points[1].modes.eigenvalues["short_period"]
    assert torch.allclose(sp, modes(linearize(plant.nominal(1))).eigenvalues["short_period"])
    text = sweep_table(points, "mach")
    assert "mach = 6" in text and "| 15 | 1.154 |" in text


# --- bad input ----------------------------------------------------------------------------------------------------

def test_untrimmable_condition_says_what_to_change() -> None:
    with pytest.raises(H.TrimError, match="cannot trim at Mach 6.*Choose a condition the vehicle can trim"):
        linearize(H.WingedCone(), mach=6.0)


def test_singular_point_is_a_clear_error() -> None:
    x = torch.tensor([TV_X], dtype=torch.float64)
    x[0, 3] = 0.0  # V = 0: the wind-axis equations divide by V
    u = torch.tensor([TV_U], dtype=torch.float64)
    with pytest.raises(LinearizationError, match="singular linearisation.*V > 0"):
        linearize(H.WingedCone(), (x, u), check_validity=False)


def test_point_outside_the_fits_is_refused() -> None:
    x = torch.tensor([TV_X], dtype=torch.float64)
    x[0, 6] = math.radians(14.0)
    u = torch.tensor([TV_U], dtype=torch.float64)
    with pytest.raises(LinearizationError, match="alpha = 14 deg, outside.*check_validity=False"):
        linearize(H.WingedCone(), (x, u))
    linearize(H.WingedCone(), (x, u), check_validity=False)  # accepted on request


def test_modes_of_a_non_equilibrium_are_refused() -> None:
    point = (torch.tensor([TV_X], dtype=torch.float64), torch.tensor([TV_U], dtype=torch.float64))
    m = linearize(H.WingedCone(), point)
    with pytest.raises(LinearizationError, match="not at an equilibrium.*check_equilibrium=False"):
        modes(m)
    assert modes(m, check_equilibrium=False).batch_size == 1


def test_repeated_eigenvalue_and_inexact_reduction_are_refused(nominal) -> None:
    A = torch.zeros_like(nominal.A)
    A[0, 0, 3] = 1.0  # h_dot = V: a Jordan block (eigenvalue 0 twice, one eigenvector)
    with pytest.raises(LinearizationError, match="numerically dependent"):
        modes(dataclasses.replace(nominal, A=A))
    with pytest.raises(LinearizationError, match="cannot drop state 'h'"):
        nominal.reduced(["V", "gamma", "alpha", "q"])


def test_bad_arguments() -> None:
    plant = H.WingedCone()
    with pytest.raises(H.ConfigError, match="outputs"):
        linearize(plant, outputs=["alpha", "load"])
    with pytest.raises(H.ArgumentError, match="point.x"):
        linearize(plant, (torch.zeros(1, 11, dtype=torch.float64), torch.zeros(1, 4, dtype=torch.float64)))
    with pytest.raises(H.ConfigError, match="trim.mach"):
        linearize(plant, mach=30.0)
