"""What a run tells its researcher while it goes and after: progress lines off a terminal, warnings about a run that
ends before anything happens or measures round-off, grid points and sweep jobs that come out identical, and
TensorBoard's HParams records from the run's start."""

from __future__ import annotations

import io
import json
import logging
import math
import re
import sys
import threading
from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.plugins.hparams import api_pb2, plugin_data_pb2

from hsuav_torch.errors import ConfigError
from hsuav_torch.experiment import run_warnings
from hsuav_torch.experiment.app import run_experiment
from hsuav_torch.experiment.callbacks import identical_jobs
from hsuav_torch.experiment.progress import ProgressLog
from hsuav_torch.experiment.tensorboard import TensorBoardLogger
from hsuav_torch.sim.faults import FaultSpec
from hsuav_torch.sim.scenarios import Scenario


def _hparams_records(log_dir: Path) -> dict[str, plugin_data_pb2.HParamsPluginData]:
    """The HParams records on disk in ``log_dir``: {"experiment" | "session_start_info" | "session_end_info": data}."""
    acc = EventAccumulator(str(log_dir))
    acc.Reload()
    try:
        content = acc.PluginTagToContent("hparams")
    except KeyError:  # no HParams record yet
        return {}
    return {tag.split("/")[-1]: plugin_data_pb2.HParamsPluginData.FromString(c) for tag, c in content.items()}


class _Lines(logging.Handler):
    """Keeps the messages of the hsuav_torch loggers."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


@pytest.fixture(scope="module")
def flown(tmp_path_factory) -> dict:
    """The default scenario flown with stderr a pipe (not a terminal) for sim.duration=2, stopped once the logged
    sample at 1 s is written: before the manoeuvre's first alpha step at 2 s. The HParams records are read from the
    event file at the run's first sample, while it goes, with the periodic flushes of the events put off
    (logger.flush_s)."""
    out = tmp_path_factory.mktemp("run")
    stop, seen = threading.Event(), {}
    real = TensorBoardLogger.log_sample

    def log_sample(self, t, signals):
        if "at_start" not in seen:
            seen["at_start"] = _hparams_records(self.log_dir)
        if t >= 1.0 - 1e-9:
            stop.set()
        return real(self, t, signals)

    handler = _Lines()
    logger = logging.getLogger("hsuav_torch")
    level = logger.level
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(TensorBoardLogger, "log_sample", log_sample)
        mp.setattr(sys, "stderr", io.StringIO())  # not a terminal, as under nohup, Slurm or CI
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)
        try:
            summary = run_experiment({"sim": {"duration": 2.0, "compile": "false", "progress_interval_s": 1e-6},
                                      "logger": {"figures": False, "trajectory": False, "flush_s": 1e9}}, out, stop)
        finally:
            logger.removeHandler(handler)
            logger.setLevel(level)
    return {"out": out, "summary": summary, "records": handler.records, **seen}


def test_a_run_off_a_terminal_logs_its_progress(flown: dict) -> None:
    """Progress lines through the run's logger (what Hydra's job log gets): the simulated time reached, the rate and
    what is left, at every logged sample once the (tiny) interval has passed, the last one at the end."""
    lines = [r.getMessage() for r in flown["records"] if "progress:" in r.getMessage()]
    assert len(lines) >= 2, lines
    for line in lines[:-1]:
        assert re.fullmatch(r"progress: [\d.]+ of 2\.00 s simulated \(\d+ %\), [\d.]+ s wall; \S+ simulated s per "
                            r"wall s \(\S+ env-steps/s\); about \d+ s left", line), line
    times = [float(line.split()[1]) for line in lines[:-1]]
    assert times == sorted(set(times)) and times[-1] == 1.0  # moving on, up to the sample the run was stopped at
    t_end = flown["summary"]["t_end_s"]
    assert lines[-1].startswith(f"progress: {t_end:.2f} of 2.00 s simulated") and lines[-1].endswith(
        "stopped before the end")


def test_a_run_that_ends_before_the_first_command_warns_once(flown: dict) -> None:
    """The manoeuvre's first command change is its alpha step at 2 s: a run of 2 s flies trim. Said once in the log
    before the run, once in metrics.json; so is the objective's alpha RMS of 0 deg, pure round-off."""
    warned = [r.getMessage() for r in flown["records"] if r.levelno == logging.WARNING]
    short = [w for w in warned if "before anything happens" in w]
    assert len(short) == 1 and "first command change is at 2 s" in short[0], warned
    roundoff = [w for w in warned if "pure round-off" in w]
    assert len(roundoff) == 1 and "alpha RMS 0 deg" in roundoff[0], warned
    stored = json.loads((flown["out"] / "metrics.json").read_text())["warnings"]
    assert stored == short + roundoff


def test_hparams_hold_the_configuration_from_the_start_and_the_status_at_the_end(flown: dict) -> None:
    """At the run's first sample, before any periodic flush, the event file holds the experiment and the session's
    start with the run's configuration, and no end; after the run (stopped part way), the end says failure and the
    metrics say how far it got."""
    start = flown["at_start"]
    assert set(start) == {"experiment", "session_start_info"}, set(start)
    session = start["session_start_info"].session_start_info
    hp = {k: v.string_value or v.number_value for k, v in session.hparams.items()}
    assert hp["approximator"] == "mlp" and hp["scenario"] == "manoeuvre" and hp["seed"] == 0
    assert hp["k2"] == 11.0 and hp["batch_size"] == 1  # conf/controller/paper.yaml, sim.batch_size
    assert session.start_time_secs > 0
    metrics = {m.name.tag for m in start["experiment"].experiment.metric_infos}
    assert {"hparam/objective", "hparam/t_end_s", "hparam/alpha_rms_deg_mean", "hparam/gamma_rms_deg_mean"} <= metrics
    end = _hparams_records(flown["out"] / "tensorboard")
    assert end["session_end_info"].session_end_info.status == api_pb2.Status.Value("STATUS_FAILURE")
    acc = EventAccumulator(str(flown["out"] / "tensorboard"))
    acc.Reload()
    assert acc.Scalars("hparam/t_end_s")[0].value == pytest.approx(flown["summary"]["t_end_s"])
    assert flown["summary"]["partial"] and flown["summary"]["t_end_s"] < 2.0


def test_the_progress_interval_is_checked(tmp_path: Path) -> None:
    for bad in (0, -1.0, math.nan, math.inf):
        with pytest.raises(ConfigError, match="sim.progress_interval_s"):
            run_experiment({"sim": {"progress_interval_s": bad}}, tmp_path)


def test_progress_lines_come_at_the_interval_with_the_rate_of_the_last_one(caplog) -> None:
    """A clock of our own: a line once 10 s have passed since the last one, its rate over the time since then (the
    first call starts the clock), its time left at that rate; the last line has the whole run's rate."""
    clock = iter([0.0, 5.0, 10.0, 15.0, 20.0, 30.0, 30.0])
    log = logging.getLogger("test_progress")
    # 20 s simulated, B = 2 environments at a 0.002 s plant step: 1000 environment steps per simulated s
    progress = ProgressLog(20.0, 10.0, 2 / 0.002, log, clock=lambda: next(clock))
    with caplog.at_level(logging.INFO, logger="test_progress"):
        for fraction in (0.0, 0.1, 0.2, 0.3, 0.5):
            progress(fraction)
        progress(0.5)  # 10 s after the last line, but the run has not moved on: no line
        progress.close(1.0)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 3 and progress.lines == 3
    # at 10 s of wall: 4 s simulated since 0 s, 0.4 s per s, 400 env-steps/s, (20 - 4) / 0.4 = 40 s left
    assert lines[0] == ("progress: 4.00 of 20.00 s simulated (20 %), 10.0 s wall; 0.4 simulated s per wall s "
                        "(400 env-steps/s); about 40 s left")
    # at 20 s: 6 s simulated in the 10 s since the last line, 0.6 s per s; (20 - 10) / 0.6 = 16.7 s left
    assert lines[1].startswith("progress: 10.00 of 20.00 s simulated (50 %), 20.0 s wall; 0.6 simulated s per")
    assert lines[1].endswith("(600 env-steps/s); about 17 s left")
    # the end, at 30 s: 20 s simulated in 30 s
    assert lines[2].endswith("0.667 simulated s per wall s (667 env-steps/s); done")


def _stepping(at: float) -> Scenario:
    """An attitude scenario of one's own whose alpha command steps by 0.1 deg at ``at`` s and holds."""
    return Scenario("mine", "attitude", "one alpha step", lambda t, tr: {
        "alpha_c": 0.02 + (math.radians(0.1) if t >= at else 0.0), "beta_c": 0.0, "mu_c": 0.0, "V_c": 4600.0})


def test_the_first_command_change_of_a_scenario_of_ones_own() -> None:
    """Found by evaluating the commands at the controller's instants k dt: the first k with k dt >= 0.5 s is 250."""
    assert _stepping(0.5).first_change(None, 1.0, 0.002) == pytest.approx(250 * 0.002)
    assert _stepping(0.5).first_change(None, 0.5, 0.002) is None  # the instants before 0.5 s only
    assert _stepping(math.inf).first_change(None, 1.0, 0.002) is None


def test_short_run_warnings_for_commands_and_faults() -> None:
    """A run that ends before the first command change says so unless a fault acts before its end; a fault that
    starts after the run's end is said apart."""
    none, loe = FaultSpec(), FaultSpec(onset_time=0.3, effectiveness={"left": 0.7})
    [short] = run_warnings.short_run(_stepping(0.5), None, 0.4, 0.002, none, 1.0)
    assert "ends at 0.4 s" in short and "first command change is at 0.5 s" in short
    assert run_warnings.short_run(_stepping(0.5), None, 0.6, 0.002, none, 1.0) == []
    assert run_warnings.short_run(_stepping(0.5), None, 0.4, 0.002, loe, 1.0) == []  # the fault acts at 0.3 s
    [late] = run_warnings.short_run(_stepping(0.5), None, 0.6, 0.002, FaultSpec(moment_amplitude=[0.0, 1e5, 0.0],
                                                                                 moment_start=5.0), 1.0)
    assert late.startswith("the disturbance moment start at 5 s (faults.moment_start)")
    [never] = run_warnings.short_run(_stepping(math.inf), None, 0.4, 0.002, none, 1.0)
    assert "its commands never change in its 1 s" in never


def _summary(rms: float, peak: float, n_diverged: int = 0) -> dict:
    stats = lambda v: {"mean": v, "std": 0.0, "p50": v, "p95": v, "max": v}  # noqa: E731
    return {"n_diverged": n_diverged, "channels": {"alpha": {"rms_deg": stats(rms), "max_abs_deg": stats(peak)},
                                                   "V": {"rms": stats(0.1), "max_abs": stats(0.2)}}}


def test_round_off_and_identical_metrics() -> None:
    """The round-off level is 1000 units in the last place of 1 deg; metrics agree to round-off within it or within
    sqrt(eps) relative."""
    assert run_warnings.roundoff_level("float64") == pytest.approx(1e3 * 2.0 ** -52)
    assert run_warnings.roundoff_level("float32") == pytest.approx(1e3 * 2.0 ** -23)
    [msg] = run_warnings.roundoff_metrics(_summary(1e-14, 3e-14), ["alpha"], "float64")
    assert "alpha RMS 1e-14 deg" in msg
    assert run_warnings.roundoff_metrics(_summary(1e-14, 3e-14), ["alpha"], "float32")  # 1.2e-4 deg in float32
    assert run_warnings.roundoff_metrics(_summary(1e-3, 3e-3), ["alpha"], "float64") == []
    points = [{"label": f"k2={k}", **s} for k, s in ((8, _summary(1e-14, 2e-14)), (11, _summary(3e-14, 5e-14)),
                                                    (14, _summary(0.01, 0.02)), (17, _summary(0.01 * (1 + 1e-10),
                                                                                              0.02)))]
    assert [m.split(" come")[0] for m in run_warnings.identical_points(points, "float64")] == [
        "grid points k2=8, k2=11", "grid points k2=14, k2=17"]
    points[3]["n_diverged"] = 1
    assert len(run_warnings.identical_points(points, "float64")) == 1


def test_a_sweep_whose_jobs_come_out_identical(tmp_path: Path) -> None:
    """The sweep's end compares its complete jobs: the two identical ones get the warning in their metrics.json, the
    different and the partial ones do not."""
    jobs = {"0_a": (_summary(1e-14, 2e-14), False), "1_b": (_summary(0.0, 0.0), False),
            "2_c": (_summary(0.01, 0.02), False), "3_d": (_summary(0.0, 0.0), True)}
    for name, (summary, partial) in jobs.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.json").write_text(json.dumps(
            {**summary, "partial": partial, "config": {"sim": {"dtype": "float64"}}, "warnings": []}))
    [msg] = identical_jobs(tmp_path)
    assert msg.startswith("jobs 0_a, 1_b come out identical to round-off")
    warned = {n: json.loads((tmp_path / n / "metrics.json").read_text())["warnings"] for n in jobs}
    assert warned == {"0_a": [msg], "1_b": [msg], "2_c": [], "3_d": []}


def test_a_grid_whose_points_fly_the_same_says_so(tmp_path: Path, caplog) -> None:
    """A gain grid flown for 0.1 s, at trim before any command: its points come out identical, said once."""
    with caplog.at_level(logging.WARNING, logger="hsuav_torch"):
        summary = run_experiment({"sim": {"duration": 0.1, "compile": "false", "progress": False},
                                  "grid": {"controller.k2": [8.0, 11.0]}, "logger": {"tensorboard": False,
                                                                                     "figures": False,
                                                                                     "trajectory": False}}, tmp_path)
    identical = [w for w in summary["warnings"] if w.startswith("grid points")]
    assert identical == ["grid points k2=8, k2=11 come out identical to round-off (every "
                         "tracked angle's RMS and peak error): the values they differ in change nothing in this run"]
    assert [r.getMessage() for r in caplog.records].count(identical[0]) == 1
