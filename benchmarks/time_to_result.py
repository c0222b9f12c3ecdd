"""What a user waits for: the README's commands end to end, each in a fresh process, from cold caches on.

    python benchmarks/time_to_result.py [--duration S] [--out FILE]

Runs, one after the other, with a fresh compile cache (``HSUAV_COMPILE_CACHE`` and ``TORCHINDUCTOR_CACHE_DIR`` in a
temporary directory) and the NumPy per-environment loop measured before and after as the machine's yardstick:

1. ``python -m hsuav_torch.run`` (``make run``: the default scenario, B = 1, figures, TensorBoard, trajectory),
   cold: the run compiles its controller period (``sim.compile=auto``);
2. the same command again: the compiled period is loaded from disk;
3. a second sweep job: ``seed=7 controller.k2=12`` (other values, same structure), warm;
4. the default run eager (``sim.compile=false``), the path every run took before compiled periods were kept;
5. the default run without trajectory logging (``sim.log_dt=0``: another structure, compiled), for the cost of
   logging.

Prints wall times (the whole process, and the simulation with its compile or load, from metrics.json) and
writes JSON. ``--duration`` shortens every run (default: the scenario's 30 s).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

CASES = (
    ("make run, cold caches", ()),
    ("make run, again (compiled period loaded)", ()),
    ("second job: other seed and k2 (loaded)", ("seed=7", "controller.k2=12")),
    ("make run, eager (sim.compile=false)", ("sim.compile=false",)),
    ("make run, no trajectory logging (compiles)", ("sim.log_dt=0",)),
)


def run_case(overrides: tuple[str, ...], duration: float | None, env: dict, out_dir: Path) -> dict:
    """Wall time of one ``python -m hsuav_torch.run`` process and what its metrics.json says of the compile."""
    args = [sys.executable, "-m", "hsuav_torch.run", *overrides, f"hydra.run.dir={out_dir}", "sim.progress=false"]
    if duration is not None:
        args.append(f"sim.duration={duration}")
    t0 = time.perf_counter()
    done = subprocess.run(args, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode:
        raise RuntimeError(f"{' '.join(args)} failed:\n{done.stderr[-3000:]}")
    metrics = json.loads((out_dir / "metrics.json").read_text())
    return {"overrides": list(overrides), "wall_s": wall, "simulate_s": metrics["wall_time_s"],
            "compile": metrics["compile"]}


def main() -> None:
    from closed_loop_throughput import measure_numpy

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=None, help="s of flight per run (default: the scenario's)")
    p.add_argument("--out", type=Path, default=HERE / "results" / f"time_to_result_{platform.node()}.json")
    a = p.parse_args()
    numpy_start = measure_numpy(300)["closed_loop_steps_per_s"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "HSUAV_COMPILE_CACHE": f"{tmp}/hsuav", "TORCHINDUCTOR_CACHE_DIR": f"{tmp}/inductor"}
        for i, (name, overrides) in enumerate(CASES):
            r = run_case(overrides, a.duration, env, Path(tmp) / f"run{i}")
            rows.append({"case": name, **r})
            print(f"{name:45s} {r['wall_s']:7.1f} s  (simulate {r['simulate_s']:.1f} s; {r['compile']})", flush=True)
    numpy_end = measure_numpy(300)["closed_loop_steps_per_s"]
    data = {"machine": {"node": platform.node(), "cpus": os.cpu_count(), "torch": torch.__version__},
            "numpy_steps_per_s_start_end": [numpy_start, numpy_end], "duration": a.duration, "rows": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(data, indent=1))
    print(f"NumPy loop {numpy_start:.0f} / {numpy_end:.0f} steps/s (start / end); written {a.out}")


if __name__ == "__main__":
    main()
