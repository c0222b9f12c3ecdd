"""The modes report: ``analyze()`` and the Hydra CLI ``python -m hsuav_torch.analyze`` (files, numbers, errors)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import hsuav_torch as H
from hsuav_torch.analysis import MissingDependencyError, linearize, modes
from hsuav_torch.analyze import AnalyzeConfig, analyze

ROOT = Path(__file__).resolve().parents[1]


def _config(**kw) -> AnalyzeConfig:
    cfg = AnalyzeConfig()
    cfg.uncertainty.ranges = {"aero": 0.2, "mass": 0.1, "inertia": 0.1}
    cfg.samples, cfg.sweep.values = 3, [12.0, 15.0]
    for k, v in kw.items():
        obj = cfg
        *path, last = k.split(".")
        for p in path:
            obj = getattr(obj, p)
        setattr(obj, last, v)
    return cfg


def test_report_files_and_numbers(tmp_path: Path) -> None:
    """modes.md, modes.json, the .npz models and the figures; the numbers equal the Python API's."""
    summary = analyze(_config(), tmp_path)
    for name in ("modes.md", "modes.json", "linear_model.npz", "linear_models_samples.npz",
                 "figures/root_locus.png", "figures/real_parts.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    m = json.loads((tmp_path / "modes.json").read_text())
    ref = modes(linearize(H.WingedCone(), outputs=["mach", "qbar", "n_z", "n_y"]))
    sp = m["nominal"]["modes"]["short_period"]["roots"]
    assert sp[0]["re"][0] == pytest.approx(float(ref.eigenvalues["short_period"][0, 0].real), rel=1e-12)
    assert len(m["samples_modes"]["modes"]["spiral"]["roots"][0]["re"]) == 3
    assert [p["value"] for p in m["sweep"]["points"]] == [12.0, 15.0]
    npz = np.load(tmp_path / "linear_models_samples.npz")
    assert npz["A"].shape == (3, 12, 12) and list(npz["output_names"]) == ["mach", "qbar", "n_z", "n_y"]
    md = (tmp_path / "modes.md").read_text()
    assert md.strip() == summary["markdown"].strip()
    for heading in ("## Nominal vehicle", "## Literal approximations", "## Spread over 3 uncertainty samples",
                    "## Sweep over mach"):
        assert heading in md
    if m["control_roundtrip"] is not None:  # python-control installed: its poles equal the eigenvalues
        assert m["control_roundtrip"]["max_pole_error"] < 1e-12


def test_errors_name_the_key_or_what_to_do(monkeypatch) -> None:
    with pytest.raises(H.ConfigError, match="condition.mach"):
        analyze(_config(**{"condition.mach": 3.0}))
    with pytest.raises(H.ConfigError, match=r"sweep.values\[1\]"):
        analyze(_config(**{"sweep.values": [12.0, 40.0]}))
    with pytest.raises(H.ConfigError, match="outputs"):
        analyze(_config(outputs=["alpha", "nz"]))
    with pytest.raises(H.TrimError, match="Choose a condition"):
        analyze(_config(**{"condition.mach": 6.0, "samples": 1}))
    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(MissingDependencyError, match=r"pip install -e \.\[analysis\]"):
        analyze(_config(control="require", samples=1, **{"sweep.variable": "none"}))
    # auto: the report goes on without python-control
    out = analyze(_config(samples=1, **{"sweep.variable": "none"}))
    assert out["control_roundtrip"] is None


def test_command_line(tmp_path: Path) -> None:
    """The CLI writes and prints the report; a bad value exits 1 with one line naming the key."""
    env_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "hsuav_torch.analyze", f"hydra.run.dir={env_dir}", "uncertainty=moderate",
           "samples=2", "sweep.values=[15]", "figures=false"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "| short period (a, real) | 4.487 |" in out.stdout
    assert (env_dir / "modes.md").read_text().strip() in out.stdout
    bad = subprocess.run([sys.executable, "-m", "hsuav_torch.analyze", f"hydra.run.dir={tmp_path / 'bad'}",
                          "condition.mach=3"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert bad.returncode == 1
    assert "ConfigError: invalid config value condition.mach=3.0" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_trim_report_ranges_bracket_the_surface_limit(tmp_path: Path) -> None:
    """report=trim: each trimmable range's ends are where the moment-trim elevon crosses the limit (checked with
    pitch_trim_elevon at the end and one grid step beyond), the light vehicle's upper end lies between the
    table's 2.5 and 3 deg (delta_e -19.4 and -22.7 deg), and the samples' level trims are real trims."""
    import torch

    from hsuav_torch.vehicle.trim import pitch_trim_elevon, trim

    summary = analyze(_config(report="trim"), tmp_path)
    assert (tmp_path / "trim.md").read_text().strip() == summary["markdown"].strip()
    light = summary["presets"]["light"]
    assert 2.5 < light["alpha_high_deg"] < 3.0 and light["contiguous"]
    assert summary["presets"]["light_cg_at_mrc"]["alpha_high_deg"] == pytest.approx(12.0)
    for name, r in summary["presets"].items():
        if r["alpha_high_deg"] >= 12.0:
            continue
        edge = torch.tensor([r["alpha_high_deg"], r["alpha_high_deg"] + 0.01], dtype=torch.float64).deg2rad()
        de = pitch_trim_elevon(H.WingedCone(name), edge)[0].rad2deg().abs()
        assert float(de[0]) <= 20.0 < float(de[1]), name
    s = summary["samples"]
    assert s["n"] == 3 and s["level_converged"] == 3
    plant = H.WingedCone("light", 3, H.UncertaintySpec({"aero": 0.2, "mass": 0.1, "inertia": 0.1}), 0)
    assert s["level_alpha_deg"] == pytest.approx(trim(plant).alpha.rad2deg().tolist(), abs=1e-9)
    assert all(lo < a < hi for lo, a, hi in zip(s["alpha_low_deg"], s["level_alpha_deg"], s["alpha_high_deg"]))
