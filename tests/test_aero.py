"""Aerodynamic fits against the test vectors and against values computed by hand from the printed fits."""

from __future__ import annotations

import math

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.vehicle import aero

D = math.radians


def test_test_vector_static() -> None:
    # docs/sources/test_vectors.md: alpha 2 deg, beta 1 deg, M 15, dL -5, dR -10, dr 3 deg.
    c = H.aero_coefficients(torch.tensor(D(2.0), dtype=torch.float64), torch.tensor(D(1.0), dtype=torch.float64),
                            torch.tensor(15.0, dtype=torch.float64), torch.tensor(D(-5.0), dtype=torch.float64),
                            torch.tensor(D(-10.0), dtype=torch.float64), torch.tensor(D(3.0), dtype=torch.float64))
    expected = {"CL": 2.541770000000e-02, "CD": 6.056062056300e-03, "CY": -5.852570375268e-03,
                "Cl": -8.227960962629e-04, "Cm": -2.024800939281e-03, "Cn": -1.638234935425e-03}
    for k, v in expected.items():
        assert c[k].item() == pytest.approx(v, rel=1e-11), k


def test_hand_computed_cl_at_zero_deflection() -> None:
    # CL at alpha = 4 deg, M = 10, both elevons and rudder at 0, term by term from the printed fits.
    a, M = 4.0, 10.0
    cla = (-8.19e-02 + 4.70e-02 * M + 1.86e-02 * a - 4.73e-04 * a * M - 9.19e-03 * M ** 2 - 1.52e-04 * a ** 2
           + 5.99e-07 * (a * M) ** 2 + 7.74e-04 * M ** 3 + 4.08e-06 * a ** 3 - 2.93e-05 * M ** 4
           - 3.91e-07 * a ** 4 + 4.12e-07 * M ** 5 + 1.30e-08 * a ** 5)
    cl_d0 = -1.45e-05 + 1.01e-04 * a + 7.10e-06 * M + 4.70e-06 * a * M  # CL_da(a, M, 0), twice
    z = torch.zeros((), dtype=torch.float64)
    c = H.aero_coefficients(torch.tensor(D(a), dtype=torch.float64), z, torch.tensor(M, dtype=torch.float64), z, z, z)
    assert c["CL"].item() == pytest.approx(cla + 2 * cl_d0, rel=1e-13)
    # Lateral terms cancel between the elevons at zero differential deflection and zero sideslip.
    assert abs(c["Cl"].item()) < 1e-17 and abs(c["CY"].item()) < 1e-17


def test_hand_computed_rudder_yaw() -> None:
    # Cn with only the rudder deflected by 10 deg at alpha 0, M 20, beta 0 (elevon terms cancel).
    a, M, d = 0.0, 20.0, 10.0
    cn_dr = 2.85e-18 - 3.59e-19 * a - 1.26e-19 * M - 5.28e-04 * d + 1.39e-05 * a * d + 1.57e-20 * a * M \
        + 1.65e-05 * M * d - 3.13e-07 * a * M * d
    z = torch.zeros((), dtype=torch.float64)
    c = H.aero_coefficients(z, z, torch.tensor(M, dtype=torch.float64), z, z, torch.tensor(D(d), dtype=torch.float64))
    assert c["Cn"].item() == pytest.approx(cn_dr, rel=1e-12)


@pytest.mark.parametrize("a, cyb, cnb, cmq", [(0.0, -0.371, -0.0613, -0.223), (4.0, -0.371, -0.0629, -0.238),
                                              (8.0, -0.391, -0.0674, -0.337), (12.0, -0.428, -0.0707, -0.440)])
def test_derivatives_against_table(a: float, cyb: float, cnb: float, cmq: float) -> None:
    # winged_cone_data.md s. 3.2 table at M = 15 (3 significant figures).
    t = lambda v: torch.tensor(v, dtype=torch.float64)  # noqa: E731
    z = t(0.0)
    b = aero.evaluate_fits(t(a), t(15.0), z, z, z)
    assert b["CYb"].item() == pytest.approx(cyb, abs=1.5e-3)
    assert b["Cnb"].item() == pytest.approx(cnb, abs=1.5e-4)
    assert b["Cmq"].item() == pytest.approx(cmq, abs=1.5e-3)


def test_sign_conventions() -> None:
    """Positive differential elevon (left TEU more) rolls left; positive rudder (TEL) yaws left."""
    z = torch.zeros((), dtype=torch.float64)
    M = torch.tensor(15.0, dtype=torch.float64)
    base = H.aero_coefficients(z, z, M, z, z, z)
    roll = H.aero_coefficients(z, z, M, torch.tensor(D(5.0), dtype=torch.float64),
                               torch.tensor(D(-5.0), dtype=torch.float64), z)
    yaw = H.aero_coefficients(z, z, M, z, z, torch.tensor(D(5.0), dtype=torch.float64))
    assert roll["Cl"].item() < base["Cl"].item()
    assert yaw["Cn"].item() < base["Cn"].item() and yaw["CY"].item() > base["CY"].item()
    # Trailing edge up elevons pitch the nose up and reduce lift (S1 p. 6-7).
    up = H.aero_coefficients(z, z, M, torch.tensor(D(10.0), dtype=torch.float64),
                             torch.tensor(D(10.0), dtype=torch.float64), z)
    assert up["Cm"].item() > base["Cm"].item() and up["CL"].item() < base["CL"].item()


def test_broadcasting_and_float32() -> None:
    g = torch.Generator().manual_seed(0)
    alpha = torch.rand(5, 1, generator=g, dtype=torch.float64) * D(12.0)
    mach = 4.0 + 20.0 * torch.rand(1, 7, generator=g, dtype=torch.float64)
    d = (torch.rand(5, 7, generator=g, dtype=torch.float64) - 0.5) * D(40.0)
    c64 = H.aero_coefficients(alpha, 0.01, mach, d, -d, 0.5 * d)
    c32 = H.aero_coefficients(alpha.float(), torch.tensor(0.01), mach.float(), d.float(), -d.float(), 0.5 * d.float())
    for k in aero.COEFFS:
        assert c64[k].shape == (5, 7) and c32[k].dtype == torch.float32
        torch.testing.assert_close(c32[k].double(), c64[k], rtol=1e-4, atol=2e-6)


def test_control_derivative_tables_match_autograd() -> None:
    g = torch.Generator().manual_seed(1)
    a = torch.rand(6, generator=g, dtype=torch.float64) * 12.0
    M = 4.0 + 20.0 * torch.rand(6, generator=g, dtype=torch.float64)
    d = ((torch.rand(6, 3, generator=g, dtype=torch.float64) - 0.5) * 40.0).requires_grad_(True)
    vals = aero.control_increments(a, M, d[:, 0], d[:, 1], d[:, 2])
    ders = aero.control_increments(a, M, d[:, 0].detach(), d[:, 1].detach(), d[:, 2].detach(), wrt="d")
    for k in aero.COEFFS:
        (grad,) = torch.autograd.grad(vals[k].sum(), d, retain_graph=True)
        torch.testing.assert_close(ders[k], grad, rtol=1e-12, atol=1e-18)


def _py(text: str, **v: float) -> float:
    return eval(" ".join(text.split()).replace("^", "**"), dict(v))  # noqa: S307 - the printed fit as Python arithmetic


def test_tables_match_python_eval_of_printed_text() -> None:
    """The monomial tables evaluate each printed polynomial exactly as Python evaluates its text."""
    g = torch.Generator().manual_seed(2)
    t = lambda v: torch.tensor(v, dtype=torch.float64)  # noqa: E731
    for _ in range(10):
        a, M, dl, dr, du = (-1 + 13 * torch.rand(1, generator=g).item(), 4 + 20 * torch.rand(1, generator=g).item(),
                            *(-20 + 40 * torch.rand(3, generator=g)).tolist())
        got = aero.evaluate_fits(t(a), t(M), t(dl), t(dr), t(du))
        for name, text in aero._BASIC.items():
            assert got[name].item() == pytest.approx(_py(text, a=a, M=M), rel=1e-12, abs=1e-12), name
        for name in aero.COEFFS:
            want = (aero._LEFT_SIGN[name] * _py(aero._ELEVON[name], a=a, M=M, d=dl)
                    + _py(aero._ELEVON[name], a=a, M=M, d=dr) + _py(aero._RUDDER[name], a=a, M=M, d=du))
            # abs: Cm_dr cancels terms of order 10 at Mach 24.
            assert got[f"{name}_control"].item() == pytest.approx(want, rel=1e-12, abs=1e-12), name
