"""Markdown tables from a closed_loop_throughput.py JSON file: ``python benchmarks/report.py FILE``."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def tables(data: dict) -> str:
    """The throughput, cost-split and memory tables of one benchmark run, as markdown."""
    m, npy = data["machine"], data["numpy"]
    out = [f"Machine: {m.get('cpu_model')} ({m['cpus']} CPUs, torch {m['torch']}, {m['threads']} threads), "
           f"CUDA: {m['cuda'] or 'none'}.", "",
           f"NumPy per-environment baseline: {npy['closed_loop_steps_per_s']:.0f} closed-loop steps/s"
           + (" (mean of {:.0f} at the start and {:.0f} at the end of the run)".format(*npy["closed_loop_steps_per_s_start_end"])
              if "closed_loop_steps_per_s_start_end" in npy else "")
           + f"; plant RK4 alone: {npy['plant_rk4_steps_per_s']:.0f} steps/s.", "",
           "| device | dtype | B | path | env-steps/s | × NumPy | step [ms] | plant [ms] | controller [ms] | adaptation [ms] |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in data["package"]:
        s = r["split_ms"]  # eager rows only: the compiled period is one graph
        split = " | ".join(f"{s[k]:.2f}" if k in s else "–" for k in ("plant", "controller", "adaptation (in controller)"))
        out.append(f"| {r['device']} | {r['dtype']} | {r['batch']} | {r['path']} | {r['env_steps_per_s']:,.0f} | "
                   f"{r['ratio_to_numpy']:.1f} | {r['step_ms']:.3f} | {split} |")
    if data.get("memory"):
        out += ["", "| B | peak RSS [MB] | idle RSS [MB] | per environment [kB] |", "|---|---|---|---|"]
        for r in data["memory"]:
            if "error" in r:
                out.append(f"| {r['batch']} | failed: {r['error'][-80:]} | | |")
            else:
                out.append(f"| {r['batch']} | {r['peak_rss_mb']:.0f} | {r['idle_rss_mb']:.0f} | {r['per_env_kb']:.2f} |")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(tables(json.loads(Path(sys.argv[1]).read_text())))
