"""The NumPy per-environment baseline of benchmarks/ flies the same trajectory as the package (float64)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from hsuav_torch.experiment.config import ExperimentConfig
from hsuav_torch.experiment.plan import resolve
from hsuav_torch.experiment.simulation import build, simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from numpy_baseline import ClosedLoop  # noqa: E402


def test_numpy_baseline_matches_the_package_to_1e_9() -> None:
    cfg = ExperimentConfig()
    cfg.sim.duration, cfg.sim.log_dt, cfg.seed = 2.5, 0.002, 3  # the alpha step comes at 2 s
    cfg.uncertainty.ranges = {"aero": 0.2, "mass": 0.1, "inertia": 0.1}
    vehicle, _, ctrl, scenario, tr = build(resolve(cfg))
    k = {n: float(v[0]) for n, v in vehicle.multipliers.items()}
    ref = simulate(cfg)
    base = ClosedLoop(k, tr.x[0].numpy(), tr.u[0].numpy(), ctrl.approx["loop2"].V[0].numpy(),
                      ctrl.approx["loop3"].V[0].numpy())
    states = [base.s[:12].copy()]
    for i in range(1250):
        c = scenario.commands(i * 0.002, tr)
        states.append(base.step([c["alpha_c"], c["beta_c"], c["mu_c"]])[:12].copy())
    ours = ref.signal("x")[:, 0].numpy()
    theirs = np.array(states)
    assert ours.shape == theirs.shape
    scale = np.maximum(np.abs(ours).max(axis=0), 1e-3)
    err = np.abs(ours - theirs) / scale
    assert err.max() < 1e-9, (err.max(axis=0), ours[-1], theirs[-1])
    assert np.abs(theirs[:, 6] - theirs[0, 6]).max() > 1e-4  # the commands moved the vehicle
