"""The notebooks execute from top to bottom (so they never rot), and the tutorial's comparisons show something.

Each notebook runs from its own folder (where Jupyter starts its kernel) and writes under ``OUT``, set in its cell
tagged ``parameters``; the test sets ``OUT`` to a temporary directory in a cell after that one (papermill's
convention), then reads what the notebook computed from a cell it appends at the end.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
# A difference of this size in deg is float64 round-off: runs of the nominal vehicle that end before the first command
# (the alpha step at 2 s) give alpha RMS errors of ~1e-14 deg for every approximator.
ROUND_OFF_DEG = 1e-10
# The manoeuvre scenario's first command, the alpha step at 2 s (conf/scenario/manoeuvre.yaml): a run that ends
# before it flies the trim only (under uncertainty, the start transient alone).
FIRST_STEP_S = 2.0
# What the test reads from the executed tutorial: {label: alpha RMS error in deg} of the sweep's groups, the grid's
# points and one's own approximator beside the sweep's (means over the vehicles), and the end of its in-process run.
PROBED = ("alpha_rms", "grid_alpha_rms", "own_alpha_rms", "float(result.time[-1])")


def _execute(path: Path, out: Path, probe: tuple[str, ...]) -> tuple[nbformat.NotebookNode, dict]:
    """Execute ``path`` with ``OUT = out``; (the executed notebook, {expression: value} of the ``probe``
    expressions, evaluated in the notebook after its last cell)."""
    nb = nbformat.read(path, as_version=4)
    tagged = [i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1, f"{path.name}: one cell tagged 'parameters' sets OUT (found {len(tagged)})"
    nb.cells.insert(tagged[0] + 1, nbformat.v4.new_code_cell(f"OUT = Path({str(out)!r})"))
    nb.cells.append(nbformat.v4.new_code_cell(f"print(json.dumps({{k: eval(k) for k in {list(probe)!r}}}))"))
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}).execute()
    errors = [f"{o.ename}: {o.evalue}" for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.output_type == "error"]
    assert not errors, errors
    return nb, json.loads(nb.cells[-1].outputs[0].text)


def _distinct(values: dict[str, float], what: str) -> None:
    """Every value above round-off and every two of them apart by more than round-off."""
    assert all(v > ROUND_OFF_DEG for v in values.values()), f"{what}: alpha RMS at round-off level: {values}"
    items = sorted(values.items(), key=lambda kv: kv[1])
    gaps = {f"{a} / {b}": vb - va for (a, va), (b, vb) in zip(items, items[1:])}
    assert all(g > ROUND_OFF_DEG for g in gaps.values()), f"{what}: identical to round-off: {values}"


def _images(nb: nbformat.NotebookNode) -> list[str]:
    return [o.data["image/png"] for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
            if o.output_type == "display_data" and "image/png" in o.get("data", {})]


def test_every_notebook_is_the_tutorial() -> None:
    """The test below executes notebooks/tutorial.ipynb; another notebook needs a test of its own."""
    assert [p.name for p in NOTEBOOKS] == ["tutorial.ipynb"]


@pytest.mark.slow
def test_tutorial_executes_and_its_comparisons_differ(tmp_path: Path) -> None:
    nb, probed = _execute(NOTEBOOKS[0], tmp_path, PROBED)
    # The sweep: compare's paired table says the MLP's alpha RMS differs from no approximator's beyond round-off.
    with open(tmp_path / "sweep" / "comparison_paired.csv", newline="") as f:
        (alpha,) = [r for r in csv.DictReader(f) if r["metric"] == "alpha_rms_deg"]
    assert alpha["group"] == "approximator=mlp" and alpha["baseline"] == "approximator=none"
    assert alpha["round_off"] == "0" and int(alpha["pairs"]) == 4
    assert abs(float(alpha["mean_diff"])) > ROUND_OFF_DEG
    _distinct(probed["alpha_rms"], "sweep")
    assert set(probed["alpha_rms"]) == {"approximator=none", "approximator=mlp"}
    _distinct(probed["grid_alpha_rms"], "grid")
    assert set(probed["grid_alpha_rms"]) == {"k2=8", "k2=14"}
    _distinct(probed["own_alpha_rms"], "own approximator")
    assert len(probed["own_alpha_rms"]) == 3
    # Every run flew past the manoeuvre's first command: the first run, the sweep's jobs, the grid, one's own.
    ends = {str(p.relative_to(tmp_path)): json.loads(p.read_text())["t_end_s"] for p in tmp_path.rglob("metrics.json")}
    ends["in-process run"] = probed["float(result.time[-1])"]
    assert len(ends) == 5 and all(t > FIRST_STEP_S for t in ends.values()), ends
    # The first run wrote TensorBoard events; its figures and the comparison's are shown inline.
    assert list((tmp_path / "run" / "tensorboard").glob("events.out.tfevents.*"))
    images = _images(nb)
    assert len(images) >= 3 and all(len(png) > 10_000 for png in images)
