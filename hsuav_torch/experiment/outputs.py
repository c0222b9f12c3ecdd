"""A run directory's files: made ready before a run, written atomically, never a mixture of two runs.

Every file is written to a temporary name beside it and renamed into place (``os.replace`` is atomic on
POSIX and Windows), so an interruption at any moment - a second Ctrl-C, a cluster's kill - leaves either the
previous state or a complete file, never a truncated one. metrics.json holds strict JSON: a number without
a value (a statistic over no valid environment, when every environment diverged) is ``null``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path
from typing import Any, Callable

from ..errors import HsuavError

__all__ = ["OutputError", "RUN_OUTPUTS", "prepare_run_dir", "write_atomic", "write_json", "strict_json"]

# What this app writes into a run directory (Hydra's .hydra/ and its log are Hydra's).
RUN_OUTPUTS = ("metrics.json", "error.txt", "config_resolved.json", "trajectory.npz", "figures", "tensorboard")


class OutputError(HsuavError, OSError):
    """A run directory that cannot be written. The message names the directory or file and why."""


def prepare_run_dir(out_dir: Path) -> list[str]:
    """Make ``out_dir`` ready for a new run and return the names of an earlier run's outputs it removed.

    Hydra reuses a run directory (``hydra.run.dir=...``) and writes the new ``.hydra/overrides.yaml`` into
    it before the app starts: the outputs of an earlier run (its metrics.json, error.txt, figures, events)
    would then sit beside the new config and be read as its results. They are removed first. Raises
    :class:`OutputError` when the directory cannot be created or written, before any simulation."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise OutputError(f"cannot write the run directory {out_dir}: {err.strerror or err}") from err
    removed = []
    for name in RUN_OUTPUTS:
        path = out_dir / name
        if not (path.exists() or path.is_symlink()):
            continue
        if path.suffix and path.is_dir():
            raise OutputError(f"cannot write {path}: a directory of that name is in the way")
        try:
            shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()
        except OSError as err:
            raise OutputError(f"cannot remove {path} of an earlier run: {err.strerror or err}") from err
        removed.append(name)
    return removed


def write_atomic(path: Path, write: Callable[[Path], Any]) -> Path:
    """Write ``path`` through ``write(temporary_path)``, then rename the temporary file into place.

    On any interruption or error the temporary file is removed and ``path`` keeps what it held before."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def strict_json(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, inf) replaced by None, so that it serialises as strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    return obj


def write_json(path: Path, obj: Any) -> Path:
    """``obj`` as strict, indented JSON (non-finite numbers as null), written atomically."""
    text = json.dumps(strict_json(obj), indent=2, allow_nan=False)
    return write_atomic(path, lambda tmp: tmp.write_text(text))
