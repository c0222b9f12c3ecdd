"""A small batch runs on one intra-op thread (BLAS would thread its matrix products), a large one on all of them."""

from __future__ import annotations

import torch

import hsuav_torch as H
from hsuav_torch._lowering import SMALL_BATCH
from hsuav_torch.experiment.simulation import intra_op_threads


def test_a_small_batch_runs_on_one_thread_and_restores_the_count() -> None:
    before = torch.get_num_threads()
    torch.set_num_threads(2)  # the tests' workers run on one thread (conftest): what a user's process has
    try:
        seen = []
        cfg = H.ExperimentConfig()
        cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt, cfg.sim.compile = 0.02, 3, 0.01, "false"
        H.simulate(cfg, on_sample=lambda t, s: seen.append(torch.get_num_threads()))
        assert seen and set(seen) == {1} and torch.get_num_threads() == 2
        with intra_op_threads(SMALL_BATCH):
            assert torch.get_num_threads() == 2
        with intra_op_threads(SMALL_BATCH - 1):
            assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
