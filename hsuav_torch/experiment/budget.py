"""What a run will need before it allocates anything: memory per part, checked against the machine.

A run that cannot fit is refused at start-up with the config key that makes it large and the estimate,
instead of failing after a minute with an allocator error (or swapping the machine to a halt).
"""

from __future__ import annotations

import os

import torch

from ..control.dsc import LOOP_OUTPUTS
from .instantiate import approximator_arguments
from ..errors import ConfigError
from .plan import RunPlan

__all__ = ["memory_estimate", "available_memory", "check_memory"]

# Plant, actuators, faults, filters, controller and the eager temporaries of one period, per environment:
# 5.7 kB measured in float64 at B = 20000 (peak RSS, approximator none), i.e. ~710 numbers; rounded up.
_STATE_NUMBERS_PER_ENV = 1000
# An approximator's temporaries of a period (basis, outer products of its law) over its adapted state:
# 1.8x (MLP), 3x (RBF), 3.7x (fully tuned RBF) measured as above; the estimate takes 4x.
_APPROXIMATOR_WORK_FACTOR = 4
# Numbers per environment and logged sample (x, u, u_cmd, references, errors, approximator outputs,
# robust terms, weight norms, Lyapunov value, the lumped uncertainties Delta2, Delta3): 60 counted; rounded up.
_LOGGED_NUMBERS_PER_ENV = 64
_SIZE_KEYS = {"rbf": "centres_per_dim", "rbf_full": "centres_per_dim", "mlp": "hidden"}


def memory_estimate(plan: RunPlan) -> dict[str, tuple[str, int]]:
    """Bytes the run of ``plan`` will hold at its peak, per part: {part: (config key that scales it, bytes)}.

    Parts: ``state`` (per-environment plant and controller state, ``sim.batch_size`` times the grid's points), one
    entry per loop's
    approximator (its adapted state and temporaries, ``approximator.<loop>.<size key>``) and ``trajectory``
    (the logged signals, ``sim.log_dt``; none when it is 0)."""
    item = torch.finfo(plan.dtype).bits // 8
    B = plan.batch_size  # every grid point's environments
    parts = {"state": ("sim.batch_size", B * _STATE_NUMBERS_PER_ENV * item)}
    approx_env0 = 0
    for loop, n_out in LOOP_OUTPUTS.items():
        loop_cfg = plan.loops[loop]
        cls, kw = approximator_arguments(loop_cfg, plan.seed)
        n = cls.state_elements(len(loop_cfg.inputs), n_out, **kw)
        approx_env0 += n
        key = f"approximator.{loop}.{_SIZE_KEYS.get(loop_cfg.kind, 'kind')}"
        parts[f"approximator {loop}"] = (key, B * n * _APPROXIMATOR_WORK_FACTOR * item)
    if plan.log_every:
        samples = plan.n_periods // plan.log_every + 1
        # every signal of every environment, the adapted tensors of environment 0, and the time stamp
        parts["trajectory"] = ("sim.log_dt", samples * ((B * _LOGGED_NUMBERS_PER_ENV + approx_env0) * item + 8))
    return parts


def available_memory(device: str) -> int | None:
    """Bytes that can still be allocated on ``device`` ("cpu": MemAvailable of /proc/meminfo, else the
    physical memory; "cuda[:N]": the free device memory), or None where the platform does not say."""
    if device.startswith("cuda"):
        return torch.cuda.mem_get_info(torch.device(device))[0]
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(plan: RunPlan, available: dict[str, int | None] | None = None) -> dict[str, tuple[str, int]]:
    """Raise :class:`ConfigError` when the run cannot fit: names the key of the largest part, with the estimate.

    ``available`` maps "host" and "device" to bytes (default: measured); the trajectory is kept in host
    memory, the rest on ``sim.device``. Returns :func:`memory_estimate`."""
    parts = memory_estimate(plan)
    device = plan.device
    if available is None:
        host = available_memory("cpu")
        available = {"host": host, "device": host if device == "cpu" else available_memory(device)}
    on_device = {p: v for p, v in parts.items() if p != "trajectory"}
    pools = [("device", on_device)] if device != "cpu" else []
    pools.append(("host", parts if device == "cpu" else {p: v for p, v in parts.items() if p == "trajectory"}))
    for pool, members in pools:
        free, need = available.get(pool), sum(b for _, b in members.values())
        if free is None or not members or need <= free:
            continue
        part, (key, largest) = max(members.items(), key=lambda kv: kv[1][1])
        detail = ", ".join(f"{p} {_gib(b)}" for p, (_, b) in members.items() if b >= 0.01 * need)
        value = {"sim.batch_size": plan.point_size, "sim.log_dt": plan.log_dt}.get(key)
        if value is None:
            _, loop, name = key.split(".")
            value = getattr(plan.loops[loop], name)
        hint = {"sim.log_dt": "a larger sim.log_dt, sim.log_dt=0 (metrics only), a shorter sim.duration or a smaller "
                              "sim.batch_size",
                "sim.batch_size": "a smaller sim.batch_size or fewer grid points (or several runs with other seeds)"}.get(
            key, "a smaller approximator")
        raise ConfigError(key, value, f"a run that fits the {pool} memory: it needs ~{_gib(need)} ({detail}), "
                                      f"{_gib(free)} are available; the largest part is {part}: use {hint}")
    return parts


def _gib(n: int) -> str:
    return f"{n / 2**30:.3g} GiB"
