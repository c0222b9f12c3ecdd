"""The package as users install it: a wheel in a fresh virtual environment runs the app from any directory."""

from __future__ import annotations

import json
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_in_a_fresh_venv_runs_from_any_directory(tmp_path: Path) -> None:
    """Build the wheel, install it alone into a new venv (its dependencies are taken from this environment through a
    .pth file, so that nothing is downloaded), and run ``hsuav-run`` from an empty directory: the configs must come
    from the installed package, not from a checkout."""
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", str(ROOT),
                    "-w", str(dist)], check=True, capture_output=True, text=True, timeout=600)
    [wheel] = dist.glob("hsuav_torch-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)], check=True,
                   capture_output=True, text=True, timeout=300)
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    (site / "dependencies_of_the_test.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = subprocess.run([str(py), "-c", "import hsuav_torch; print(hsuav_torch.__file__)"], cwd=work, check=True,
                           capture_output=True, text=True).stdout.strip()
    assert Path(where).is_relative_to(venv), where  # the installed copy, not the checkout
    proc = subprocess.run([str(venv / "bin" / "hsuav-run"), "sim.duration=0.1", "logger.figures=false",
                           "hydra.run.dir=out"], cwd=work, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = json.loads((work / "out" / "metrics.json").read_text())
    assert m["partial"] is False and m["t_end_s"] == pytest.approx(0.1)
    assert list((work / "out" / "tensorboard").glob("events.out.tfevents.*"))
