"""The eager period against its dispatch floor and the NumPy loop: why eager cannot reach the NumPy loop at B = 1.

    python benchmarks/eager_floor.py [--batches 1 32] [--dtype float64] [--periods 300] [--out FILE]

An eager controller period is a sequence of tensor operations on the named state's [B] columns (one operation per
term of the equations). Measured in one run, so that the ratios hold on a noisy machine:

* the NumPy per-environment loop (``numpy_baseline.py``), at the start and at the end (ratios use the mean);
* per batch size, the aten operations of one eager period (counted by a dispatch mode), the period's time as
  ``simulate`` runs it (inference mode, one intra-op thread below ``SMALL_BATCH``), and the cheapest operation's time
  (a chain of out-of-place ``mul`` on [B] tensors, the same mode and thread count);
* the floor, operations x cheapest operation: what the period would cost if each of its operations cost no more than
  the cheapest, against the NumPy loop's step and against issue 12's targets (eager >= the NumPy loop at B = 1, >= 10x
  at B = 32), with the operation time the period would need to meet them.

Prints a table and writes JSON.
"""

from __future__ import annotations

import argparse
import collections
import json
import statistics
import sys
import time
from pathlib import Path

import torch
from torch.utils._python_dispatch import TorchDispatchMode

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from closed_loop_throughput import _cfg, machine, measure_numpy  # noqa: E402

TARGET_X_NUMPY = {1: 1.0, 32: 10.0}  # issue 12: eager >= the NumPy loop at B = 1 and >= 10x it at B = 32


class _CountOps(TorchDispatchMode):
    """Counts the aten operations dispatched while active, by name."""

    def __init__(self) -> None:
        super().__init__()
        self.counts: collections.Counter = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.counts[str(func.overloadpacket)] += 1
        return func(*args, **(kwargs or {}))


def _median_time(fn, repeats: int, number: int) -> float:
    """Median over ``repeats`` of the mean time (s) of ``number`` calls of ``fn``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def measure_batch(batch: int, dtype: str, periods: int) -> dict:
    """Operations per eager period, its time (s), and the cheapest operation's time (s), at one batch size."""
    from hsuav_torch.experiment.plan import resolve
    from hsuav_torch.experiment.simulation import as_experiment_config, build, controller_period, intra_op_threads

    cfg = as_experiment_config(_cfg(batch, dtype, "cpu"))
    cfg.sim.compile = False
    plan = resolve(cfg)
    _, plant, ctrl, scenario, tr = build(plan)
    period, carry, table = controller_period(plan, plant, ctrl, tr, 1, outputs="state")  # no logging
    row = period.inputs(carry, 0.0, table[0])  # no faults: the inputs of every period
    state = {"carry": carry}

    def one() -> None:
        state["carry"], out = period(state["carry"], row)
        bool(out["alarm"])  # simulate's per-period host check

    with intra_op_threads(batch), torch.inference_mode():
        for _ in range(5):
            one()
        counter = _CountOps()
        with counter:
            one()
        period_s = _median_time(one, 5, max(1, periods // 5))
        w = torch.full((batch,), 1.0000001, dtype=getattr(torch, dtype))
        y = torch.ones(batch, dtype=w.dtype)
        chain = 1000

        def muls() -> None:
            z = y
            for _ in range(chain):
                z = z * w

        op_s = _median_time(muls, 7, 3) / chain
    ops = sum(counter.counts.values())
    return {"batch": batch, "dtype": dtype, "ops": ops, "top_ops": dict(counter.counts.most_common(8)),
            "period_s": period_s, "cheapest_op_s": op_s, "floor_s": ops * op_s}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", type=int, nargs="*", default=[1, 32])
    p.add_argument("--dtype", default="float64", choices=["float32", "float64"])
    p.add_argument("--periods", type=int, default=300, help="eager periods timed per batch size (default 300)")
    p.add_argument("--numpy-steps", type=int, default=1000)
    p.add_argument("--out", type=Path, default=HERE / "results" / "eager_floor.json")
    a = p.parse_args()
    npy = [measure_numpy(a.numpy_steps)["closed_loop_steps_per_s"]]
    rows = [measure_batch(b, a.dtype, a.periods) for b in a.batches]
    npy.append(measure_numpy(a.numpy_steps)["closed_loop_steps_per_s"])
    numpy_rate = sum(npy) / 2
    numpy_step_s = 1.0 / numpy_rate
    print(f"NumPy loop: {numpy_rate:,.0f} steps/s (start {npy[0]:,.0f}, end {npy[1]:,.0f}), "
          f"{numpy_step_s * 1e3:.3f} ms per step")
    print("| B | aten ops per period | eager period [ms] | x NumPy | cheapest op [us] | floor [ms] | floor, x NumPy "
          "| target x NumPy | op time it needs [us] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        b = r["batch"]
        r["x_numpy"] = b * numpy_step_s / r["period_s"]
        r["floor_x_numpy"] = b * numpy_step_s / r["floor_s"]
        target = TARGET_X_NUMPY.get(b)
        r["target_x_numpy"] = target
        r["op_s_needed"] = b * numpy_step_s / target / r["ops"] if target else None
        needed = f"{r['op_s_needed'] * 1e6:.2f}" if target else "-"
        print(f"| {b} | {r['ops']:,} | {r['period_s'] * 1e3:.2f} | {r['x_numpy']:.2f} | {r['cheapest_op_s'] * 1e6:.2f} "
              f"| {r['floor_s'] * 1e3:.2f} | {r['floor_x_numpy']:.2f} | {target if target else '-'} | {needed} |")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"machine": machine(), "numpy_steps_per_s": npy, "rows": rows}, indent=2))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
