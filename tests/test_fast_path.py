"""The compiled fast path flies the same trajectory as the eager path; memory does not grow with duration."""

from __future__ import annotations

import functools
import importlib
import json
import os
import subprocess
import sys
import types

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.experiment.config import ExperimentConfig


def _cfg(compile_: bool, duration: float = 0.2, log_dt: float = 0.01) -> ExperimentConfig:
    cfg = ExperimentConfig()
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt, cfg.sim.compile = duration, 4, log_dt, compile_
    cfg.uncertainty.ranges = {"aero": 0.2, "mass": 0.1, "inertia": 0.1}
    return cfg


def _with_faults(cfg: ExperimentConfig) -> ExperimentConfig:
    """``cfg`` with surface faults from t = 0.1 s (left elevon at 60 %, right biased 1 deg), sensor noise on q and
    a pitch-moment disturbance from 0.05 to 0.15 s."""
    f = cfg.faults
    f.onset_time, f.effectiveness, f.bias_deg = 0.1, {"left": 0.6}, {"right": 1.0}
    f.sensor_noise, f.moment_amplitude, f.moment_start, f.moment_length = {"q": 0.01}, [0.0, 3.0e5, 0.0], 0.05, 0.1
    return cfg


@pytest.mark.slow
def test_compiled_path_equals_eager_path(tmp_path, monkeypatch) -> None:
    """Both compiled periods (with the telemetry a logged run needs, and without) against the eager loop; other
    seeds and parameter values reuse the compiled period, and another process loads it from disk.

    The logged run has faults and disturbances: its inputs change every period (the moment disturbance, the
    sensor-noise time) and at the faults' onset (surface effectiveness and bias), and it flies the
    eager trajectory (float64) with the guards checked in full on its first two periods only. (One
    compile for both claims: each compile is a minute or more of the suite.)"""
    from hsuav_torch._lowering import PrecompiledStep

    monkeypatch.setenv("HSUAV_COMPILE_CACHE", str(tmp_path))
    checked = []
    check = PrecompiledStep._check

    def counted(self: PrecompiledStep, args: tuple) -> None:
        checked.append(args)
        check(self, args)

    monkeypatch.setattr(PrecompiledStep, "_check", counted)
    faulty_eager, faulty_fast = (H.simulate(_with_faults(_cfg(c, duration=0.3))) for c in (False, True))
    assert faulty_eager.info["compile"] == {"how": "eager"} and faulty_fast.info["compile"]["how"] == "compiled"
    assert len(checked) == 2
    torch.testing.assert_close(faulty_fast.signal("x"), faulty_eager.signal("x"), rtol=1e-10, atol=1e-12)
    assert not torch.equal(faulty_eager.signal("x")[-1], faulty_eager.signal("x")[0])
    eager, fast_unlogged = (H.simulate(_cfg(c, log_dt=0.0)) for c in (False, True))
    assert fast_unlogged.info["compile"]["how"] == "compiled"  # fewer outputs, no faults: another structure
    for r, ref in ((faulty_fast, faulty_eager), (fast_unlogged, eager)):
        for name in ("alpha_rms_deg", "mu_rms_deg", "effort_rms_deg", "rate_rms_deg_s"):
            torch.testing.assert_close(r.metrics[name], ref.metrics[name], rtol=1e-8, atol=1e-14)
    # Another seed in the same process reuses the compiled period, with its own vehicles and weights.
    other = [_cfg(c, log_dt=0.0) for c in (False, True)]
    for cfg in other:
        cfg.seed = 1
    other_eager, other_fast = (H.simulate(cfg) for cfg in other)
    assert other_fast.info["compile"]["how"] == "reused"
    assert not torch.equal(other_eager.metrics["alpha_rms_deg"], eager.metrics["alpha_rms_deg"])
    torch.testing.assert_close(other_fast.metrics["alpha_rms_deg"], other_eager.metrics["alpha_rms_deg"],
                               rtol=1e-8, atol=1e-14)
    # Gains and adaptation gains are tensors the graph reads: other values fly with the same graph, no recompile.
    tuned = [_cfg(c, log_dt=0.0) for c in (False, True)]
    for cfg in tuned:
        cfg.controller.k2, cfg.controller.tau3, cfg.approximator.loop3.gamma_w = 12.0, 0.03, 3.0
    tuned_eager, tuned_fast = (H.simulate(cfg) for cfg in tuned)
    assert tuned_fast.info["compile"]["how"] == "reused"
    assert not torch.equal(tuned_eager.metrics["alpha_rms_deg"], eager.metrics["alpha_rms_deg"])
    torch.testing.assert_close(tuned_fast.metrics["alpha_rms_deg"], tuned_eager.metrics["alpha_rms_deg"],
                               rtol=1e-8, atol=1e-14)
    # A later process (a sweep's next job) loads the compiled period from disk instead of tracing it again.
    script = (
        "import json, torch, hsuav_torch as H\n"
        f"torch.set_num_threads({torch.get_num_threads()})\n"
        "from hsuav_torch.experiment.config import ExperimentConfig\n"
        "cfg = ExperimentConfig(); cfg.seed = 1\n"
        "cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt, cfg.sim.compile = 0.2, 4, 0.0, True\n"
        "cfg.uncertainty.ranges = {'aero': 0.2, 'mass': 0.1, 'inertia': 0.1}\n"
        "r = H.simulate(cfg)\n"
        "print(json.dumps({'how': r.info['compile']['how'], 'alpha': r.metrics['alpha_rms_deg'].tolist()}))\n")
    env = {**os.environ, "HSUAV_COMPILE_CACHE": str(tmp_path)}
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
    loaded = json.loads(done.stdout.strip().splitlines()[-1])
    assert loaded["how"] == "loaded"
    torch.testing.assert_close(torch.tensor(loaded["alpha"], dtype=torch.float64), other_eager.metrics["alpha_rms_deg"],
                               rtol=1e-8, atol=1e-14)


def test_a_compiled_step_loads_under_the_options_it_was_compiled_with(tmp_path, monkeypatch) -> None:
    """Loading builds (or finds in inductor's cache) the step's C++ with the compiler flags its options decide: a
    scalar-only step loaded under the defaults was built again with the vector flags (13-18 s at every first load)."""
    from torch._inductor import config as inductor_config

    from hsuav_torch import _lowering

    seen = {}

    def load(f, f_globals):
        seen["vec_isa_ok"], seen["threads"] = inductor_config.cpp.vec_isa_ok, inductor_config.cpp.threads
        return "step"

    monkeypatch.setattr(torch.compiler, "load_compiled_function", load)
    path = tmp_path / "step.pt2"
    path.write_bytes(b"")
    before = inductor_config.cpp.vec_isa_ok
    assert _lowering._load(path, _lowering.SMALL_BATCH_OPTIONS) == "step"
    assert seen == {"vec_isa_ok": False, "threads": 1}
    assert inductor_config.cpp.vec_isa_ok == before  # the options hold while it loads only


class _TinyStep:
    """A step of the fast path's form, step(carry, x) -> (carry, out), small enough to compile in seconds."""

    def __init__(self, batch: int) -> None:
        self.w = torch.linspace(0.5, 1.5, batch)

    def __call__(self, carry: dict, x: torch.Tensor) -> tuple[dict, dict]:
        y = carry["y"] * self.w + x
        return {"y": y}, {"total": y.sum()}


def test_a_small_batch_compile_leaves_the_next_large_one_vectorised(tmp_path, monkeypatch) -> None:
    """inductor keeps which vector instruction sets the CPU has from the first time it asks: asked during a
    small-batch compile (scalar C++ only), it made a later large-batch compile in the same process scalar too (2.3x
    slower at B = 4096). The large compile now sees the instruction sets a fresh process sees, checked in a thread
    of its own while the step is traced; and both steps return their next carry, the one given left as it was."""
    import threading

    from torch._inductor import cpu_vec_isa

    from hsuav_torch._lowering import SMALL_BATCH, PrecompiledStep

    checked_in: set[str] = set()  # the threads that checked an instruction set
    check_build = cpu_vec_isa.VecISA.check_build
    monkeypatch.setattr(cpu_vec_isa.VecISA, "check_build",
                        lambda self, code: checked_in.add(threading.current_thread().name) or check_build(self, code))

    def forget() -> None:  # every cached check of every ISA class: the state of a fresh process
        cpu_vec_isa.valid_vec_isa_list.cache_clear()
        for isa in {type(i) for i in cpu_vec_isa.supported_vec_isa_list}:
            for cls in isa.__mro__:
                for attr in vars(cls).values():
                    if hasattr(attr, "cache_clear"):
                        attr.cache_clear()

    forget()
    fresh = [str(isa) for isa in cpu_vec_isa.valid_vec_isa_list()]
    forget()  # as in a fresh process: the small compile asks first
    with torch.no_grad():
        small = PrecompiledStep(_TinyStep(2), 2, cache_dir=tmp_path)
        carry = {"y": torch.ones(2)}
        nxt, out = small(carry, torch.ones(2))
        assert nxt is not carry and torch.equal(carry["y"], torch.ones(2)) and float(out["total"]) == 4.0
        large = PrecompiledStep(_TinyStep(SMALL_BATCH), SMALL_BATCH, cache_dir=tmp_path)
        carry = {"y": torch.ones(SMALL_BATCH)}
        nxt, _ = large(carry, torch.ones(SMALL_BATCH))
        assert torch.equal(nxt["y"], torch.linspace(0.5, 1.5, SMALL_BATCH) + 1.0)
        assert torch.equal(carry["y"], torch.ones(SMALL_BATCH))
    assert [str(isa) for isa in cpu_vec_isa.valid_vec_isa_list()] == fresh
    assert "hsuav-vector-isa-check" in checked_in, checked_in


def test_instruction_set_probes_are_remembered() -> None:
    """Checking the CPU's instruction sets again before every compile and load (_forget_vector_isa) loads each set's
    test library in a child process once per process, not every time: a probe's answer is kept by library path."""
    from hsuav_torch import _lowering

    class Probed:
        calls: list[str] = []

        def _probe_load(self, output_path: str) -> bool:
            self.calls.append(output_path)
            return output_path.endswith("ok.so")

    _lowering._remember_probes(Probed)
    _lowering._remember_probes(Probed)  # wrapped once
    answers = [Probed()._probe_load(p) for p in ("/x/ok.so", "/x/bad.so", "/x/ok.so", "/x/bad.so")]
    assert answers == [True, False, True, False] and Probed.calls == ["/x/ok.so", "/x/bad.so"]


def test_shortened_code_generation_answers_as_inductor_does() -> None:
    """The two fixes to inductor's code generation (_shorten_code_generation) change its speed, not its answers: a
    value range tightened by another is their intersection (``&``, what inductor computes), and the dtype rules'
    handler is built once, again when a rule is added, and then answers for every operation."""
    import torch._inductor.lowering  # noqa: F401  (registers the dtype rules, as a compile does)
    from torch._inductor import dtype_propagation, utils
    from torch._inductor.ops_handler import OP_NAMES
    from torch._prims_common import ELEMENTWISE_TYPE_PROMOTION_KIND
    from torch.utils._sympy.value_ranges import ValueRanges

    from hsuav_torch import _lowering

    _lowering._shorten_code_generation()
    _lowering._shorten_code_generation()  # applied once
    assert ValueRanges.tighten.once
    a, b, c = ValueRanges(0.5, 0.5), ValueRanges(-1.0, 2.0), ValueRanges(0.0, 3.0)
    pairs = [(a, a), (a, ValueRanges(0.5, 0.5)), (b, c), (c, b), (b, a), (ValueRanges.unknown(), b),
             (b, ValueRanges.unknown()), (ValueRanges(0, 4), ValueRanges(2, 7))]
    for x, y in pairs:
        assert x.tighten(y) == (x & y), (x, y)
    assert b.tighten(c) == ValueRanges(0.0, 2.0)

    handler = dtype_propagation.DtypePropagationOpsHandler
    first = handler()
    rule = first.add
    assert handler() is first and first.add is rule  # not rebuilt
    assert not OP_NAMES - set(dir(first))
    utils.register_op_dtype_propagation_rules("hsuav_probe_op", ELEMENTWISE_TYPE_PROMOTION_KIND.DEFAULT, None)
    try:
        half = types.SimpleNamespace(dtype=torch.float16)
        assert handler().hsuav_probe_op(half, 2.0) == torch.float16  # rebuilt with the new rule
    finally:
        del utils.op_dtype_propagation_rules["hsuav_probe_op"]
        delattr(first, "hsuav_probe_op")
        handler()


def test_structure_key_ignores_values_and_follows_structure() -> None:
    """The name of a compiled period's file: the same for other seeds, gains, uncertainty ranges and grid points
    (values the graph reads from tensors), another for another approximator, batch size or controller limit."""
    from hsuav_torch import _lowering
    from hsuav_torch.experiment import simulation

    keys = {}

    class Probe(_lowering.PrecompiledStep):
        def __call__(self, *args):
            raise _Key(self.key(args))

    def key(**over) -> str:
        cfg = _cfg(True, 0.01, 0.0)
        for dotted, value in over.items():
            *path, leaf = dotted.split("__")
            node = cfg
            for p in path:
                node = getattr(node, p)
            setattr(node, leaf, value)
        try:
            H.simulate(cfg)
        except _Key as k:
            return k.args[0]
        raise AssertionError("the period was not compiled")

    with pytest.MonkeyPatch.context() as m:
        m.setattr(simulation, "PrecompiledStep", Probe)
        base = key()
        for name, over in {"seed": {"seed": 3}, "gain": {"controller__k2": 12.0},
                           "range": {"uncertainty__ranges": {"aero": 0.1}},
                           "sensor seed": {"faults__sensor_noise": {"alpha": 0.01}, "seed": 5}}.items():
            keys[name] = key(**over)
        assert keys["seed"] == keys["gain"] == keys["range"] == base
        assert keys["sensor seed"] == key(faults__sensor_noise={"alpha": 0.01})
        # another noise amplitude or a zero one is a value too; noise on some channel or none is structure
        assert keys["sensor seed"] == key(faults__sensor_noise={"alpha": 0.0}) == key(faults__sensor_noise={"alpha": 0.5})
        assert keys["sensor seed"] != base
        for over in ({"approximator__loop3__kind": "rbf"}, {"sim__batch_size": 2}, {"controller__mu_max_deg": 20.0},
                     {"sim__approximation_metrics": False}):
            assert key(**over) != base, over


def test_structure_key_of_a_step_defined_in_a_script_or_a_session(tmp_path) -> None:
    """A step whose class lives in ``__main__``: a script's file is digested (two runs of it share the key), a
    session without a file (``python -c``, a notebook) gets a key of its own process (never reused by another)."""
    code = ("import torch\nfrom hsuav_torch._lowering import structure_key\n"
            "class Step:\n    def __init__(self):\n        self.w = torch.zeros(2)\n"
            "    def __call__(self, x):\n        return x + self.w\n"
            "print(structure_key(Step(), (torch.ones(2),), {}))\n")
    script = tmp_path / "step_script.py"
    script.write_text(code)

    def key(*args: str) -> str:
        done = subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout.strip()

    first = key(str(script))
    assert key(str(script)) == first
    assert key("-c", code) != key("-c", code)
    script.write_text(code.replace("x + self.w", "x - self.w"))  # an edit of the script: another key
    assert key(str(script)) != first


class _Key(Exception):
    """Raised with a compiled period's key in place of compiling it."""


def test_logging_does_not_change_the_run() -> None:
    """The period without telemetry outputs (no trajectory logging) flies the same loop as the logged one."""
    from hsuav_torch.sim.metrics import LYAPUNOV_FIT

    logged, unlogged = H.simulate(_cfg(False, 0.1)), H.simulate(_cfg(False, 0.1, 0.0))
    assert all(torch.isnan(unlogged.metrics[k]).all() for k in LYAPUNOV_FIT)  # fitted to logged samples only
    for name, v in logged.metrics.items():
        if name in LYAPUNOV_FIT:
            continue
        torch.testing.assert_close(unlogged.metrics[name], v, rtol=0, atol=0, equal_nan=True, msg=name)


def test_without_logging_only_per_environment_state_is_kept() -> None:
    short, long = H.simulate(_cfg(False, 0.1, 0.0)), H.simulate(_cfg(False, 0.4, 0.0))
    for r in (short, long):
        assert r.signals == {} and r.time.numel() == 0
        assert all(v.shape == (4,) for v in r.metrics.values())
    assert long.info["env_steps"] == 4 * short.info["env_steps"]


# --- the formulations the compiled path traces, checked against the eager ones without compiling -------------

def _take_traced_branches(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make the package take its ``torch.compile`` branches (written-out sums, where-chains, while_loops) in eager
    mode, by patching its one switch, ``hsuav_torch._lowering.compiled``. Not ``torch.compiler.is_compiling``: a
    while_loop run eagerly is traced by dynamo, whose table of tracing-state functions, built once per process
    (``functools.cache``), would then hold the patch instead of ``is_compiling``, and every later compile in that
    process fail ("torch.* op returned non-Tensor", CI of stop 29)."""
    from hsuav_torch import _lowering

    monkeypatch.setattr(_lowering, "compiled", lambda: True)


@pytest.fixture
def compiling(monkeypatch):
    """The package's ``torch.compile`` branches in eager mode (:func:`_take_traced_branches`)."""
    _take_traced_branches(monkeypatch)


def _random_fit_arguments(n: int = 257) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(3)
    u = lambda lo, hi: lo + (hi - lo) * torch.rand(n, generator=g, dtype=torch.float64)  # noqa: E731
    return u(-1.0, 12.0), u(4.0, 24.0), u(-20.0, 20.0), u(-20.0, 20.0), u(-20.0, 20.0)


@pytest.mark.parametrize("wrt", [None, "a", "d_left", "d_right", "d_rudder"])
def test_written_out_fits_equal_the_monomial_table(wrt, monkeypatch) -> None:
    from hsuav_torch.vehicle import aero

    args = _random_fit_arguments()
    dense = aero.evaluate_fits(*args, wrt=wrt)
    _take_traced_branches(monkeypatch)
    written = aero.evaluate_fits(*args, wrt=wrt)
    for name, v in dense.items():
        torch.testing.assert_close(written[name], v, rtol=1e-12, atol=1e-14, msg=name)  # sums of terms up to ~1


def test_atmosphere_where_chain_equals_the_table_lookup(monkeypatch) -> None:
    from hsuav_torch.vehicle.atmosphere import atmosphere

    # Layer boundaries (geopotential 11, 20, 32, 47, 51, 71 km) and the 0.5 km steps of M/M0 are hit exactly.
    h = torch.cat((torch.linspace(-5_000.0, 86_000.0, 9_101, dtype=torch.float64),
                   torch.tensor([11_019.0, 20_063.0, 32_162.0, 47_350.0, 51_413.0, 71_802.0, 80_500.0, 85_500.0],
                                dtype=torch.float64)))
    ref = atmosphere(h)
    _take_traced_branches(monkeypatch)
    out = atmosphere(h, check=False)
    for k in ref:
        torch.testing.assert_close(out[k], ref[k], rtol=1e-14, atol=0.0, msg=k)


def test_small_sum_written_out_equals_sum(compiling: None) -> None:
    from hsuav_torch._lowering import small_sum

    t = torch.randn(5, 4, 8, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    for dim in (1, 2, -1):
        torch.testing.assert_close(small_sum(t, dim), t.sum(dim))
        torch.testing.assert_close(small_sum(t, dim, keepdim=True), t.sum(dim, keepdim=True))


def test_a_repeated_body_runs_as_a_loop_when_traced(monkeypatch) -> None:
    """_lowering.repeat: traced (by dynamo, run by its eager backend), it makes one while_loop (the body held once)
    that runs the body n times, with pick's constants of each iteration, returning what the Python loop returns;
    an input that is a view of another tensor enters it as a copy."""
    from hsuav_torch._lowering import pick, repeat

    hop = importlib.import_module("torch._higher_order_ops.while_loop")  # the module (the package's name is the op)
    loops, while_loop = [], hop.while_loop
    monkeypatch.setattr(hop, "while_loop", lambda *a: loops.append(a) or while_loop(*a))

    def body(i, carry, scale):
        x, total = carry
        return x * pick(i, (2.0, 3.0, 3.0, 0.5)) * scale, total + x

    x0 = torch.linspace(1.0, 2.0, 5, dtype=torch.float64)
    before = x0.clone()
    scale = torch.ones(2, 5, dtype=torch.float64)
    run = torch.compile(lambda x0, scale: repeat(body, (x0, torch.zeros_like(x0)), 4, scale[0]), backend="eager",
                        fullgraph=True)
    with torch.no_grad():
        x, total = run(x0, scale)
    assert len(loops) == 1
    torch.testing.assert_close(x, x0 * 9.0, rtol=1e-15, atol=0.0)
    torch.testing.assert_close(total, x0 * (1.0 + 2.0 + 6.0 + 18.0), rtol=1e-15, atol=0.0)
    assert x.dtype == torch.float64 and torch.equal(x0, before)  # the initial carry is not written


@pytest.mark.parametrize("activation,modification,normalize", [("sigmoid", "sigma", False), ("tanh", "e", True)])
def test_mlp_laws_lowered_equal_the_eager_ones(activation, modification, normalize, monkeypatch) -> None:
    """N, the robust term and one adaptation step (with frozen environments) with the lowerings a compiled period
    takes (sums written out) on batch-last weights, against the eager forms."""
    from hsuav_torch.approximators import MLP
    from hsuav_torch._lowering import SMALL_BATCH

    B, g = SMALL_BATCH, torch.Generator().manual_seed(4)  # batch-last weights from SMALL_BATCH environments on
    X, z = torch.randn(B, 4, dtype=torch.float64, generator=g), torch.randn(B, 3, dtype=torch.float64, generator=g)
    active = torch.rand(B, generator=g) > 0.3
    results = []
    for patched in (False, True):
        if patched:
            _take_traced_branches(monkeypatch)
        net = MLP(4, 3, B, hidden=5, activation=activation, modification=modification, normalize=normalize, seed=2)
        net.W.copy_(0.3 * torch.randn(net.W.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(5)))
        w0 = net.W.clone()
        n, r = net(X), net.robust(net.adapted(), X, z)
        net.adapt(X, z, 0.002, active)
        results.append((n, r, net.W.clone(), net.V.clone()))
    for eager, written in zip(*results):
        torch.testing.assert_close(written, eager, rtol=1e-13, atol=1e-15)
    moved = (results[1][2] != w0).flatten(1).any(1)
    assert torch.equal(moved, active)  # adapted where active, frozen elsewhere


@pytest.mark.parametrize("extra,inputs", [(0, "batch_last"), (3, "batch_last"), (0, "rows")])
def test_compiled_mlp_laws_update_the_batch_last_weights(tmp_path, extra: int, inputs: str) -> None:
    """Compiled at SMALL_BATCH environments (batch-last weights), N + robust term and the laws (a step carrying the
    weights) give the same weights as the eager laws, period after period, returned in the batch-last layout of the
    weights they were given (float64). X and z stored as the controller passes them (B innermost, stack_columns) and,
    as a user may pass them, row by row. Also at SMALL_BATCH + 3, whose last 3 environments the vectorised kernels
    leave to their scalar tail loops (INDUCTOR_OPTIONS)."""
    from hsuav_torch.approximators import MLP
    from hsuav_torch._lowering import SMALL_BATCH, PrecompiledStep, stack_columns

    def draw(n: int) -> torch.Tensor:
        t = torch.randn(n, B, dtype=torch.float64, generator=g)
        return stack_columns(t.unbind(0)) if inputs == "batch_last" else t.T.contiguous()

    B, g = SMALL_BATCH + extra, torch.Generator().manual_seed(6)
    eager, fast = (MLP(4, 3, B, hidden=5, seed=2) for _ in range(2))
    active = torch.rand(B, generator=g) > 0.3

    def period(net: MLP, weights: dict, X: torch.Tensor, z: torch.Tensor) -> tuple[dict, torch.Tensor]:
        out = net.output(weights, X) + net.robust(weights, X, z)
        return net.law(weights, X, z, 0.002, active), out

    compiled = PrecompiledStep(functools.partial(period, fast), B, cache_dir=tmp_path)
    carry, weights = fast.adapted(), eager.adapted()
    with torch.no_grad():
        for _ in range(3):
            X, z = draw(4), draw(3)
            carry, out = compiled(carry, X, z)
            weights, expected = period(eager, weights, X, z)
            torch.testing.assert_close(out, expected, rtol=1e-12, atol=1e-14)
            for name in ("W", "V"):
                torch.testing.assert_close(carry[name], weights[name], rtol=1e-12, atol=1e-14)
                assert carry[name].permute(1, 2, 0).is_contiguous(), name  # B innermost, as given
    assert weights["W"].abs().amax() > 0


@pytest.mark.parametrize("batch", [3, 256])
def test_approximator_inputs_are_stored_like_the_weights(batch: int) -> None:
    """The controller's approximator inputs X and errors z (each step's) are [B, n] tensors with B innermost in memory
    from SMALL_BATCH environments on, as the MLP's weights, and row by row below it: combined with batch-last weights,
    inputs stored row by row made the compiled laws scalar loops that read them with a stride of n (B = 4096: 2.80
    against 1.98 ms per period: docs/performance.md, "Why the fast path is built as it is")."""
    from hsuav_torch._lowering import SMALL_BATCH
    from hsuav_torch.experiment.plan import resolve
    from hsuav_torch.experiment.simulation import as_experiment_config, build, controller_period

    assert SMALL_BATCH == 256
    cfg = ExperimentConfig()
    cfg.sim.batch_size, cfg.sim.log_dt = batch, 0.0
    cfg = as_experiment_config(cfg)
    plan = resolve(cfg)
    _, plant, ctrl, scenario, tr = build(plan)
    period, carry, table = controller_period(plan, plant, ctrl, tr, 1)
    with torch.inference_mode():
        tel = period.control(carry, period.inputs(carry, 0.0, table[0]))["tel"]
    for name in ("X2", "X3", "z2", "z3"):
        n = getattr(tel, name).shape[1]
        assert getattr(tel, name).shape == (batch, n)
        assert getattr(tel, name).stride() == ((1, batch) if batch >= SMALL_BATCH else (n, 1)), name
    x = carry.s.vehicle  # no sensor faults: the controller measures the state itself
    torch.testing.assert_close(tel.z3, torch.stack((x.p, x.q, x.r), -1) - tel.x3d, rtol=0, atol=0)


def test_mlp_weights_are_stored_batch_last_for_large_batches() -> None:
    """From SMALL_BATCH environments on, the weights are stored with B innermost (what the compiled laws vectorise
    along); below it they are contiguous [B, ...] tensors."""
    from hsuav_torch.approximators import MLP
    from hsuav_torch._lowering import SMALL_BATCH

    large, small = MLP(4, 3, SMALL_BATCH, hidden=5), MLP(4, 3, 7, hidden=5)
    assert large.W.shape == (SMALL_BATCH, 5, 3) and large.W.permute(1, 2, 0).is_contiguous()
    assert large.V.shape == (SMALL_BATCH, 5, 5) and large.V.permute(1, 2, 0).is_contiguous()
    assert small.W.is_contiguous() and small.V.is_contiguous()
    for net in (large, small):
        assert torch.equal(net.V[3], net.V_init) and torch.equal(net.W, torch.zeros_like(net.W))
        assert net.V.untyped_storage().data_ptr() != net.V_init.untyped_storage().data_ptr()


def test_closed_form_3x3_solve_matches_lapack_and_zeroes_singular_systems() -> None:
    from hsuav_torch.control.dsc import solve3 as solve3_entries

    def solve3(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        entries = tuple(r.unbind(-1) for r in a.unbind(-2))  # a[:, i, j] as entries[i][j]
        return torch.stack(solve3_entries(entries, b.unbind(-1)), -1)

    g = torch.Generator().manual_seed(1)
    a = torch.randn(64, 3, 3, dtype=torch.float64, generator=g)
    b = torch.randn(64, 3, dtype=torch.float64, generator=g)
    torch.testing.assert_close(solve3(a, b), torch.linalg.solve(a, b), rtol=1e-9, atol=1e-12)
    a[0, 2] = a[0, 0] + a[0, 1]  # rank 2 exactly
    a[1, 1] = 0.0 * a[1, 1]
    a[1, :, 0] = 0.0  # a zero column
    a[2, 0, 0] = float("nan")
    x = solve3(a, b)
    assert torch.equal(x[1], torch.zeros(3, dtype=torch.float64)) and torch.equal(x[2], torch.zeros(3, dtype=torch.float64))
    assert torch.isfinite(x).all()


def test_controller_step_in_its_compiled_formulation_equals_eager(monkeypatch) -> None:
    """The whole controller step with every compile-time branch taken, against the eager step, float64."""
    from hsuav_torch.experiment.plan import resolve
    from hsuav_torch.experiment.simulation import as_experiment_config, build
    from hsuav_torch.sim.closed_loop import command_table, commands_from_row

    cfg = _cfg(False)
    cfg.sim.batch_size = 8
    cfg = as_experiment_config(cfg)
    outs = []
    for patched in (False, True):
        if patched:
            _take_traced_branches(monkeypatch)
        vehicle, plant, ctrl, scenario, tr = build(resolve(cfg))
        x0 = tr.x.expand(8, 12).contiguous() + 1e-3 * torch.randn(8, 12, dtype=torch.float64,
                                                                   generator=torch.Generator().manual_seed(2))
        u0 = tr.u.expand(8, 4).contiguous()
        state = ctrl.initial_state(x0, u0)
        names, table = command_table(scenario, tr, [3.0], x0)
        cmd = commands_from_row(names, table[0], scenario.mode, 8)
        with torch.no_grad():
            s = plant.initial_state(x0, u0)
            for _ in range(3):
                x, u = plant.split(s)
                state, uc, tel = ctrl.step(state, x, u, cmd)
                s, outside = plant.advance(s, uc, cfg.sim.dt)
        outs.append((s, uc, tel.N3, state.weights["loop3"]["W"], state.weights["loop3"]["V"]))
    for eager, written in zip(*outs):
        torch.testing.assert_close(written, eager, rtol=1e-11, atol=1e-14)


@pytest.mark.parametrize("traced", [False, True], ids=["eager", "while_loop"])
def test_plant_rk4_over_named_state_equals_a_written_out_rk4(traced) -> None:
    """The plant's RK4 over its named state (its four stages as a loop: a Python loop eagerly, a while_loop when
    traced by dynamo and run by its eager backend) against the classical RK4 written out over the stacked [B, 17]
    state, with a stuck rudder and a weakened elevon; and the fit-range flags."""
    from hsuav_torch.sim.faults import FaultSpec
    from hsuav_torch.sim.faults import Faults
    from hsuav_torch.sim.plant import ActuatedPlant, PlantState

    B, g = 64, torch.Generator().manual_seed(3)
    tr = H.trim(H.WingedCone())
    faults = Faults(FaultSpec(onset_time=0.0, effectiveness={"left": 0.6}, stuck_surface="rudder"), B,
                    torch.float64, torch.device("cpu"), seed=0)
    vehicle = H.WingedCone(batch_size=B, uncertainty={"aero": 0.2, "mass": 0.1}, seed=4)
    plant = ActuatedPlant(vehicle, faults=faults)
    x = tr.x.expand(B, 12) + 1e-2 * torch.randn(B, 12, dtype=torch.float64, generator=g)
    u = tr.u.expand(B, 4) + 0.2 * torch.randn(B, 4, dtype=torch.float64, generator=g)  # some beyond 20 deg
    s = plant.initial_state(x, u)
    inputs = faults.inputs(0.0, s.actuators[:3])
    assert inputs.stuck.any() and not inputs.stuck.all()
    uc = H.named(H.ControlInput, u + 0.05 * torch.randn(B, 4, dtype=torch.float64, generator=g))
    flat = lambda p: torch.cat((H.stacked(p.vehicle), H.stacked(p.actuators)), -1)  # noqa: E731
    f = lambda y: flat(plant.derivatives(PlantState(H.named(H.VehicleState, y[:, :12]),  # noqa: E731
                                                    H.named(H.ActuatorState, y[:, 12:])), uc, inputs))
    y, dt = flat(s), 0.002
    k1 = f(y)
    k2 = f(y + 0.5 * dt * k1)
    k3 = f(y + 0.5 * dt * k2)
    k4 = f(y + dt * k3)
    expected = y + dt / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
    advance = torch.compile(plant.advance, backend="eager", fullgraph=True) if traced else plant.advance
    with torch.no_grad():  # as a compiled period runs
        stepped, outside = advance(s, uc, dt, inputs)
    torch.testing.assert_close(flat(stepped), expected, rtol=1e-13, atol=1e-13)
    assert outside.any() and not outside.all()
    assert torch.equal(outside, vehicle.outside_fit_range(x, plant.actuators.output(H.stacked(s.actuators))))


def test_compile_time_branches_live_in_the_lowering_module() -> None:
    """One switch (hsuav_torch._lowering.compiled): no other module tests whether it is being traced."""
    from pathlib import Path

    root = Path(H.__file__).parent
    found = sorted(str(p.relative_to(root)) for p in root.rglob("*.py")
                   if p.name != "_lowering.py" and "is_compiling" in p.read_text())
    assert found == []


_TRACED_BRANCHES_THEN_COMPILE = """
import sys
import pytest, torch
sys.path.insert(0, sys.argv[1])
from test_fast_path import _take_traced_branches
from hsuav_torch._lowering import repeat, segment_lookup

with pytest.MonkeyPatch.context() as mp:
    _take_traced_branches(mp)
    (c,) = repeat(lambda i, c: (torch.add(c[0], 1.0),), (torch.zeros(3),), 3)  # a while_loop, traced by dynamo
    assert c.tolist() == [3.0, 3.0, 3.0]
f = torch.compile(lambda x: segment_lookup(x, (1.0,), (0.0, 2.0))[0], fullgraph=True, backend="eager")
assert f(torch.tensor([0.5, 1.5])).tolist() == [0.0, 2.0]
"""


def test_taking_the_traced_branches_eagerly_leaves_later_compiles_working() -> None:
    """A process whose first dynamo trace runs with the traced branches taken eagerly (a test's while_loop) still
    compiles afterwards (in a fresh process: dynamo builds its tables once per process). With the patch on
    ``torch.compiler.is_compiling`` instead, the compile fails."""
    tests = os.path.dirname(os.path.abspath(__file__))
    run = subprocess.run([sys.executable, "-c", _TRACED_BRANCHES_THEN_COMPILE, tests], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]


@pytest.mark.parametrize("batch", [1, 3])
def test_period_inputs_and_outputs_keep_one_layout(batch: int) -> None:
    """Every [B] component of the carry a period starts from (plant, controller, metrics) and of the one it returns is
    a tensor [B] with unit stride, and no two of the initial carry's share storage: the compiled period's tensor
    guards check strides (a column view, stride = its row's length, also at B = 1 where it counts as contiguous, would
    make the second compiled period refuse to run), and it writes its next carry into the one it is given."""
    from torch.utils import _pytree as pytree

    from hsuav_torch.experiment.plan import resolve
    from hsuav_torch.experiment.simulation import as_experiment_config, build, controller_period

    cfg = ExperimentConfig()
    cfg.sim.batch_size, cfg.sim.log_dt = batch, 0.0
    cfg = as_experiment_config(cfg)
    plan = resolve(cfg)
    _, plant, ctrl, scenario, tr = build(plan)
    period, carry, table = controller_period(plan, plant, ctrl, tr, 2, outputs="state")
    with torch.inference_mode():
        nxt, _ = period(carry, period.inputs(carry, 0.0, table[0]))
    storages = {t.untyped_storage().data_ptr() for t in pytree.tree_leaves(carry)}
    assert len(storages) == len(pytree.tree_leaves(carry))
    for leaves in (carry.s, carry.u_prev, carry.controller[:-2], carry.metrics, carry.exits, period.u_trim, nxt.s,
                   nxt.u_prev, nxt.controller[:-2], nxt.metrics):
        for t in pytree.tree_leaves(leaves):
            assert t.shape == (batch,) and t.stride() == (1,)


@pytest.mark.parametrize("scenario", ["manoeuvre", "paper"])
def test_the_period_is_a_pure_function_of_its_carry(scenario: str) -> None:
    """period(carry, row) -> (carry, out) changes neither the carry it is given nor any module's buffers (the
    approximators' weights adapt in the carry it returns), and the same carry gives the same next carry: what lets
    it be compiled from the outside, from the first period on, and differentiated or linearised as a map."""
    from torch.utils import _pytree as pytree

    from hsuav_torch.experiment.plan import resolve
    from hsuav_torch.experiment.simulation import as_experiment_config, build, controller_period

    cfg = ExperimentConfig()
    cfg.sim.batch_size, cfg.scenario.name = 3, scenario
    cfg.uncertainty.ranges = {"aero": 0.2}
    cfg = as_experiment_config(cfg)
    plan = resolve(cfg)
    _, plant, ctrl, scen, tr = build(plan)
    period, carry, table = controller_period(plan, plant, ctrl, tr, 3)
    with torch.inference_mode():
        carry, _ = period(carry, period.inputs(carry, 0.0, table[0]))  # past the first period: the filters hold a state
        before = pytree.tree_map(torch.clone, carry)
        buffers = {k: v.clone() for k, v in ctrl.state_dict().items()}
        inputs = period.inputs(carry, cfg.controller.dt, table[1])
        first, out = period(carry, inputs)
        second, _ = period(carry, inputs)
    same = functools.partial(torch.testing.assert_close, rtol=0, atol=0, equal_nan=True)
    for a, b in zip(pytree.tree_leaves(carry), pytree.tree_leaves(before)):
        same(a, b)  # the carry given is left as it was
    for k, v in ctrl.state_dict().items():
        same(v, buffers[k], msg=k)
    for a, b in zip(pytree.tree_leaves(first), pytree.tree_leaves(second)):
        same(a, b)
    moved = [not torch.equal(first.controller.weights[loop][k], w) for loop in ("loop2", "loop3")
             for k, w in carry.controller.weights[loop].items()]
    assert moved and all(moved)  # every adapted tensor of steps 2 and 3 adapted, in the returned carry only
    assert not torch.equal(first.s.vehicle.q, carry.s.vehicle.q) and torch.equal(out["x"].q, carry.s.vehicle.q)


def test_structured_errors_in_the_compiled_formulation_equal_eager(monkeypatch) -> None:
    """The plant's derivatives with every structured error term (uncertainty=structured's amplitudes, x 4 so that
    each term acts visibly) with the compile-time branches taken, against the eager ones; the terms change them.
    (A compiled run with them, experiment=envelope at B = 2, equalled the eager one to 1e-13 in x.)"""
    from hsuav_torch.vehicle.uncertainty import STRUCTURED_ERRORS

    B, g = 16, torch.Generator().manual_seed(5)
    errors = {"dCm_alpha": 0.08, "dCm_alpha2": 1.2, "dCm_bump": 1.2e-3, "dCm_q": 0.4, "dCl_beta": 0.04,
              "dCn_beta": 0.08, "dCn_r": 0.8, "control_loss": 0.6}
    assert set(errors) == set(STRUCTURED_ERRORS)
    plant = H.WingedCone("takeoff", B, H.UncertaintySpec({"x_cg": 0.1}, errors=errors), seed=3)
    tr = H.trim(plant.nominal(1))
    x = H.named(H.VehicleState, tr.x.expand(B, 12) + 1e-2 * torch.randn(B, 12, dtype=torch.float64, generator=g))
    u = H.named(H.ControlInput, tr.u.expand(B, 4) + 0.05 * torch.randn(B, 4, dtype=torch.float64, generator=g))
    eager = H.stacked(plant.derivatives(x, u))
    _take_traced_branches(monkeypatch)
    written = H.stacked(plant.derivatives(x, u))
    torch.testing.assert_close(written, eager, rtol=1e-10, atol=1e-12)  # sums in another order: 1e-11 relative
    plain = H.stacked(H.WingedCone("takeoff", B, H.UncertaintySpec({"x_cg": 0.1}), seed=3).derivatives(x, u))
    assert (written - plain)[:, 9:].abs().amax(0).min() > 0  # p, q, r rates: every environment's errors act


def test_auto_compiles_when_the_period_is_on_disk_or_the_eager_run_is_long() -> None:
    """sim.compile=auto: compiled from period 0 when a compiled period of the structure exists; else eager until
    AUTO_DECIDE_AT, then compiled only if the rest of the run would take longer eagerly than a compile."""
    from hsuav_torch.experiment.simulation import AUTO_DECIDE_AT, _fast_path_pays

    class Fast:
        cold_compile_s = 75.0

        def __init__(self, on_disk: bool) -> None:
            self.stored = on_disk

        def on_disk(self, args) -> bool:
            return self.stored

    n = 100_000
    slow = 2 * Fast.cold_compile_s / n  # s per eager period: the run would take twice a compile
    assert _fast_path_pays("auto", Fast(True), (), 0, n, 0.0)
    assert not _fast_path_pays("auto", Fast(False), (), 0, n, slow)
    assert _fast_path_pays("auto", Fast(False), (), AUTO_DECIDE_AT, n, slow)
    assert not _fast_path_pays("auto", Fast(False), (), AUTO_DECIDE_AT, n, slow / 4)
    assert _fast_path_pays("always", Fast(False), (), 0, n, 0.0)


@pytest.mark.parametrize("value, mode", [("auto", "auto"), (True, "always"), ("True", "always"), ("false", "never"),
                                         (False, "never"), ("never", "never")])
def test_compile_mode_reads_bools_and_names(value, mode) -> None:
    from hsuav_torch.experiment.validation import compile_mode

    assert compile_mode(value) == mode


def test_a_bad_compile_mode_names_the_key() -> None:
    from hsuav_torch.errors import ConfigError

    cfg = _cfg(False)
    cfg.sim.compile = "sometimes"
    with pytest.raises(ConfigError, match="sim.compile"):
        H.simulate(cfg)


def test_guards_are_checked_unless_a_call_follows_the_last(tmp_path) -> None:
    """A compiled step checks its guards in full on every call except one that follows the previous call (its carry
    the carry that call returned, its other arguments of the layouts last checked, a returned carry checked once):
    a carry the host rebuilt is checked, and one, or an input, of another layout raises instead of running."""
    from hsuav_torch._lowering import PrecompiledStep

    step, x = _TinyStep(4), torch.linspace(-1.0, 1.0, 4)
    run = PrecompiledStep(step, 4, cache_dir=tmp_path)
    carry, y = {"y": torch.zeros(4)}, torch.zeros(4)
    with torch.no_grad():
        for _ in range(5):
            carry, out = run(carry, x)
            y = y * step.w + x
        torch.testing.assert_close(carry["y"], y)
        assert run.checks == 2  # the first call, and the first with a carry the step returned
        carry, _ = run({"y": carry["y"].clone()}, x)  # a carry the host rebuilt
        assert run.checks == 3
        carry, _ = run(carry, x[:4])  # a view of the same layout: follows
        assert run.checks == 3
        with pytest.raises(RuntimeError, match="does not fit this call"):
            run(carry, x.double())
        with pytest.raises(RuntimeError, match="does not fit this call"):
            run({"y": torch.zeros(8)[::2]}, x)


