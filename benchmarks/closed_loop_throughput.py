"""Closed-loop throughput: env-steps per second against batch size, dtype and device, with baselines.

    python benchmarks/closed_loop_throughput.py [--batches 1 16 256 4096 16384] [--compile] [--min-time S] [--out FILE]

One env-step = one 2 ms controller period (plant RK4 + actuators + three-loop controller with MLP
approximators + adaptation + streaming metrics + envelope check: a ``ControllerPeriod``, as
``simulate`` runs it without trajectory logging) for one environment. Measured in one run so that
ratios hold on a noisy machine: (a) the NumPy per-environment loop of ``numpy_baseline.py`` run
sequentially, at the start and at the end of the run (ratios use the mean), (b) the package's eager
path and, with ``--compile``, its fast path (the whole period as one compiled graph,
``hsuav_torch._lowering``). Also: the cost split on the eager path (plant, controller, adaptation,
logging) and the peak resident memory per environment without trajectory logging, each batch size in
a fresh process. Prints a table and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
# One process compiles the step for every batch size and dtype: keep dynamo from falling back to eager
# after its default 8 recompilations of the same code.
torch._dynamo.config.cache_size_limit = 128
torch._dynamo.config.accumulated_cache_size_limit = 1024


def _cfg(batch: int, dtype: str, device: str):
    from hsuav_torch.experiment.config import ExperimentConfig

    cfg = ExperimentConfig()
    cfg.sim.batch_size, cfg.sim.dtype, cfg.sim.device, cfg.sim.log_dt = batch, dtype, device, 0.0
    cfg.uncertainty.ranges = {"aero": 0.2, "mass": 0.1, "inertia": 0.1}
    return cfg


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def measure_package(batch: int, dtype: str, device: str, steps: int, compiled: bool = False,
                    min_time: float = 0.0) -> dict:
    """Env-steps/s of the closed loop as :func:`hsuav_torch.simulate` runs it, and its cost split, at one batch size.

    One step is one :class:`~hsuav_torch.sim.closed_loop.ControllerPeriod` (controller, adaptation, metrics,
    plant RK4, envelope check) plus the host check for new divergences that ``simulate`` makes every period.
    The rate is the mean over at least ``steps`` periods and at least ``min_time`` seconds (s).
    The split times the plant step, the controller and the adaptive laws on their own, in eager mode.
    """
    from hsuav_torch._lowering import PrecompiledStep
    from hsuav_torch.experiment.plan import resolve
    from hsuav_torch.experiment.simulation import as_experiment_config, build, controller_period, intra_op_threads
    from hsuav_torch.sim.result import SignalRecorder

    cfg = _cfg(batch, dtype, device)
    cfg.sim.compile = compiled
    cfg = as_experiment_config(cfg)
    plan = resolve(cfg)
    vehicle, plant, ctrl, scenario, tr = build(plan)
    dt_ = {"float32": torch.float32, "float64": torch.float64}[dtype]
    period, carry, table = controller_period(plan, plant, ctrl, tr, 1, outputs="state")  # no logging
    run = PrecompiledStep(period, batch) if compiled else period
    row = period.inputs(carry, 0.0, table[0])  # no faults: the inputs of every period
    with intra_op_threads(batch), torch.no_grad() if compiled else torch.inference_mode():  # as simulate runs

        def loop(n: int) -> None:
            nonlocal carry
            for _ in range(n):
                carry, out = run(carry, row)
                bool(out["alarm"])  # simulate's per-period host check

        t0 = time.perf_counter()
        loop(3)  # warm-up (and compilation)
        _sync(device)
        warm = time.perf_counter() - t0
        t0 = time.perf_counter()
        loop(3)
        _sync(device)
        steps = max(steps, math.ceil(min_time / max((time.perf_counter() - t0) / 3, 1e-9)))
        t0 = time.perf_counter()
        loop(steps)
        _sync(device)
        total = time.perf_counter() - t0

        def timed(fn, n=max(3, steps // 2)):
            fn()
            _sync(device)
            t = time.perf_counter()
            for _ in range(n):
                fn()
            _sync(device)
            return (time.perf_counter() - t) / n

        split = {}
        if not compiled:
            c = period.control(carry, row)
            x, u, cmd = c["x"], c["u_meas"], c["cmd"]
            split["plant"] = timed(lambda: plant.step(carry.s, c["u_cmd"], cfg.sim.dt, warn=False, faults=row.faults))
            split["controller"] = timed(lambda: ctrl.step(carry.controller, x, u, cmd))
            X = torch.zeros(batch, 3, dtype=dt_, device=device)
            z = torch.full((batch, 3), 1e-3, dtype=dt_, device=device)
            split["adaptation (in controller)"] = timed(
                lambda: [ctrl.approx[k].law(carry.controller.weights[k], X, z, cfg.controller.dt)
                         for k in ("loop2", "loop3")])
            rec = SignalRecorder(4 * steps + 16)
            split["logging one sample"] = timed(lambda: rec.record(0.0, (period.sample(c), period.layout)))
    per_step = total / steps
    return {"batch": batch, "dtype": dtype, "device": device, "path": "compiled" if compiled else "eager",
            "steps": steps, "env_steps_per_s": batch / per_step, "step_ms": per_step * 1e3,
            "warmup_s": warm, "compile": dict(run.info) if compiled else None,
            "split_ms": {k: v * 1e3 for k, v in split.items()}}


def measure_numpy(steps: int) -> dict:
    """Steps/s of the NumPy per-environment closed loop, and of its plant RK4 alone."""
    import numpy as np
    from numpy_baseline import ClosedLoop

    import hsuav_torch as H

    tr = H.trim(H.WingedCone())
    k = {n: 1.0 for n in H.WingedCone().multipliers}
    rng = np.random.default_rng(0)
    cl = ClosedLoop(k, tr.x[0].numpy(), tr.u[0].numpy(), rng.uniform(-0.5, 0.5, (4, 8)), rng.uniform(-0.5, 0.5, (4, 8)))
    x2c = [tr.alpha.item(), 0.0, 0.0]
    t0 = time.perf_counter()
    for _ in range(steps):
        cl.step(x2c)
    total = time.perf_counter() - t0
    s, uc = cl.s, np.append(tr.u[0].numpy()[:3], tr.u[0].numpy()[3])
    t0 = time.perf_counter()
    for _ in range(steps):
        k1 = cl.f(s, uc)
        k2 = cl.f(s + 0.001 * k1, uc)
        k3 = cl.f(s + 0.001 * k2, uc)
        cl.f(s + 0.002 * k3, uc)
    rk4 = time.perf_counter() - t0
    return {"closed_loop_steps_per_s": steps / total, "plant_rk4_steps_per_s": steps / rk4}


def peak_rss_per_env(batch: int, dtype: str, steps: int = 3) -> dict:
    """Peak RSS (VmHWM) of a fresh process running the closed loop without logging, minus its idle peak."""
    code = (f"import sys; sys.path.insert(0, {str(HERE)!r}); import closed_loop_throughput as b, torch;"
            "torch.set_num_threads(1);"
            "import re; hwm=lambda: int(re.search(r'VmHWM:\\s+(\\d+)', open('/proc/self/status').read()).group(1));"
            f"base=hwm(); b.measure_package({batch}, {dtype!r}, 'cpu', {steps}); print(base, hwm())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=3600)
    if out.returncode != 0:
        return {"batch": batch, "error": out.stderr[-500:]}
    base, peak = (int(v) for v in out.stdout.split()[-2:])
    return {"batch": batch, "dtype": dtype, "peak_rss_mb": peak / 1024, "idle_rss_mb": base / 1024,
            "per_env_kb": (peak - base) / batch}


def machine() -> dict:
    info = {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
            "torch": torch.__version__, "threads": torch.get_num_threads(),
            "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None}
    try:
        model = [ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")]
        info["cpu_model"] = model[0] if model else None
    except OSError:
        pass
    return info


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", type=int, nargs="*", default=[1, 16, 256, 4096, 16384])
    p.add_argument("--dtypes", nargs="*", default=["float32", "float64"])
    p.add_argument("--compile", action="store_true", help="also time the torch.compile path")
    p.add_argument("--compile-only", nargs="*", default=[], metavar="DTYPE:B",
                   help="with --compile, compile only these (e.g. float64:1 float64:4096); default: all")
    p.add_argument("--numpy-steps", type=int, default=300)
    p.add_argument("--min-time", type=float, default=2.0, help="seconds each timed row runs at least (default 2)")
    p.add_argument("--no-memory", action="store_true")
    p.add_argument("--out", type=Path, default=HERE / "results" / f"throughput_{platform.node()}.json")
    a = p.parse_args()
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    rows = []
    npy = measure_numpy(a.numpy_steps)
    print(f"numpy per-environment loop: {npy['closed_loop_steps_per_s']:.0f} closed-loop steps/s, "
          f"plant RK4 alone {npy['plant_rk4_steps_per_s']:.0f} steps/s")
    for device in devices:
        for dtype in a.dtypes:
            for b in a.batches:
                steps = max(3, min(200, 40_000 // max(b, 1) if device == "cpu" else 200))
                wanted = not a.compile_only or f"{dtype}:{b}" in a.compile_only
                for compiled in ([False, True] if a.compile and wanted else [False]):
                    r = measure_package(b, dtype, device, steps, compiled, a.min_time)
                    r["ratio_to_numpy"] = r["env_steps_per_s"] / npy["closed_loop_steps_per_s"]
                    rows.append(r)
                    detail = "; ".join(f"{k} {v:.3f} ms" for k, v in r["split_ms"].items()) or \
                        f"warm-up with compilation {r['warmup_s']:.0f} s"
                    print(f"{device:5s} {dtype:8s} B={b:6d} {r['path']:8s} {r['env_steps_per_s']:12.0f} env-steps/s "
                          f"({r['ratio_to_numpy']:8.1f}x numpy)  step {r['step_ms']:8.3f} ms  ({detail})", flush=True)
    memory = [] if a.no_memory else [peak_rss_per_env(b, "float32") for b in a.batches if b >= 256]
    # The NumPy loop again at the end: on a shared VM the speed drifts during a run; the ratios use the mean.
    npy_end = measure_numpy(a.numpy_steps)
    npy["closed_loop_steps_per_s_start_end"] = [npy["closed_loop_steps_per_s"], npy_end["closed_loop_steps_per_s"]]
    npy["closed_loop_steps_per_s"] = 0.5 * sum(npy["closed_loop_steps_per_s_start_end"])
    for r in rows:
        r["ratio_to_numpy"] = r["env_steps_per_s"] / npy["closed_loop_steps_per_s"]
    print(f"numpy per-environment loop at the end: {npy_end['closed_loop_steps_per_s']:.0f} steps/s; ratios against "
          f"the mean, {npy['closed_loop_steps_per_s']:.0f} steps/s: " + ", ".join(
              f"{r['dtype']} B={r['batch']} {r['path']} {r['ratio_to_numpy']:.0f}x" for r in rows))
    for m in memory:
        print(f"memory B={m['batch']}: peak RSS {m.get('peak_rss_mb', float('nan')):.0f} MB, "
              f"{m.get('per_env_kb', float('nan')):.2f} kB per environment above idle")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"machine": machine(), "numpy": npy, "package": rows, "memory": memory}, indent=2))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
