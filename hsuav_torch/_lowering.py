"""Compiler-specific lowerings, all in one place and chosen by one switch: how the package writes an operation when
``torch.compile`` traces it (:func:`compiled`), and how the fast path compiles a controller period.

Every function here computes the same values both ways (to rounding; ``tests/test_fast_path.py`` checks each lowered
form against the eager one without compiling, by forcing the switch). Eager code keeps the forms with few large
operations (a gather and a matrix product, ``bucketize``, reductions); a traced graph gets elementwise forms that
inductor fuses into the period's loops over the batch:

* :func:`polynomial_columns`: polynomials written out term by term over their non-zero coefficients (262 of the
  44 x 18 of the aerodynamic fits) instead of a [B, 44, 5] gather and a matrix product;
* :func:`segment_lookup`: a table lookup by segment as a chain of ``where`` with the entries as constants (an integer
  index made inductor emit a bounds-checked scalar loop);
* :func:`small_sum`: sums over a few entries as additions (as reductions inductor parallelised the MLP's 8 hidden
  units with an OpenMP barrier per environment);
* :func:`batch_last`: the storage layout of the MLP's weights at large batches (B innermost in memory), and
  :func:`stack_columns` and :func:`with_ones_column`, the same layout for the approximators' inputs and errors;
* :func:`repeat`: a loop whose body is traced and compiled once, a ``while_loop`` (RK4's four stages: one derivative
  evaluation in the graph instead of four), and :func:`pick`, its body's per-iteration constants;
* :class:`PrecompiledStep`: inductor's options per batch size, and a step compiled ahead of time once per structure,
  kept on disk and loaded by later runs (other parameter values, seeds, grids: no recompilation, no re-tracing),
  with two fixes that shorten inductor's code generation, and the CPU's instruction sets checked while it traces;
  its guards are checked in full on every call but those that follow the previous one with the carry it returned.
  Measured in ``benchmarks/closed_loop_throughput.py`` and ``docs/performance.md``.
"""

from __future__ import annotations

import ctypes
import functools
import gc
import hashlib
import importlib.util
import logging
import operator
import os
import platform
import sys
import threading
import time
import types
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Protocol, Sequence, TypeVar

import torch
from torch import Tensor
from torch.utils import _pytree as pytree
from torch.utils._filelock import FileLock

__all__ = ["compiled", "PrecompiledStep", "structure_key", "default_cache_dir", "INDUCTOR_OPTIONS", "SMALL_BATCH",
           "SMALL_BATCH_OPTIONS", "COLD_COMPILE_S", "small_sum", "add_all", "batch_last", "stack_columns",
           "with_ones_column", "segment_lookup", "polynomial_columns", "register_polynomials", "repeat", "pick"]

log = logging.getLogger(__name__)


def compiled() -> bool:
    """The switch: whether the code runs under ``torch.compile``'s tracing (then every lowering here is taken)."""
    return torch.compiler.is_compiling()


# --- how a period is compiled ------------------------------------------------------------------------------------
# Large batches: inductor's vectorisation forced on, over all cores (its heuristic falls back to scalar C++ loops
# for a fused kernel with many strided loads), without a masked vectorised loop for the batch's tail (each kernel is
# generated twice instead of three times). Small batches: scalar C++ only (vector lanes would be mostly masked
# tails) on one thread (at B = 1 the OpenMP barrier between fused loops costs more than the loops), the kernels and
# the C++ wrapper compiled as two files (the wrapper at -O1), the wrapper allocating the graph's small buffers, and
# cats computed elementwise (force_pointwise_cat; at B >= 256 it makes a kernel that takes minutes to compile). No
# memory planning: with a while_loop in the graph (:func:`repeat`) torch 2.13's planner emits C++ that uses a pool
# outside its scope. No size_asserts: the guards check the input layouts already (PrecompiledStep). The measurements
# behind each choice: docs/performance.md.
INDUCTOR_OPTIONS = {"cpp.enable_tiling_heuristics": False, "cpp.enable_loop_tail_vec": False, "size_asserts": False}
SMALL_BATCH_OPTIONS = {"cpp.threads": 1, "cpp.vec_isa_ok": False, "cpp_wrapper": True,
                       "cpp_wrapper_build_separate": True, "force_pointwise_cat": True,
                       "size_asserts": False}
SMALL_BATCH = 256
# s, what a cold compile of a controller period costs on the 2-core machine inside a run, with the options of a small
# and of a large batch (measured: docs/performance.md).
COLD_COMPILE_S = {"small": 45.0, "large": 45.0}


class PrecompiledStep:
    """``step``, a pure function ``step(carry, *args) -> (carry, out)`` of a pytree of tensors ``carry`` (a controller
    period: :class:`~hsuav_torch.sim.closed_loop.ControllerPeriod`, a callable object whose other state, its
    parameters, is its attributes), compiled ahead of time on its first call, kept on disk and reused by every later
    run of the same structure, in this process and in others.

    The whole step is traced once into one graph (``torch.compile(fullgraph=True).aot_compile``) and saved with
    its guards in ``<cache>/<key>.pt2``. It returns the next carry as new tensors, in the layout (strides) of the
    carry it was given, so that the guards of the next call hold (a carry made by
    :func:`~hsuav_torch.sim.closed_loop.own` starts so; writing it into the given one in place instead was slower and
    compiled longer, docs/performance.md). The key digests what decides the graph: the step's structure (every
    attribute reached from it and from the call's arguments, with the layout of each tensor but not its values, and
    every Python number and string by value), the source of the package and of every other module that defines a
    class or function found there (a user's approximator), the batch size, inductor's options, torch's version, the
    number of threads and the CPU's capability (its vector instructions). Values held in tensors (parameters,
    uncertainty draws, weights, states) are not part of it: another seed, gain or parameter grid loads the same file
    and starts simulating without tracing anything. A loaded step is
    used only if its guards (the layout of every tensor it reads, the Python values it was traced with) hold for the
    run; else it is compiled again. A call whose guards fail raises rather than run a stale graph (below).
    Concurrent sweep jobs that need the same file compile it once (a file lock); the others wait and load it.

    ``info`` says what the first call did: ``how`` (``"compiled"``, ``"loaded"``, ``"reused"`` within the process),
    ``seconds`` and ``path``; ``cold_compile_s`` is what a compile of it costs on the 2-core machine (s, measured:
    :data:`COLD_COMPILE_S`).

    **Guards.** A call checks the guards (about two thousand checks over the period's tensors, a sizeable part of a
    small period's cost: docs/performance.md) and raises if they fail, except a call that *follows* the previous one: its carry is the
    carry the previous call returned (the very object, its layout the graph's), its other arguments (pytrees of
    tensors: the period's inputs) are of the structure and layouts (dtype, device, shape, strides) of the last checked
    call, the grad mode is the same, and a call with a
    returned carry has passed the guards before (``checks`` counts the checked calls). That is every period of a run
    after its second, as :func:`torch.compiler.set_stance`'s ``skip_guard_eval_unsafe`` skips them for a warmed-up
    loop. What the guards would check then cannot have changed, as long as the step's own state (its attributes)
    does not change between calls: what varies with time enters as the call's inputs
    (:class:`~hsuav_torch.sim.closed_loop.PeriodInputs`). A carry edited or rebuilt by the host (a divergence record,
    :func:`~hsuav_torch.sim.closed_loop.own`) is another object: that call is checked in full.
    """

    _IN_PROCESS: dict[str, Any] = {}

    def __init__(self, step: Callable, batch_size: int, cache_dir: str | os.PathLike | None = None) -> None:
        small = batch_size < SMALL_BATCH  # inductor's options, and what a compile with them costs
        self.step, self.options = step, dict(SMALL_BATCH_OPTIONS if small else INDUCTOR_OPTIONS)
        self.cold_compile_s = COLD_COMPILE_S["small" if small else "large"]
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self.info: dict[str, Any] = {}
        self.checks = 0  # calls whose guards were checked in full
        self._fn: Any = None
        self._key: str | None = None
        self._returned: Any = None  # the carry the last call returned
        self._checked: tuple | None = None  # the layout of the last checked call's other arguments, and the grad mode
        self._follows_checked = False  # whether a call with a returned carry has passed the guards

    def key(self, args: tuple) -> str:
        """The digest that names this step's file, for a call with ``args`` (computed once)."""
        if self._key is None:
            self._key = structure_key(self.step, args, self.options)
        return self._key

    def on_disk(self, args: tuple) -> bool:
        """Whether a compiled step of this structure exists (in this process or on disk) for a call with ``args``."""
        key = self.key(args)
        return key in self._IN_PROCESS or (self.cache_dir / f"{key}.pt2").exists()

    def __call__(self, *args: Any) -> Any:
        if self._fn is None:
            start = time.perf_counter()
            self._fn, how, path = self._prepare(args)
            self.info = {"how": how, "seconds": time.perf_counter() - start, "path": str(path)}
        follows = args[0] is self._returned
        layout = _layout(args[1:])
        if not (follows and self._follows_checked and layout is not None and layout == self._checked):
            self._check(args)
            self._checked, self._follows_checked = layout, self._follows_checked or follows
        result = self._fn.fn(self.step, *args)
        self._returned = result[0]
        return result

    def _check(self, args: tuple) -> None:
        """Check the guards of a call with ``args``; raise, saying which failed, rather than run a stale graph."""
        self.checks += 1
        if not self._fn.guard_check(self.step, *args):
            raise RuntimeError(f"the compiled step {self.info['path']} does not fit this call: "
                               f"{_failed_guards(self._fn, self.step, args)}")

    def _prepare(self, args: tuple) -> tuple[Any, str, Path]:
        key = self.key(args)
        path = self.cache_dir / f"{key}.pt2"
        fn = self._IN_PROCESS.get(key)
        if fn is not None and fn.guard_check(self.step, *args):
            return fn, "reused", path
        _forget_vector_isa()
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        with FileLock(str(path) + ".lock"):
            fn = _load(path, self.options)
            if fn is not None and fn.guard_check(self.step, *args):
                how = "loaded"
            else:
                if fn is not None:
                    log.warning("%s does not fit this run (%s): compiling it again", path,
                                _failed_guards(fn, self.step, args))
                compiling = torch.compile(_call_step, fullgraph=True, dynamic=False,
                                          options={**self.options, "guard_filter_fn": _serialisable_guards})
                _shorten_code_generation()
                checking = _check_vector_isa_meanwhile() if self.options.get("cpp.vec_isa_ok") is not False else None
                try:
                    fn = _aot_compile(compiling, (self.step, *args))
                finally:
                    if checking is not None:
                        checking.join()
                tmp = path.with_suffix(f".{os.getpid()}.tmp")
                fn.save_compiled_function(str(tmp))
                os.replace(tmp, path)
                _release_compile_memory()
                how = "compiled"
        self._IN_PROCESS[key] = fn
        return fn, how, path


def _aot_compile(compiling: Any, args: tuple) -> Any:
    """``compiling.aot_compile`` of a call with ``args``, restarted as ``torch.compile`` restarts a trace when AOT
    autograd's pass that turns the graph's Python floats into tensors (dynamo traces them as symbols) finds one it
    must specialise after all: it records the float and raises ``TensorifyScalarRestartAnalysis``, which
    ``torch.compile``'s frame compiler catches to trace again with the float a constant, and ``aot_compile`` (torch
    2.13) lets through. A run with sensor faults (``faults.sensor_noise``, ``faults.sensor_bias``) raises it; it then
    traces twice (one float specialised, of value 0.0)."""
    for _ in range(_RESTARTS):
        try:
            return compiling.aot_compile((args, {}))
        except torch._dynamo.exc.TensorifyScalarRestartAnalysis:
            log.info("tracing the controller period again with a float specialised (as torch.compile does)")
    return compiling.aot_compile((args, {}))


_RESTARTS = 2  # restarts of one compile at most (torch.compile allows 100; one has sufficed)


def _failed_guards(fn: Any, step: Callable, args: tuple) -> Any:
    """Which of the compiled ``fn``'s guards a call of ``step`` with ``args`` fails (dynamo's verbose answer)."""
    return fn._artifacts.guard_manager.check_verbose(fn.prepare_f_locals(step, *args))


def _layout(args: tuple) -> tuple | None:
    """What the guards check of the tensors of ``args`` (pytrees: the period's inputs; dtype, device, shape, strides),
    with the grad mode and the pytrees' structure; None if any leaf is not a tensor (such a call is always checked in
    full)."""
    leaves, spec = pytree.tree_flatten(args)
    if not all(isinstance(a, Tensor) for a in leaves):
        return None
    return (torch.is_grad_enabled(), spec, *((a.dtype, a.device, a.shape, a.stride()) for a in leaves))


def _call_step(step: Callable, *args: Any) -> Any:
    """What is compiled: one call of the step (the step an argument, so that its state reaches the graph as inputs
    read from the object passed at every call, not as constants of a closure), without autograd (a while_loop,
    :func:`repeat`, supports no gradients)."""
    with torch.no_grad():
        return step(*args)


def _release_compile_memory() -> None:
    """Return what a compile allocated and freed to the system (a full garbage collection, then glibc's
    ``malloc_trim`` where the C library has it): in a heap left fragmented by a compile, the compiled period's
    per-call buffers cost more to allocate than in a process that loaded it (docs/performance.md)."""
    gc.collect()
    trim = getattr(ctypes.CDLL(None), "malloc_trim", None)
    if trim is not None:
        trim(0)


def _forget_vector_isa() -> None:
    """Clear inductor's caches of the CPU's vector instruction sets. inductor fills them the first time it asks, under
    the options then in force, and keeps them for the process: after a step compiled or loaded with the small-batch
    options (``cpp.vec_isa_ok=False``), a large-batch step compiled in the same process was built without its
    vectorised loops. Every class's cache: with only ``VecAMX``'s cleared, ``VecAVX512`` keeps the False it cached
    under the small-batch options, and a large-batch step's kernels are generated for AVX2's 8 lanes and built with
    the AVX-512 flags of 16, which corrupts the heap of every process that loads it. Called before every compile and
    load. Checking the instruction sets again builds a test library per set (found in inductor's cache after the
    first time) and loads each in a child process: the children's answers are kept for the process
    (:func:`_remember_probes`)."""
    from torch._inductor import cpu_vec_isa

    _remember_probes(cpu_vec_isa.VecISA)
    cpu_vec_isa.valid_vec_isa_list.cache_clear()
    for isa in {type(i) for i in cpu_vec_isa.supported_vec_isa_list}:
        for cls in isa.__mro__:  # each class's cached checks (__bool__ of VecAMX, of VecAVX512, VecISA's __bool__impl)
            for attr in vars(cls).values():
                if hasattr(attr, "cache_clear"):
                    attr.cache_clear()


_PROBED: dict[str, bool] = {}


def _patch_once(owner: type, name: str, wrap: Callable[[Callable], Callable]) -> None:
    """Replace the method ``owner.<name>`` by ``wrap(method)``, once per process (the replacement is marked ``once``;
    a second call finds it and leaves it)."""
    method = getattr(owner, name)
    if getattr(method, "once", False):
        return
    patched = wrap(method)
    patched.once = True  # type: ignore[attr-defined]
    setattr(owner, name, patched)


def _remember_probes(isa_class: type) -> None:
    """Make ``isa_class._probe_load(path)`` (a child process that loads the test library ``path`` of an instruction set)
    answer from :data:`_PROBED` for a library it has loaded before: a library's path names its source and flags, so
    the answer cannot change within a process."""
    def remember(probe: Callable) -> Callable:
        def remembered(self: Any, output_path: str) -> bool:
            if output_path not in _PROBED:
                _PROBED[output_path] = probe(self, output_path)
            return _PROBED[output_path]
        return remembered

    _patch_once(isa_class, "_probe_load", remember)


def _check_vector_isa_meanwhile() -> threading.Thread:
    """Start inductor's check of the CPU's vector instruction sets (after :func:`_forget_vector_isa`) in a thread, and
    return it. In a fresh inductor cache the check builds a test library per instruction set with g++, which inductor
    does when it generates the first kernel, after tracing, functionalising and lowering the period (Python on one
    core): in a thread, on the other core, it is done by then. If
    inductor asks before the thread has finished, it checks the sets itself; each set's build holds a file lock, so
    neither builds a library twice."""
    from torch._inductor import cpu_vec_isa

    thread = threading.Thread(target=cpu_vec_isa.valid_vec_isa_list, name="hsuav-vector-isa-check", daemon=True)
    thread.start()
    return thread


def _shorten_code_generation() -> None:
    """Two fixes to torch's inductor (2.13) that cut its kernel code generation by a third to a half
    (docs/performance.md) and leave the code it generates as it was (the same files, by content hash). Applied once per process, before the first compile:

    * ``DtypePropagationOpsHandler`` is a singleton whose ``__init__`` (~300 ``setattr`` and a ``dir``) runs again at
      every construction, and inductor constructs it for every operation of every kernel. It
      now runs again only when inductor's rule tables have changed size.
    * ``ValueRanges.tighten`` intersects a CSE'd variable's value range with the range of another use of it by
      building sympy ``Max`` and ``Min`` of the bounds, even when the two ranges are one and the same (nearly every
      call). Then it now returns the range itself, which is their intersection.
    """
    from torch._inductor import utils
    from torch._inductor.codegen import common
    from torch.utils._sympy.value_ranges import ValueRanges

    try:  # torch >= 2.6
        from torch._inductor.dtype_propagation import DtypePropagationOpsHandler as handler
    except ImportError:
        handler = None
    def build_once(build: Callable) -> Callable:
        def init_once(self: Any) -> None:
            tables = (len(utils.op_dtype_propagation_rules), len(common.pointwise_overrides_data))
            if self.__dict__.get("_tables") != tables:
                build(self)
                self._tables = tables
        return init_once

    def same_or(intersect: Callable) -> Callable:
        return lambda self, other: self if self is other or self == other else intersect(self, other)

    if handler is not None:
        _patch_once(handler, "__init__", build_once)
    _patch_once(ValueRanges, "tighten", same_or)


def _serialisable_guards(entries: Sequence[Any]) -> list[bool]:
    """The guards a saved step keeps: all but those on globals (the module sources in the key cover them) and those
    torch cannot save (identities of objects, which differ in every process)."""
    from torch._dynamo.guards import CheckFunctionManager

    unsaved = set(CheckFunctionManager.UNSUPPORTED_SERIALIZATION_GUARD_TYPES)
    return [not (e.is_global or e.guard_type in unsaved or unsaved.intersection(e.derived_guard_types))
            for e in entries]


def _load(path: Path, options: Mapping[str, Any]) -> Any:
    """The step saved in ``path``, or None if there is none or it cannot be read (then it is compiled again).
    ``options``: inductor's options it was compiled with, in force while it loads: the C++ code is built (or found
    in inductor's cache) then, with the compiler flags they decide (without them a scalar-only step was rebuilt with
    the machine's vector flags at its first load in every new cache)."""
    if not path.exists():
        return None
    try:
        # torch 2.13 re-installs a guard while unpickling an import's source, which needs a tracing context.
        with open(path, "rb") as f, torch._guards.tracing(torch._guards.TracingContext(None)), \
                torch._inductor.config.patch(dict(options)):
            return torch.compiler.load_compiled_function(f, f_globals=_call_step.__globals__)
    except Exception as err:  # a file from another torch, or cut short: compile anew
        log.warning("cannot load the compiled step %s (%s: %s): compiling it again", path, type(err).__name__, err)
        return None


def default_cache_dir() -> Path:
    """Where compiled steps are kept: ``$HSUAV_COMPILE_CACHE``, else ``hsuav_torch`` in inductor's cache directory
    (``$TORCHINDUCTOR_CACHE_DIR``; by default in the system's temporary directory)."""
    env = os.environ.get("HSUAV_COMPILE_CACHE")
    if env:
        return Path(env)
    from torch._inductor.runtime.cache_dir_utils import cache_dir

    return Path(cache_dir()) / "hsuav_torch"


def structure_key(step: Any, args: tuple, options: Mapping[str, Any]) -> str:
    """The digest that names a compiled step: see :class:`PrecompiledStep`."""
    parts: list[str] = []
    modules: set[str] = set()
    _describe((step, args), parts, {}, modules)
    h = hashlib.sha256()
    for text in (torch.__version__, platform.machine(), torch.backends.cpu.get_cpu_capability(),
                 str(torch.get_num_threads()), repr(sorted(options.items())), *parts):
        h.update(text.encode())
        h.update(b"\0")
    for name in sorted(modules | {__name__.rpartition(".")[0]}):
        h.update(_source_digest(name).encode())
    return h.hexdigest()[:32]


def _describe(obj: Any, out: list[str], seen: dict[int, tuple[int, Any]], modules: set[str]) -> None:
    """Append to ``out`` what of ``obj`` decides a traced graph: tensors by layout (and which share storage), Python
    scalars and strings by value, containers and objects by type and contents (but for the attributes a class names
    in ``_untraced``: values the traced step never reads), an object met again by its first index; collect in
    ``modules`` the modules that define the types and functions met. ``seen`` maps the ids of the objects met (and
    of the storages, as ``-data_ptr - 1``) to their index, and keeps the objects alive, so that no id is reused."""
    if isinstance(obj, Tensor):
        storage = -obj.untyped_storage().data_ptr() - 1
        index = seen.setdefault(storage, (len(seen), obj))[0]
        out.append(f"T{tuple(obj.shape)}{obj.stride()}{obj.storage_offset()}{obj.dtype}{obj.device}"
                   f"{obj.requires_grad}s{index}")
        return
    if obj is None or isinstance(obj, (bool, int, float, complex, str, bytes, torch.dtype, torch.device)):
        out.append(f"{type(obj).__name__}:{obj!r}")
        return
    if id(obj) in seen:
        out.append(f"@{seen[id(obj)][0]}")
        return
    seen[id(obj)] = (len(seen), obj)
    kind = type(obj)
    modules.add(kind.__module__)
    out.append(f"{kind.__module__}.{kind.__qualname__}")
    if isinstance(obj, (types.FunctionType, types.MethodType, types.BuiltinFunctionType, type)):
        out.append(f"{getattr(obj, '__module__', '')}.{getattr(obj, '__qualname__', repr(obj))}")
        modules.add(getattr(obj, "__module__", None) or "builtins")
        if isinstance(obj, types.MethodType):
            _describe(obj.__self__, out, seen, modules)
        elif isinstance(obj, types.FunctionType):
            for cell in obj.__closure__ or ():
                _describe(cell.cell_contents, out, seen, modules)
        return
    if isinstance(obj, functools.partial):
        items: Iterable = enumerate((obj.func, obj.args, obj.keywords))
    elif isinstance(obj, Mapping):
        items = obj.items()
    elif isinstance(obj, (list, tuple)):
        items = enumerate(obj)
    elif isinstance(obj, (set, frozenset)):
        items = enumerate(sorted(obj, key=repr))
    elif hasattr(obj, "__dict__"):
        untraced = getattr(kind, "_untraced", ())
        items = ((k, v) for k, v in vars(obj).items() if k not in untraced)
    else:
        out.append(repr(obj))
        return
    for k, v in items:
        _describe(k, out, seen, modules)
        _describe(v, out, seen, modules)
    out.append("]")


@functools.lru_cache(maxsize=None)
def _source_digest(module: str) -> str:
    """A digest of the source of ``module``'s package (every ``.py`` file of the package, or the module's file),
    empty for built-in and C modules, the standard library and torch (its version is part of the key). A module
    without a source file to read (the ``__main__`` of a notebook, a REPL or ``python -c``, or one made at run time)
    gives a digest of this process: what it defines may change in any session, so its steps are not reused by
    other processes."""
    top = module.partition(".")[0]
    if not top or top == "torch" or top in sys.stdlib_module_names:
        return ""
    if top == "__main__":
        path = getattr(sys.modules.get("__main__"), "__file__", None)
        spec = importlib.util.spec_from_file_location("__main__", path) if path else None
    else:
        try:
            spec = importlib.util.find_spec(top)
        except ValueError:  # in sys.modules with no __spec__
            spec = None
    if spec is None or spec.origin is None:
        return f"process {os.getpid()} {time.time()}"
    if not spec.origin.endswith(".py"):
        return ""
    origin = Path(spec.origin)
    files = sorted(origin.parent.rglob("*.py")) if origin.name == "__init__.py" else [origin]
    h = hashlib.sha256()
    for f in files:
        h.update(f.read_bytes())
    return h.hexdigest()


# --- storage layout ----------------------------------------------------------------------------------------------
def batch_last(t: Tensor) -> Tensor:
    """A copy of ``t`` [B, ...] (same shape and values) stored with B innermost in memory at ``SMALL_BATCH`` or
    more environments, so that the compiled loops over a weight's entries run along B, the contiguous dimension,
    and vectorise; below it, a contiguous copy (faster there: docs/performance.md)."""
    if t.shape[0] < SMALL_BATCH:
        return t.clone(memory_format=torch.contiguous_format)
    return t.movedim(0, -1).contiguous().movedim(-1, 0)


def stack_columns(columns: Sequence[Tensor]) -> Tensor:
    """``torch.stack(columns, -1)`` [B, n] of n columns [B], in the layout :func:`batch_last` gives a weight: B
    innermost in memory at ``SMALL_BATCH`` or more environments (a [B, n] view of an [n, B] stack), else row by row.
    The approximators' inputs X and errors z are made so: an adaptive law that combined batch-last weights with a
    [B, n] input stored row by row compiled, at B = 4096, into scalar loops that read the input across its rows with
    a stride of n (inductor tiled the loop over the input's short dimension); stored like the weights, every loop of
    the laws runs along B and vectorises (docs/performance.md)."""
    if columns[0].shape[0] < SMALL_BATCH:
        return torch.stack(tuple(columns), -1)
    return torch.stack(tuple(columns), 0).movedim(0, -1)


def with_ones_column(x: Tensor) -> Tensor:
    """[x, 1] [B, n + 1] of x [B, n] (the MLP's input with its bias entry), in the layout :func:`stack_columns` gives:
    at ``SMALL_BATCH`` or more environments a concatenation of the [n, B] transpose with a row of ones, viewed as
    [B, n + 1] (as fast as a stack of x's columns and the ones: inductor generates the same kernels for the laws),
    below it the row-major ``torch.cat((x, 1), -1)``."""
    ones = torch.ones_like(x[:, :1])
    if x.shape[0] < SMALL_BATCH:
        return torch.cat((x, ones), -1)
    return torch.cat((x.mT, ones.mT), 0).mT


# --- loops ------------------------------------------------------------------------------------------------------
C = TypeVar("C", bound=tuple)


def repeat(body: Callable[..., C], carry: C, n: int, *inputs: Any) -> C:
    """``carry = body(i, carry, *inputs)`` for i = 0, ..., n - 1; returns the last carry (a tuple of tensors, each
    keeping its shape and dtype through ``body``); ``inputs``: pytrees of tensors the body reads. Eager: a Python
    loop, ``i`` an int. Traced: one ``torch.while_loop``, ``i`` an int64 tensor [], so that the graph holds ``body``
    once instead of n times (RK4's four derivative evaluations: a shorter cold compile, docs/performance.md). A while_loop's inputs may not share storage (e.g. be
    columns of one tensor) nor its outputs alias them: the carry and ``inputs`` enter it as copies (any other tensor
    the body reads must not share storage with another), ``body`` must not return an input unchanged, and it reads
    its per-iteration constants with :func:`pick`."""
    if not compiled():
        for i in range(n):
            carry = body(i, carry, *inputs)
        return carry
    from torch._higher_order_ops.while_loop import while_loop

    inputs = pytree.tree_map(lambda t: t.clone() if isinstance(t, Tensor) else t, inputs)
    i0 = torch.zeros((), dtype=torch.int64, device=carry[0].device)
    out = while_loop(lambda i, *c: i < n, lambda i, *c: (i + 1, *body(i, type(carry)(c), *inputs)),
                     (i0, *(t.clone() for t in carry)))
    return type(carry)(out[1:])


def pick(i: int | Tensor, values: Sequence[float]) -> float | Tensor:
    """``values[i]`` for the iteration index ``i`` of :func:`repeat`'s body: a float for an int, and for a traced
    index tensor [] a chain of ``where`` over the constants (a float64 tensor [], which, like a Python float,
    takes the dtype of the tensor it multiplies)."""
    if isinstance(i, int):
        return values[i]
    out = torch.tensor(values[0], dtype=torch.float64, device=i.device)
    for k, v in enumerate(values[1:], start=1):
        if v != values[k - 1]:
            out = torch.where(i >= k, v, out)
    return out


# --- sums --------------------------------------------------------------------------------------------------------
def small_sum(t: Tensor, dim: int, keepdim: bool = False) -> Tensor:
    """``t.sum(dim)`` for a short dimension (a few to a few dozen entries); traced, written out as elementwise
    additions, so that it fuses into the surrounding kernel."""
    if not compiled():
        return t.sum(dim, keepdim=keepdim)
    out = add_all(t.unbind(dim))
    return out.unsqueeze(dim) if keepdim else out


def add_all(terms: Iterable[Tensor]) -> Tensor:
    """The sum of ``terms`` (a non-empty iterable of tensors) as a chain of elementwise additions."""
    return functools.reduce(operator.add, terms)


# --- table lookup ------------------------------------------------------------------------------------------------
_TABLE_CACHE: dict[tuple[tuple[float, ...], torch.device, torch.dtype], Tensor] = {}


def _table(values: tuple[float, ...], like: Tensor) -> Tensor:
    """``values`` as a tensor on the device and dtype of ``like`` (cached)."""
    key = (values, like.device, like.dtype)
    if key not in _TABLE_CACHE:
        with torch.inference_mode(False):  # made in a run's inference mode, it still serves autograd
            _TABLE_CACHE[key] = torch.tensor(values, device=like.device, dtype=like.dtype)
    return _TABLE_CACHE[key]


def segment_lookup(x: Tensor, bounds: tuple[float, ...], *tables: tuple[float, ...]) -> list[Tensor]:
    """Entry i of each table, with i the number of ``bounds`` (ascending) at or below ``x`` (any shape).

    Eager: one ``bucketize`` and gathers (tables as tensors); traced: a chain of ``where`` over the bounds with the
    entries as constants, elementwise and free of integer indices, so the step's kernel stays vectorised."""
    if compiled():
        out = [torch.full_like(x, t[0]) for t in tables]
        for k, b in enumerate(bounds, start=1):
            above = x >= b
            out = [torch.where(above, t[k], o) for o, t in zip(out, tables)]
        return out
    i = torch.bucketize(x, _table(bounds, x), right=True)
    return [_table(t, x)[i] for t in tables]


# --- polynomials -------------------------------------------------------------------------------------------------
class Polynomials(Protocol):
    """A set of polynomials in n variables (hsuav_torch.vehicle.aero's fits): ``name``, ``n_out``, their terms
    (``differentiated``) and their dense evaluation [..., k] (``__call__``)."""

    name: str
    n_out: int

    def differentiated(self, wrt: int | None) -> tuple[list[tuple[int, ...]], list[list[float]]]: ...

    def __call__(self, *variables: Tensor, wrt: int | None = None, cols: slice = slice(None)) -> Tensor: ...


_POLYNOMIALS: dict[str, Polynomials] = {}
_TERMS: dict[tuple, tuple] = {}


def register_polynomials(polys: Polynomials) -> None:
    """Make a polynomial set known by its name (its written-out terms are looked up by name while tracing)."""
    _POLYNOMIALS[polys.name] = polys


def polynomial_columns(polys: Polynomials, variables: tuple[Tensor, ...], wrt: int | None, cols: slice
                       ) -> list[Tensor]:
    """The polynomials ``cols`` of ``polys`` (or their derivatives in variable number ``wrt``) at ``variables``
    (broadcast together), one tensor each. Eager: the dense evaluation, unbound; traced: written out term by term,
    separate tensors that a consumer reads where they are computed instead of from a stacked buffer."""
    variables = torch.broadcast_tensors(*variables)
    if not compiled():
        return list(polys(*variables, wrt=wrt, cols=cols).unbind(-1))
    index = range(polys.n_out)[cols]
    powers = [[torch.ones_like(v), v] for v in variables]
    mono: dict[tuple[int, ...], Tensor] = {}

    def monomial(e: tuple[int, ...]) -> Tensor:
        if e not in mono:
            factors = []
            for v, k in enumerate(e):
                while len(powers[v]) <= k:
                    powers[v].append(powers[v][-1] * variables[v])
                if k:
                    factors.append(powers[v][k])
            mono[e] = functools.reduce(torch.mul, factors) if factors else powers[0][0]
        return mono[e]

    return [add_all(c * monomial(e) for e, c in col) if col else torch.zeros_like(variables[0])
            for col in _terms(polys.name, wrt, index.start, index.stop)]


@torch.compiler.assume_constant_result
def _terms(name: str, wrt: int | None, start: int, stop: int) -> tuple[tuple[tuple[tuple[int, ...], float], ...], ...]:
    """Per output start..stop-1 of the polynomial set ``name``: its non-zero (exponents, coefficient) terms,
    differentiated in ``wrt``. Cached; ``torch.compile`` takes the result as a constant, so it does not guard each
    of the table's entries (which made the compiled step's guard check costly)."""
    key = (name, wrt, start, stop)
    if key not in _TERMS:
        exps, coef = _POLYNOMIALS[name].differentiated(wrt)
        _TERMS[key] = tuple(tuple((e, row[j]) for e, row in zip(exps, coef) if row[j] != 0.0) for j in range(start, stop))
    return _TERMS[key]
