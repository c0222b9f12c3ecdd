"""Shared fixtures: the test vectors of docs/sources/test_vectors.md, a trimmed default vehicle, the examples on the path."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest
import torch

import hsuav_torch as H

# docs/sources/test_vectors.md (computed independently, float64, fits exactly as printed).
TV_X = [3.352800000e04, 0.0, 0.0, 4.584457284e03, 1.745329252e-02, 5.235987756e-01, 3.490658504e-02,
        1.745329252e-02, 1.745329252e-01, 1.000000000e-01, 5.000000000e-02, -5.000000000e-02]
TV_U = [-0.1308996939, 0.0436332313, 0.0523598776, 0.3]


@pytest.fixture
def tv_state() -> tuple[torch.Tensor, torch.Tensor]:
    return (torch.tensor([TV_X], dtype=torch.float64), torch.tensor([TV_U], dtype=torch.float64))


@pytest.fixture(scope="session")
def trim_default() -> H.TrimResult:
    return H.trim(H.WingedCone())


ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"  # approximators/, scenarios/, uncertainty/: code of a user's own, outside the package


@pytest.fixture
def on_path(monkeypatch) -> None:
    """The example directories on sys.path, as PYTHONPATH puts them for a user."""
    for sub in ("approximators", "scenarios", "uncertainty"):
        monkeypatch.syspath_prepend(str(EXAMPLES / sub))


def examples_env() -> dict[str, str]:
    """The environment of a subprocess with the example directories on PYTHONPATH."""
    dirs = [str(EXAMPLES / sub) for sub in ("approximators", "scenarios", "uncertainty")]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, (*dirs, os.environ.get("PYTHONPATH"))))}


def deg(v: float) -> float:
    return math.radians(v)


torch.set_num_threads(1)  # the tests run small batches, where one thread per worker is fastest


@pytest.fixture(autouse=True)
def no_compile_on_measured_cost(monkeypatch) -> None:
    """In a test, ``sim.compile=auto`` compiles only a period it finds on disk, never on the eager periods' measured
    cost: with both cores busy (two xdist workers) they measure 2-5x slower than alone, and a 3-s run would decide
    that a compile (a minute or more, then) pays, its test's duration depending on its neighbours. The tests of the
    fast path set ``sim.compile=true``; the decision itself is tested with a stand-in step
    (``test_auto_compiles_when_the_period_is_on_disk_or_the_eager_run_is_long``)."""
    from hsuav_torch import _lowering

    for size in _lowering.COLD_COMPILE_S:
        monkeypatch.setitem(_lowering.COLD_COMPILE_S, size, math.inf)


@pytest.fixture(scope="session")
def shared_cache(tmp_path_factory, worker_id):
    """compute(key, fn): fn() once per test session, shared by every xdist worker through a locked file."""
    from filelock import FileLock

    root = tmp_path_factory.getbasetemp() if worker_id == "master" else tmp_path_factory.getbasetemp().parent

    def compute(key: str, fn):
        path = root / f"cache_{key}.pt"
        with FileLock(str(path) + ".lock"):
            if path.exists():
                return torch.load(path, weights_only=False)
            value = fn()
            torch.save(value, path)
            return value

    return compute
