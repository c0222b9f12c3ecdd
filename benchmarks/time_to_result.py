"""What a user waits for: the README's commands end to end, each in a fresh process, from cold caches on.

    python benchmarks/time_to_result.py [--duration S] [--sweeps] [--only NAME ...] [--out FILE]

Runs, one after the other, with a fresh compile cache (``HSUAV_COMPILE_CACHE`` and ``TORCHINDUCTOR_CACHE_DIR`` in a
temporary directory) and the NumPy per-environment loop measured before and after as the machine's yardstick:

1. ``python -m hsuav_torch.run`` (``make run``: the default scenario, B = 1, figures, TensorBoard, trajectory),
   cold: the run compiles its controller period (``sim.compile=auto``);
2. the same command again: the compiled period is loaded from disk;
3. a second sweep job: ``seed=7 controller.k2=12`` (other values, same structure), warm;
4. the default run eager (``sim.compile=false``), against which the compiled period's compile has to pay;
5. the default run without trajectory logging (``sim.log_dt=0``: another structure, compiled), for the cost of
   logging.

With ``--sweeps``, each with a cold cache of its own: the README's approximator comparison in the form of the
performance issue (4 approximators x 2 seeds x 32 environments x 20 s, moderate uncertainty, a Hydra multirun on
``local_parallel``), the README's 6-point gain grid (32 environments x 20 s in one batched run, figures and TensorBoard
per point), a second grid job with other gains (warm: the same structure), and the grid again without its logging
(``logger=none``, cold).

Prints wall times (the whole process; the simulation with its compile or load, from metrics.json; the time from the
process's start to its first compiled period, from the log line the run writes then) and writes JSON.
``--duration`` shortens every run of the first five (default: the scenario's 30 s); ``--only`` runs the named cases.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

GRID = ("uncertainty=moderate", "sim.batch_size=32", "sim.duration=20")
CASES = (
    ("make run, cold caches", ()),
    ("make run, again (compiled period loaded)", ()),
    ("second job: other seed and k2 (loaded)", ("seed=7", "controller.k2=12")),
    ("make run, eager (sim.compile=false)", ("sim.compile=false",)),
    ("make run, no trajectory logging (compiles)", ("sim.log_dt=0",)),
)
SWEEPS = (
    ("approximator comparison, 4 x 2 seeds x 32 envs x 20 s, cold", "cold",
     ("-m", "hydra/launcher=local_parallel", "approximator=none,rbf,rbf_full,mlp", "+grid.seed=[0,1]", *GRID,
      "logger=none")),
    ("6-point gain grid x 32 envs x 20 s, cold", "cold",
     (*GRID, "+grid.controller.k2=[8,11,14]", "+grid.approximator.loop3.gamma_w=[3,10]")),
    ("second grid job, other gains (loaded)", "warm",
     (*GRID, "+grid.controller.k2=[9,12,15]", "+grid.approximator.loop3.gamma_w=[4,12]")),
    ("6-point gain grid, metrics only (logger=none), cold", "cold",
     (*GRID, "+grid.controller.k2=[8,11,14]", "+grid.approximator.loop3.gamma_w=[3,10]", "logger=none")),
)
FIRST_PERIOD = re.compile(r"controller period (compiled|loaded|reused) in")


def run_case(overrides: tuple[str, ...], duration: float | None, env: dict, out_dir: Path) -> dict:
    """Wall time of one ``python -m hsuav_torch.run`` process (a run, or a multirun with ``-m``), when its first
    compiled period started (the log line, s from the start) and what its metrics.json files say of the compile."""
    sweep = "-m" in overrides
    where = f"hydra.sweep.dir={out_dir}" if sweep else f"hydra.run.dir={out_dir}"
    args = [sys.executable, "-m", "hsuav_torch.run", *overrides, where, "sim.progress=false"]
    if duration is not None:
        args.append(f"sim.duration={duration}")
    first: list[float] = []
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if not first and FIRST_PERIOD.search(line):
            first.append(time.perf_counter() - t0)
    proc.wait()
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise RuntimeError(f"{' '.join(args)} failed:\n{''.join(lines[-40:])}")
    jobs = [json.loads(p.read_text()) for p in sorted(out_dir.rglob("metrics.json"))]
    return {"overrides": list(overrides), "wall_s": wall, "first_compiled_period_s": first[0] if first else None,
            "simulate_s": [m["wall_time_s"] for m in jobs], "compile": [m["compile"] for m in jobs]}


def _how(compile_info: dict) -> str:
    """What a run's fast path did, from metrics.json's ``compile``: e.g. ``loaded 2.4 s``."""
    seconds = compile_info.get("seconds")
    return compile_info["how"] + ("" if seconds is None else f" {seconds:.1f} s")


def main() -> None:
    from closed_loop_throughput import measure_numpy

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=None, help="s of flight per run (default: the scenario's)")
    p.add_argument("--sweeps", action="store_true", help="also the approximator comparison and the gain grid")
    p.add_argument("--only", nargs="*", default=None, help="run only the cases whose name starts with one of these")
    p.add_argument("--out", type=Path, default=HERE / "results" / f"time_to_result_{platform.node()}.json")
    a = p.parse_args()
    cases = [(name, "shared", o, a.duration) for name, o in CASES]
    if a.sweeps:
        cases += [(name, cache, o, None) for name, cache, o in SWEEPS]
    if a.only:
        cases = [c for c in cases if any(c[0].startswith(o) for o in a.only)]
    numpy_start = measure_numpy(300)["closed_loop_steps_per_s"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        caches = {"shared": "shared"}
        for i, (name, cache, overrides, duration) in enumerate(cases):
            if cache == "cold":  # a cache of its own, empty; "warm" goes on with the last cold one
                caches["warm"] = caches["cold"] = f"cold{i}"
            d = f"{tmp}/{caches[cache]}"
            env = {**os.environ, "HSUAV_COMPILE_CACHE": f"{d}/hsuav", "TORCHINDUCTOR_CACHE_DIR": f"{d}/inductor"}
            r = run_case(overrides, duration, env, Path(tmp) / f"run{i}")
            rows.append({"case": name, **r})
            first = "-" if r["first_compiled_period_s"] is None else f"{r['first_compiled_period_s']:.1f} s"
            print(f"{name:62s} {r['wall_s']:7.1f} s  (first compiled period at {first}; simulate "
                  f"{', '.join(f'{v:.1f}' for v in r['simulate_s'])} s; "
                  f"{'; '.join(_how(c) for c in r['compile'])})", flush=True)
    numpy_end = measure_numpy(300)["closed_loop_steps_per_s"]
    data = {"machine": {"node": platform.node(), "cpus": os.cpu_count(), "torch": torch.__version__},
            "numpy_steps_per_s_start_end": [numpy_start, numpy_end], "duration": a.duration, "rows": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(data, indent=1))
    print(f"NumPy loop {numpy_start:.0f} / {numpy_end:.0f} steps/s (start / end); written {a.out}")


if __name__ == "__main__":
    main()
