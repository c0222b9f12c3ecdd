"""Divergence isolation, reproducibility and interruption."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

import hsuav_torch as H
from hsuav_torch.experiment.config import ExperimentConfig

ROOT = Path(__file__).resolve().parents[1]


def _cfg(overrides: dict | None = None, duration: float = 3.0) -> ExperimentConfig:
    cfg = ExperimentConfig()
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt = duration, 6, 0.05
    cfg.uncertainty.ranges = {"aero": 0.2, "mass": 0.1, "inertia": 0.1}
    cfg.uncertainty.overrides = overrides or {}
    return cfg


def test_diverging_environments_are_isolated() -> None:
    # Environments 1 and 4 keep 2 % of their pitch control power: statically unstable, they depart.
    with pytest.warns(RuntimeWarning, match=r"validity range of the aerodynamic fits .* environments \[[14]"):
        bad = H.simulate(_cfg({"1": {"Cm_control": 0.02}, "4": {"Cm_control": 0.02}}))
    good = simulate_quiet(_cfg())
    div = bad.metrics["diverged"].bool()
    assert div.tolist() == [False, True, False, False, True, False]
    # They leave the aerodynamic fits' range on the way out (counted per environment by the period), the others not.
    assert (bad.info["fit_range_exit_steps"] > 0).tolist() == div.tolist()
    assert not good.info["fit_range_exit_steps"].any()
    assert not good.metrics["diverged"].bool().any()
    keep = ~div
    for name, v in bad.metrics.items():
        if name in ("diverged", "divergence_time_s"):
            continue
        torch.testing.assert_close(v[keep], good.metrics[name][keep], rtol=1e-12, atol=0.0, equal_nan=True, msg=name)
    recs = {r["env"]: r for r in bad.info["divergences"]}
    assert set(recs) == {1, 4}
    for env in (1, 4):
        assert 0 < recs[env]["time_s"] <= 3.0 and recs[env]["reason"] and "alpha" in recs[env]["state"]
        assert torch.isfinite(bad.metrics["alpha_rms_deg"][env])
    # The frozen environments keep their last state; the others went on to the end.
    x = bad.signal("x")
    assert torch.equal(x[-1, 1], x[-2, 1]) and not torch.equal(x[-1, 0], x[-2, 0])


def simulate_quiet(cfg: ExperimentConfig) -> H.SimResult:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return H.simulate(cfg)


def test_same_config_and_seed_give_bit_identical_metrics() -> None:
    a, b = H.simulate(_cfg(duration=1.0)), H.simulate(_cfg(duration=1.0))
    for name in a.metrics:
        assert torch.equal(a.metrics[name].nan_to_num(-1.0), b.metrics[name].nan_to_num(-1.0)), name
    c = H.simulate(_seeded(1))
    assert not torch.equal(a.metrics["alpha_rms_deg"], c.metrics["alpha_rms_deg"])


def _seeded(seed: int) -> ExperimentConfig:
    cfg = _cfg(duration=1.0)
    cfg.seed = seed
    return cfg


def _start_long_run(out: Path, settle: float) -> subprocess.Popen:
    """A 600 s run of the app writing to ``out``, ``settle`` s (wall) after it started simulating."""
    # Eager: with sim.compile=auto a 600 s run compiles its period first, and a first signal then waits for the compile
    # to end (a second interrupts at once); this tests the interrupted simulation.
    proc = subprocess.Popen([sys.executable, "-m", "hsuav_torch.run", "sim.duration=600", "sim.progress=false",
                             "sim.compile=false", f"hydra.run.dir={out}"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out / "config_resolved.json").exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(settle)  # some simulated time
    return proc


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_run_writes_partial_outputs(tmp_path: Path, sig: int) -> None:
    proc = _start_long_run(tmp_path, settle=4.0)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + sig  # 130 for SIGINT, 143 for SIGTERM, as a process killed by the signal
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["partial"] is True and 0 < m["t_end_s"] < 600
    assert (tmp_path / "figures" / "fig3_alpha.png").exists()
    assert list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))


@pytest.mark.slow
def test_a_second_interrupt_while_writing_leaves_valid_files(tmp_path: Path) -> None:
    """Ctrl-C, then Ctrl-C again as soon as metrics.json is there (while the figures are written): the run exits
    130 with a complete metrics.json and only complete figures, no temporary file."""
    import matplotlib.pyplot as plt

    proc = _start_long_run(tmp_path, settle=2.0)
    proc.send_signal(signal.SIGINT)
    deadline = time.time() + 120
    while not (tmp_path / "metrics.json").exists() and time.time() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err[-2000:]
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["partial"] is True and m["interrupted"] is True
    assert not list(tmp_path.rglob("*.tmp-*"))
    for png in (tmp_path / "figures").glob("*.png"):
        assert plt.imread(str(png)).size > 0, png


def test_draws_depend_on_seed_and_environment_index_only() -> None:
    """Environment i is the same vehicle in a batch of 1, 4 or 32, alone (env_ids=[i]) and in float32."""
    from hsuav_torch.vehicle.uncertainty import UNCERTAIN_NAMES, sample_multipliers

    for dist in ("uniform", "normal"):
        spec = H.UncertaintySpec({"aero": 0.2, "mass": 0.1, "inertia": 0.1, "thrust": 0.05}, dist)
        one, four, many = (sample_multipliers(spec, b, 7) for b in (1, 4, 32))
        alone = sample_multipliers(spec, 1, 7, env_ids=[24])
        f32 = sample_multipliers(spec, 32, 7, dtype=torch.float32)
        for n in UNCERTAIN_NAMES:
            assert one[n][0] == four[n][0] == many[n][0] and torch.equal(four[n], many[n][:4]), n
            assert alone[n][0] == many[n][24], n
            assert f32[n][24] == many[n][24].float(), n
        assert len({float(many["mass"][i]) for i in range(32)}) == 32  # the environments differ
        other = sample_multipliers(H.UncertaintySpec({"aero": 0.2}, dist), 32, 7)
        assert torch.equal(other["CL_basic"], many["CL_basic"])  # a name's draw ignores the other names' ranges
        assert not torch.equal(sample_multipliers(spec, 32, 8)["mass"], many["mass"])


def test_a_diverged_environment_reruns_alone_from_its_record() -> None:
    """The divergence record stores the multipliers and the overrides (sim.env_ids=[i] sim.batch_size=1) that fly that
    vehicle alone: it diverges again at the same time, for the same reason, from the same state."""
    bad = {"1": {"Cm_control": 0.02}, "4": {"Cm_control": 0.02}}
    batch = simulate_quiet(_cfg(bad))
    rec = {r["env"]: r for r in batch.info["divergences"]}[4]
    assert rec["rerun"] == "sim.env_ids=[4] sim.batch_size=1"
    assert rec["multipliers"]["Cm_control"] == 0.02 and set(rec["multipliers"]) == set(batch.info["divergences"][0][
        "multipliers"])
    cfg = _cfg(bad)
    cfg.sim.env_ids, cfg.sim.batch_size = [4], 1
    alone = simulate_quiet(cfg)
    [again] = alone.info["divergences"]
    assert again["env"] == 4 and again["time_s"] == rec["time_s"] and again["reason"] == rec["reason"]
    assert again["multipliers"] == rec["multipliers"]
    for k, v in rec["state"].items():
        assert again["state"][k] == pytest.approx(v, rel=1e-9, abs=1e-12), k


@pytest.mark.parametrize("override, key", [({"batch_size": 10**9, "log_dt": 0.0}, "sim.batch_size"),
                                           ({"duration": 1e9}, "sim.log_dt"),
                                           ({"batch_size": 10**7}, "sim.log_dt")])
def test_a_run_that_cannot_fit_is_refused_before_allocating(override: dict, key: str) -> None:
    cfg = ExperimentConfig()
    for k, v in override.items():
        setattr(cfg.sim, k, v)
    with pytest.raises(H.ConfigError, match="fits the host memory: it needs") as err:
        H.simulate(cfg)
    assert err.value.key == key


def test_an_oversized_approximator_is_named() -> None:
    from hsuav_torch.experiment.budget import check_memory
    from hsuav_torch.experiment.plan import resolve

    cfg = ExperimentConfig()
    cfg.sim.log_dt = 0.0
    cfg.approximator.loop2.kind, cfg.approximator.loop2.centres_per_dim = "rbf", 500
    with pytest.raises(H.ConfigError, match="largest part is approximator loop2") as err:
        check_memory(resolve(cfg), available={"host": 8 * 2**30, "device": 8 * 2**30})
    assert err.value.key == "approximator.loop2.centres_per_dim" and err.value.value == 500
    cfg.approximator.loop2.centres_per_dim = 3
    parts = check_memory(resolve(cfg), available={"host": 8 * 2**30, "device": 8 * 2**30})
    assert parts["approximator loop2"][1] == 27 * 3 * 4 * 8  # W [27, 3] per environment, 4x for the temporaries


def test_commands_of_a_long_run_are_streamed_and_checked(monkeypatch) -> None:
    """A run of 10^12 controller periods starts at once (nothing is tabulated up front); a command outside the flight
    envelope beyond the periods checked at start-up is refused when the run reaches it, with the key named."""
    from hsuav_torch.experiment.plan import resolve
    from hsuav_torch.experiment.simulation import as_experiment_config, build, command_limits
    from hsuav_torch.sim.closed_loop import CommandStream
    from hsuav_torch.sim.scenarios import get_scenario

    cfg = as_experiment_config(ExperimentConfig())
    _, _, _, scenario, tr = build(resolve(cfg))
    like = torch.zeros(1, dtype=torch.float64)
    stream = CommandStream(scenario, tr, cfg.controller.dt, 10**12, like, command_limits(cfg.controller), cfg.scenario.params, chunk=64, check_periods=128)
    late = 10**12 - 1
    assert stream[late].shape == (len(stream.names),) and torch.equal(stream[5], stream[5])
    evaluated = []
    real = CommandStream._evaluate
    monkeypatch.setattr(CommandStream, "_evaluate", lambda self, i: evaluated.append(i) or real(self, i))
    exact = CommandStream(scenario, tr, cfg.controller.dt, 128, like, command_limits(cfg.controller), cfg.scenario.params, chunk=64, check_periods=1024)  # a whole number of chunks
    assert [exact[k].shape for k in range(128)] == [(len(exact.names),)] * 128
    assert evaluated == [0, 1]  # checked at start-up, read by the run without evaluating again
    monkeypatch.undo()
    cfg.scenario.params = {"alpha_steps_deg": [[1.0, 0.25], [5.0, 3.0]]}  # +3 deg at 5 s: beyond the trimmable range
    scenario = get_scenario("manoeuvre", cfg.scenario.params)
    stream = CommandStream(scenario, tr, cfg.controller.dt, 10**6, like, command_limits(cfg.controller), cfg.scenario.params, chunk=64, check_periods=128)  # 0.26 s checked: fine
    with pytest.raises(H.ConfigError, match=r"alpha_c = .* at t = 5\.000 s") as err:
        for k in range(3000):  # period by period, as the run reads it
            stream[k]
    assert k == 2496  # the first period of the chunk of 64 holding t = 5 s (period 2500)
    assert err.value.key == "scenario.params"


def test_a_stop_request_ends_the_run_after_the_current_period() -> None:
    """What the SIGINT/SIGTERM handlers of the app do: a set stop event (here before the run starts) ends the run
    after its first controller period, partial, with the sample that was logged."""
    import threading

    stop = threading.Event()
    stop.set()
    cfg = _cfg(duration=3.0)
    cfg.sim.log_dt = 0.002
    r = H.simulate(cfg, stop=stop)
    assert r.partial and r.info["interrupted"] and r.info["controller_steps"] == 1
    assert r.info["t_end_s"] == pytest.approx(cfg.controller.dt) and r.time.numel() == 1


def test_envelope_is_configurable() -> None:
    cfg = _cfg(duration=3.0)
    cfg.sim.envelope.alpha_max_deg = 1.3  # the manoeuvre's +0.25 deg step at 2 s crosses it
    r = simulate_quiet(cfg)
    assert r.metrics["diverged"].all()
    assert {d["reason"] for d in r.info["divergences"]} == {"alpha outside envelope"}
    assert all(2.0 < d["time_s"] < 3.0 for d in r.info["divergences"])
