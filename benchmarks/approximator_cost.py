"""Cost of each approximator per controller period: measured time, eager and compiled, and adapted numbers per
environment.

    python benchmarks/approximator_cost.py [--kinds rbf deep ...] [--batches 1 4096] [--paths eager compiled]
                                           [--min-time S] [--out FILE]

One period is one ``ControllerPeriod`` as ``simulate`` runs it without trajectory logging (plant RK4, actuators,
the three-step controller with the approximator in every step, ``approximator=<kind>``, and its adaptive laws,
streaming metrics, envelope check), timed as ``closed_loop_throughput.py`` times it (``measure_package``: the
mean over at least 20 periods and ``--min-time`` seconds, after a warm-up that holds the compile), as wall time
and as the process's CPU time (``time.process_time``, summed over its threads: on a machine shared with other
work, what the period itself costs; the table shows it). Each row also gives the approximator's own share on the
eager path, in CPU time: its ``output``, ``robust`` and ``law`` for steps 2 and 3 at the period's batch, and the
numbers each environment adapts (``state_elements`` summed over steps 2 and 3: weights
and, for concurrent learning, its carried state). Each (kind, path) runs in a fresh process, so that one compile
does not slow the next. Writes JSON with the machine and the commit, and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def measure(kind: str, batch: int, path: str, min_time: float) -> dict:
    """One row: the period's time (ms) for ``approximator=kind`` at ``batch`` environments on ``path``."""
    import time

    import torch
    from hydra import compose, initialize_config_dir

    from closed_loop_throughput import _sync
    from hsuav_torch._lowering import PrecompiledStep
    from hsuav_torch.experiment.app import CONF_DIR
    from hsuav_torch.experiment.plan import resolve
    from hsuav_torch.experiment.simulation import as_experiment_config, build, controller_period, intra_op_threads

    torch._dynamo.config.cache_size_limit = 128
    overrides = [f"approximator={kind}", f"sim.batch_size={batch}", "sim.log_dt=0", "logger=none",
                 f"sim.compile={str(path == 'compiled').lower()}", "uncertainty=moderate"]
    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        cfg = as_experiment_config(compose("config", overrides=overrides))
    plan = resolve(cfg)
    _, plant, ctrl, _, tr = build(plan)
    period, carry, table = controller_period(plan, plant, ctrl, tr, 1, outputs="state")
    compiled = path == "compiled"
    run = PrecompiledStep(period, batch) if compiled else period
    row = period.inputs(carry, 0.0, table[0])
    elements = sum(type(a).state_elements(len(plan.loops[loop].inputs), a.n_out, **_size_keys(a))
                   for loop, a in ctrl.approx.items() if loop != "loop1")
    with intra_op_threads(batch), torch.no_grad() if compiled else torch.inference_mode():

        def loop(n: int) -> None:
            nonlocal carry
            for _ in range(n):
                carry, out = run(carry, row)
                bool(out["alarm"])  # simulate's per-period host check

        t0 = time.perf_counter()
        loop(3)  # warm-up (and compilation)
        warm = time.perf_counter() - t0
        t0 = time.perf_counter()
        loop(3)
        steps = max(20, int(min_time / max((time.perf_counter() - t0) / 3, 1e-9)) + 1)
        t0, c0 = time.perf_counter(), time.process_time()
        loop(steps)
        _sync(cfg.sim.device)
        per_period, cpu_per_period = (time.perf_counter() - t0) / steps, (time.process_time() - c0) / steps
        share = None
        if not compiled:
            dt, g = cfg.controller.dt, torch.Generator().manual_seed(0)
            # Inputs inside the scaled box and errors of the flight's size: the cost does not depend on the values.
            args = {name: (2.0 * torch.rand(batch, len(plan.loops[name].inputs), generator=g, dtype=torch.float64)
                           - 1.0, torch.full((batch, 3), 1e-3, dtype=torch.float64)) for name in ("loop2", "loop3")}

            def approx() -> None:
                for name, (X, z) in args.items():
                    a, w = ctrl.approx[name], carry.controller.weights[name]
                    a.output(w, X), a.robust(w, X, z), a.law(w, X, z, dt)

            approx()
            c0 = time.process_time()
            n = max(10, steps // 2)
            for _ in range(n):
                approx()
            share = (time.process_time() - c0) / n
    return {"kind": kind, "batch": batch, "path": path, "period_ms": per_period * 1e3,
            "period_cpu_ms": cpu_per_period * 1e3, "threads": torch.get_num_threads(), "periods": steps,
            "warmup_s": warm, "approximator_ms": None if share is None else share * 1e3,
            "adapted_per_env": elements, "compile": dict(run.info) if compiled else None}


def _size_keys(a) -> dict:
    """The size keywords ``state_elements`` reads, from a built approximator."""
    keys = {}
    if hasattr(a, "centres"):
        keys["centres_per_dim"] = round(a.centres.shape[0] ** (1.0 / a.n_in))
    for name in ("hidden", "degree", "stack_size"):
        if hasattr(a, name):
            keys[name] = getattr(a, name)
    if "hidden" not in keys and hasattr(a, "W") and type(a).__name__ == "MLP":
        keys["hidden"] = a.W.shape[1]
    return keys


def main() -> None:
    from hsuav_torch.approximators import APPROXIMATORS

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--kinds", nargs="*", default=sorted(APPROXIMATORS))
    p.add_argument("--batches", type=int, nargs="*", default=[1, 4096])
    p.add_argument("--paths", nargs="*", default=["eager", "compiled"], choices=["eager", "compiled"])
    p.add_argument("--min-time", type=float, default=2.0)
    p.add_argument("--out", type=Path, default=HERE / "results" / "approximator_cost.json")
    p.add_argument("--one", nargs=3, metavar=("KIND", "BATCH", "PATH"), help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.one:  # the child process: one row as JSON on the last line
        print(json.dumps(measure(a.one[0], int(a.one[1]), a.one[2], a.min_time)))
        return
    from closed_loop_throughput import machine

    rows = json.loads(a.out.read_text())["rows"] if a.out.exists() else []
    for kind in a.kinds:
        for path in a.paths:
            for batch in a.batches:
                done = subprocess.run([sys.executable, __file__, "--one", kind, str(batch), path, "--min-time",
                                       str(a.min_time)], capture_output=True, text=True, cwd=ROOT)
                if done.returncode:
                    row = {"kind": kind, "batch": batch, "path": path, "error": done.stderr[-800:]}
                else:
                    row = json.loads(done.stdout.strip().splitlines()[-1])
                rows = [r for r in rows if (r["kind"], r["batch"], r["path"]) != (kind, batch, path)] + [row]
                print(json.dumps(row), flush=True)
                commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                        cwd=ROOT).stdout.strip()
                a.out.parent.mkdir(parents=True, exist_ok=True)
                info = {**machine(), "load_average_1min": os.getloadavg()[0]}  # other work on the machine
                a.out.write_text(json.dumps({"machine": info, "commit": commit, "rows": rows}, indent=1))
    print(table(rows))


def table(rows: list[dict]) -> str:
    """Markdown: one line per kind, the period's CPU time (ms) per path and batch, the approximator's eager share,
    and the adapted numbers per environment."""
    kinds = sorted({r["kind"] for r in rows})
    cols = sorted({(r["path"], r["batch"]) for r in rows}, key=lambda c: (c[0] != "eager", c[1]))
    get = {(r["kind"], r["path"], r["batch"]): r for r in rows}
    head = ("| approximator | adapted / env (steps 2+3) | " + " | ".join(f"{p} B={b} (CPU ms)" for p, b in cols)
            + " | approximator share, eager B=1 / B=4096 (CPU ms) |")
    out = [head, "|" + "---|" * (3 + len(cols))]
    for k in kinds:
        cells, n = [], "-"
        for p, b in cols:
            r = get.get((k, p, b))
            cells.append("-" if r is None or "error" in r else f"{r['period_cpu_ms']:.3g}")
            if r is not None and "adapted_per_env" in r:
                n = str(r["adapted_per_env"])
        share = " / ".join(f"{get[(k, 'eager', b)]['approximator_ms']:.3g}" if (k, "eager", b) in get
                           and "error" not in get[(k, "eager", b)] else "-" for b in (1, 4096))
        out.append(f"| {k} | {n} | " + " | ".join(cells) + f" | {share} |")
    return "\n".join(out)


if __name__ == "__main__":
    main()
