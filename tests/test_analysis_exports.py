"""Analysis exports: the 9-state python-control model of the mode tables (finite DC gain, damping and frequency
response; poles equal to the eigenvalues docs/analysis.md lists) and the files of a ``hsuav-analyze`` run without a
sweep or uncertainty (its figure and its reduced model)."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

import hsuav_torch as H
from hsuav_torch.analysis import linearize
from hsuav_torch.analyze import AnalyzeConfig, analyze

ROOT = Path(__file__).resolve().parents[1]
NEUTRAL = ("x_north", "x_east", "chi")
NINE = ["h", "V", "gamma", "alpha", "beta", "mu", "p", "q", "r"]


@pytest.fixture(scope="module")
def lin():
    """The nominal light vehicle linearised at the tables' condition (Mach 15, 33,528 m, level)."""
    return linearize(H.WingedCone(), mach=15.0, altitude=33_528.0)


def _table_eigenvalues() -> list[complex]:
    """The eigenvalue column of docs/analysis.md's table of the nominal vehicle's modes (a pair as two roots)."""
    text = (ROOT / "docs" / "analysis.md").read_text(encoding="utf-8")
    table = text.split("### Modes of the nominal vehicle", 1)[1].strip().split("\n\n", 1)[0]
    out = []
    for line in table.splitlines()[2:]:
        cell = line.split("|")[2].strip()
        pair = re.fullmatch(r"(\S+) ± (\S+)j", cell)
        if pair:
            re_, im = float(pair.group(1)), float(pair.group(2))
            out += [complex(re_, im), complex(re_, -im)]
        else:
            out.append(complex(float(cell)))
    return out


def test_reduced_export_gives_finite_answers_and_the_tables_poles(lin) -> None:
    control = pytest.importorskip("control")
    full = lin.to_control(0)
    square = control.ss(full.A, full.B, full.C[6:10], full.D[6:10])  # alpha, beta, mu, p: as many outputs as inputs
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # python-control may warn about the singular A
        assert not np.all(np.isfinite(control.dcgain(square)))  # the three neutral states: A is singular
    sys9 = lin.to_control(0, reduced=True)
    assert sys9.nstates == 9 and sys9.state_labels == NINE and sys9.input_labels == list(lin.input_names)
    assert sys9.output_labels == NINE  # the default outputs are the states; the neutral ones go with them
    # independently: the rows and columns of the neutral states struck out of A by index
    keep = [i for i, s in enumerate(lin.state_names) if s not in NEUTRAL]
    a, b = lin.A[0].numpy()[np.ix_(keep, keep)], lin.B[0].numpy()[keep]
    gain = control.dcgain(sys9)
    assert gain.shape == (9, 4) and np.all(np.isfinite(gain))
    assert np.allclose(gain, -np.linalg.solve(a, b), rtol=1e-9, atol=0.0)  # C = I, D = 0: -A^-1 B
    poles = np.asarray(sys9.poles())
    for lam in np.linalg.eigvals(a):
        assert np.min(np.abs(poles - lam)) <= 1e-9 * abs(lam)
    table = _table_eigenvalues()
    assert len(table) == 9
    for lam in table:  # printed to 4 significant digits
        assert np.min(np.abs(poles - lam)) <= 1e-3 * abs(lam), lam
    wn, zeta, p = control.damp(sys9, doprint=False)
    assert np.all(np.isfinite(wn)) and np.all(np.isfinite(zeta)) and len(p) == 9
    response = control.frequency_response(sys9, np.logspace(-4, 2, 13))
    assert np.all(np.isfinite(response.magnitude)) and np.all(np.isfinite(response.phase))


def test_analyze_without_sweep_or_uncertainty_writes_its_figure_and_reduced_model(tmp_path: Path) -> None:
    cfg = AnalyzeConfig()
    cfg.sweep.variable, cfg.control = "none", "off"
    analyze(cfg, tmp_path)
    png = tmp_path / "figures" / "root_locus.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert not (tmp_path / "figures" / "real_parts.png").exists()  # no swept variable: no x axis
    npz = np.load(tmp_path / "linear_model_reduced.npz")
    assert list(npz["state_names"]) == NINE and npz["A"].shape == (1, 9, 9)
    full = np.load(tmp_path / "linear_model.npz")
    keep = [i for i, s in enumerate(full["state_names"]) if s not in NEUTRAL]
    assert np.array_equal(npz["A"][0], full["A"][0][np.ix_(keep, keep)])
