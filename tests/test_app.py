"""The Hydra app end to end: outputs, metrics.json shape, TensorBoard events read back, bad configs."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

ROOT = Path(__file__).resolve().parents[1]
S = {"mean", "std", "p50", "p95", "max"}


def _run(*overrides: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hsuav_torch.run", *overrides], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    proc = _run("sim.duration=1.0", "sim.batch_size=3", "uncertainty=moderate", "sim.log_dt=0.01",
                f"hydra.run.dir={out}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_run_writes_metrics_figures_and_events(run_dir: Path) -> None:
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["n_envs"] == 3 and m["n_diverged"] == 0 and m["partial"] is False
    assert m["env_steps"] == 3 * 500 and m["wall_time_s"] > 0
    assert set(m["channels"]) == {"alpha", "beta", "mu", "V"}  # attitude mode: gamma, chi not commanded
    assert set(m["channels"]["alpha"]) == {"rms_deg", "max_abs_deg"} and set(m["channels"]["alpha"]["rms_deg"]) == S
    assert set(m["channels"]["V"]) == {"rms", "max_abs"}
    assert set(m["control"]) == {"effort_rms_deg", "rate_rms_deg_s", "saturation_fraction"}
    assert m["seed"] == 0 and m["provenance"]["versions"]["torch"] and "git_commit" in m["provenance"]
    assert m["config"]["uncertainty"]["ranges"]["aero"] == 0.2
    assert json.loads((run_dir / "config_resolved.json").read_text())["sim"]["batch_size"] == 3
    for name in ("fig1_gamma", "fig2_p", "fig3_alpha", "fig4_beta", "fig5_q", "fig6_r", "fig7_W3",
                 "control_surfaces", "tracking_errors", "approximation"):
        assert (run_dir / "figures" / f"{name}.png").stat().st_size > 10_000, name


def test_tensorboard_events_hold_w3_and_signals(run_dir: Path) -> None:
    acc = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"histograms": 0, "scalars": 0, "images": 0})
    acc.Reload()
    tags = acc.Tags()
    assert "weights/W3" in tags["histograms"]
    hist = acc.Histograms("weights/W3")
    assert len(hist) >= 10 and hist[-1].histogram_value.num == 8 * 3  # 8 hidden units x 3 outputs
    for tag, n in (("weights/V3", 4 * 8), ("weights/W2", 8 * 3), ("weights/V2", 4 * 8)):  # [X; 1] x hidden
        assert tag in tags["histograms"] and acc.Histograms(tag)[-1].histogram_value.num == n, tag
    assert "weights/W1" not in tags["histograms"]  # no step 1 in attitude mode
    for tag in ("x/alpha", "x2d/alpha", "z3/q", "u/delta_e", "lyapunov/V", "weights/W3/w0_0", "weights/V2/v3_7",
                "weights/loop3/W_norm", "batch/z2_alpha/p05", "batch/z2_alpha/p95", "hparam/alpha_rms_deg_mean"):
        assert tag in tags["scalars"], tag
    assert not any(t.startswith("metrics/") for t in tags["scalars"])  # run-level numbers: text and HParams
    alpha = acc.Scalars("x/alpha")
    assert alpha[0].step == 0 and abs(alpha[0].value - 1.154) < 1e-3  # deg, the trim
    assert len(alpha) == 101
    assert any(t.startswith("figures/fig7_W3") for t in tags["images"])
    image = acc.Images("figures/fig7_W3")[0]  # the PNG file as written, with its size
    png = (run_dir / "figures" / "fig7_W3.png").read_bytes()
    assert image.encoded_image_string == png and (image.width, image.height) == plt.imread(io.BytesIO(png)).shape[1::-1]
    m = json.loads((run_dir / "metrics.json").read_text())
    alpha_rms = m["channels"]["alpha"]["rms_deg"]["mean"]
    assert acc.Scalars("hparam/alpha_rms_deg_mean")[0].value == pytest.approx(alpha_rms, rel=1e-6)
    summary = acc.Tensors("summary/text_summary")[0].tensor_proto.string_val[0].decode()
    assert f"| alpha rms_deg | {alpha_rms:.4g} |" in summary and "3 environments, 0 diverged, complete" in summary
    p05, p95 = acc.Scalars("batch/z2_alpha/p05"), acc.Scalars("batch/z2_alpha/p95")
    assert all(lo.value <= hi.value for lo, hi in zip(p05, p95)) and len(p05) == 101


def test_custom_scalars_overlay_command_reference_actual_and_group_w3(run_dir: Path) -> None:
    from tensorboard.plugins.custom_scalar import layout_pb2

    acc = EventAccumulator(str(run_dir / "tensorboard"))
    acc.Reload()
    layout = layout_pb2.Layout.FromString(acc.Tensors("custom_scalars__config__")[0].tensor_proto.string_val[0])
    charts = {c.title: c for cat in layout.category for c in cat.chart}
    alpha = charts["alpha [deg]: command, reference x2d, actual"].multiline.tag
    assert list(alpha) == ["x2c/alpha", "x2d/alpha", "x/alpha"]
    w3 = [t for title, c in charts.items() if title.startswith("W3 output") for t in c.multiline.tag]
    assert len(w3) == 3  # one chart per output of W3, each a regex over its 8 hidden-unit weights
    assert [t for t in charts if t.startswith("W3 output")] == [
        f"W3 output {j} ({c}): one line per hidden unit, w<unit>_{j} (environment 0)" for j, c in enumerate("pqr")]
    tags = acc.Tags()["scalars"]
    assert sum(1 for t in tags if re.match(w3[0], t)) == 8
    [band] = charts["z2 alpha [deg]: batch p05, p50, p95"].margin.series
    assert (band.value, band.lower, band.upper) == ("batch/z2_alpha/p50", "batch/z2_alpha/p05", "batch/z2_alpha/p95")


def test_tensorboard_is_written_while_the_run_goes(tmp_path: Path) -> None:
    """Halfway through a run the event file already holds the W3 traces and alpha up to that time (logger.flush_s=0:
    after every sample; the default flushes every 5 s of wall time)."""
    import hsuav_torch as H
    from hsuav_torch.experiment.tensorboard import TensorBoardLogger

    cfg = H.ExperimentConfig()
    cfg.sim.duration, cfg.sim.log_dt = 1.0, 0.01
    tb = TensorBoardLogger(tmp_path, flush_s=0.0)
    seen = {}

    def at_sample(t: float, signals: dict) -> None:
        tb.log_sample(t, signals)
        if abs(t - 0.5) < 1e-9:
            acc = EventAccumulator(str(tmp_path), size_guidance={"scalars": 0})
            acc.Reload()
            seen["w3"] = [e.step for e in acc.Scalars("weights/W3/w0_0")]
            seen["alpha"] = len(acc.Scalars("x/alpha"))

    H.simulate(cfg, on_sample=at_sample)
    tb.close()
    assert seen["w3"][-1] == 500 and seen["alpha"] == 51


@pytest.mark.parametrize("override, key", [("sim.dt=-1", "sim.dt"), ("approximator=foo", "approximator"),
                                           ("controller.k2=abc", "controller.k2"),
                                           ("controller.k22=1", "controller.k22"),
                                           ("controller.dt=0.003", "controller.dt")])
def test_bad_config_fails_before_simulating(override: str, key: str, tmp_path: Path) -> None:
    proc = _run(override, f"hydra.run.dir={tmp_path}")
    assert proc.returncode == 1
    assert key in proc.stderr + proc.stdout
    assert "Traceback" not in proc.stderr  # one line; the traceback only with HYDRA_FULL_ERROR=1
    assert not (tmp_path / "metrics.json").exists()


def test_rerun_into_an_old_directory_leaves_no_stale_file(tmp_path: Path) -> None:
    """A failed rerun must not leave the old metrics.json beside its error (compare would read it as the new
    config's result), and a valid rerun must not leave the old error.txt."""
    ok = ("sim.duration=0.1", "logger.figures=false", f"hydra.run.dir={tmp_path}")
    assert _run(*ok).returncode == 0 and (tmp_path / "metrics.json").exists()
    proc = _run("sim.dt=-1", f"hydra.run.dir={tmp_path}")
    assert proc.returncode == 1
    assert (tmp_path / "error.txt").exists() and "sim.dt" in (tmp_path / "error.txt").read_text()
    assert not any((tmp_path / n).exists() for n in ("metrics.json", "config_resolved.json", "tensorboard"))
    assert _run(*ok).returncode == 0
    assert (tmp_path / "metrics.json").exists() and not (tmp_path / "error.txt").exists()


def test_figures_are_redrawn_from_the_saved_trajectory(run_dir: Path, tmp_path: Path) -> None:
    """trajectory.npz holds every logged signal with names and units; hsuav-plot redraws the run's figures from it,
    for any environment and as vector files, without simulating."""
    from hsuav_torch import plot
    from hsuav_torch.experiment.trajectory import load_trajectory

    result, meta = load_trajectory(run_dir / "trajectory.npz")
    assert result.signals["x"].shape == (101, 3, 12) and result.time[-1].item() == pytest.approx(1.0)
    assert meta["units"]["x"][3] == "m/s" and meta["units"]["u"][3] == "-" and meta["units"]["z3"] == ["rad/s"] * 3
    assert meta["components"]["W3_env0"][0] == "w0_0" and "approximator=mlp" in meta["title"]
    assert plot.main([str(run_dir), "--out", str(tmp_path / "png")]) == 0
    drawn = sorted(p.name for p in (tmp_path / "png").iterdir())
    assert drawn == sorted(p.name for p in (run_dir / "figures").iterdir())
    assert plot.main([str(run_dir), "--out", str(tmp_path / "pdf"), "--format", "pdf", "--env", "2"]) == 0
    pdfs = sorted((tmp_path / "pdf").glob("*.pdf"))
    assert len(pdfs) == len(drawn) and all(p.read_bytes().startswith(b"%PDF") for p in pdfs)
    assert plot.main([str(run_dir), "--out", str(tmp_path / "x"), "--env", "3"]) == 2
    assert plot.main([str(tmp_path), "--out", str(tmp_path / "y")]) == 2  # no trajectory.npz there


def test_help_explains_the_app_and_its_config_groups() -> None:
    proc = _run("--help")
    assert proc.returncode == 0
    text = proc.stdout
    assert text.startswith("hsuav-run: dynamic surface backstepping control")
    for line in ("approximator  the approximator of every backstepping step", "none (default), e_mod, euler",
                 "hsuav-plot runs/<date>/<time>"):
        assert line in text, line
    # every option of every group, read from the config groups: a new approximator's file is listed at once
    options = " ".join(text.split("== Config groups ==")[1].split("Examples:")[0].split())
    for group in (ROOT / "hsuav_torch" / "conf").iterdir():
        if group.is_dir() and group.name != "hydra":
            for option in group.glob("*.yaml"):
                assert option.stem in re.findall(r"\w+", options), (group.name, option.stem)
    assert "mlp (default), bias," in options
    assert "== Config ==" not in text and "k_vi" not in text  # no dump of the whole config


@pytest.mark.slow
def test_a_terminal_shows_a_progress_bar_per_job_of_a_sweep(tmp_path: Path) -> None:
    """In a terminal (a pseudo-terminal here), every job of a multirun shows its own tqdm bar, labelled with the job."""
    import fcntl
    import os
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 160, 0, 0))  # a 160-column terminal
    proc = subprocess.Popen([sys.executable, "-m", "hsuav_torch.run", "-m", "seed=0,1", "sim.duration=1.0",
                             "logger=none", f"hydra.sweep.dir={tmp_path}"], cwd=ROOT, stdin=slave, stdout=slave,
                            stderr=slave)
    os.close(slave)
    out = b""
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:  # the other end closed: the process exited
            break
        if not chunk:
            break
        out += chunk
    assert proc.wait(timeout=300) == 0
    text = out.decode(errors="replace")
    for job in ("job 0 logger=none,seed=0", "job 1 logger=none,seed=1"):
        assert job in text, text[-2000:]
    assert "1.0/1.0 s simulated" in text


def test_figures_show_the_batch_band_zero_channels_and_a_weights_legend(tmp_path: Path, monkeypatch) -> None:
    """Figures of a batch draw a band over the environments; a channel that is round-off is drawn as zero with
    a note, not as a 1e-15 signal; Fig. 7 has a panel per output, a line and a legend entry per hidden unit."""
    import matplotlib

    import hsuav_torch as H
    from hsuav_torch.experiment import figures

    cfg = H.ExperimentConfig()
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt = 0.5, 4, 0.05
    cfg.uncertainty.ranges = {"aero": 0.2}
    result = H.simulate(cfg)
    drawn = {}
    real_finish = figures._finish

    def keep(fig, path):
        drawn[path.stem] = fig.axes[0]
        drawn[f"{path.stem}_figure"] = fig
        return real_finish(fig, path)

    monkeypatch.setattr(figures, "_finish", keep)
    figures.paper_figures(result, tmp_path)
    alpha, beta, w3 = drawn["fig3_alpha"], drawn["fig4_beta"], drawn["fig7_W3"]
    assert any(isinstance(c, matplotlib.collections.PolyCollection) for c in alpha.collections)  # the band
    assert "min-max of the 4 environments" in [t.get_text() for t in alpha.get_legend().get_texts()]
    assert beta.get_ylim() == (-1.0, 1.0) and any("numerically zero" in t.get_text() for t in beta.texts)
    # Fig. 7 per output: one panel per output of W3 with one line per hidden unit, one legend below them.
    panels, legend_strip = drawn["fig7_W3_figure"].axes[:3], drawn["fig7_W3_figure"].axes[3]
    assert w3 is panels[0] and [ax.get_title().split(" (")[0] for ax in panels] == [f"output {c}" for c in "pqr"]
    assert all(len(ax.get_lines()) == 8 for ax in panels)
    labels = [t.get_text() for t in legend_strip.get_legend().get_texts()]
    assert [lab.split(" (")[0] for lab in labels] == [f"unit {j}" for j in range(8)]
    assert labels[0] == "unit 0 (a = -3.5 at trim)"  # the unit's pre-activation at the trim, t = 0


def test_round_off_is_drawn_as_a_constant_and_a_signal_as_it_is() -> None:
    """An axis whose lines vary by round-off only (sqrt(eps) of their dtype, relative) is drawn as constant with a
    note; a small real signal keeps matplotlib's autoscale. The same 1e-7 relative wander is round-off in float32 and
    a signal in float64."""
    import numpy as np

    from hsuav_torch.experiment.figures import _hold_round_off

    t = np.linspace(0.0, 2.0, 101)
    wander = np.sin(40.0 * t)
    cases = {"held": -9.486 + 1e-12 * wander, "small signal": 1e-6 * wander,
             "float32": np.float32(-9.486 * (1 + 1e-7 * wander)), "float64": -9.486 * (1 + 1e-7 * wander)}
    drawn = {}
    for name, y in cases.items():
        fig, ax = plt.subplots()
        ax.plot(t, y)
        auto = ax.get_ylim()
        _hold_round_off(ax, "deg")
        drawn[name] = (auto, ax.get_ylim(), [x.get_text() for x in ax.texts])
        plt.close(fig)
    for name in ("held", "float32"):
        auto, ylim, texts = drawn[name]
        assert ylim == pytest.approx((-9.486 - 0.4743, -9.486 + 0.4743), abs=1e-6), name
        assert len(texts) == 1 and re.fullmatch(r"constant to round-off \(varies by \S+ deg\)", texts[0]), texts
    for name in ("small signal", "float64"):
        auto, ylim, texts = drawn[name]
        assert ylim == auto and not texts, name


def test_a_held_trim_draws_its_unexcited_surfaces_as_constant(tmp_path: Path, monkeypatch) -> None:
    """A run that holds the trim (no uncertainty, no manoeuvre yet): the control-surface figure draws the rudder, at
    ~1e-15 deg, as a constant with a note instead of magnifying its round-off into chatter."""
    import hsuav_torch as H
    from hsuav_torch.experiment import figures

    cfg = H.ExperimentConfig()
    cfg.sim.duration, cfg.sim.log_dt = 0.3, 0.02
    drawn = {}
    real_finish = figures._finish
    monkeypatch.setattr(figures, "_finish", lambda fig, path: real_finish(drawn.setdefault(path.stem, fig), path))
    figures.plot_controls(H.simulate(cfg), tmp_path / "control_surfaces.png")
    rudder = drawn["control_surfaces"].axes[2]
    assert rudder.get_ylim() == pytest.approx((-0.05, 0.05), abs=1e-9)
    assert any(x.get_text().startswith("constant") for x in rudder.texts)  # "constant" alone if exactly so


def test_per_element_weight_traces_can_be_left_out(tmp_path: Path) -> None:
    import hsuav_torch as H
    from hsuav_torch.experiment.tensorboard import TensorBoardLogger

    cfg = H.ExperimentConfig()
    cfg.sim.duration, cfg.sim.log_dt = 0.1, 0.05
    tb = TensorBoardLogger(tmp_path, weight_elements=False)
    tb.log_signals(H.simulate(cfg))
    tb.close()
    acc = EventAccumulator(str(tmp_path))
    acc.Reload()
    tags = acc.Tags()["scalars"]
    assert "x/alpha" in tags and "weights/loop3/W_norm" in tags
    assert not any(re.match(r"weights/[WV]\d/", t) for t in tags)


def test_figures_drawn_by_forked_workers_equal_those_drawn_in_the_run(tmp_path: Path) -> None:
    """write_figures with two processes (forked workers) writes the very files paper_figures writes in this process,
    for every job, and an error in a worker's figure is raised in the caller."""
    import hsuav_torch as H
    from hsuav_torch.experiment import figures

    cfg = H.ExperimentConfig()
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt = 0.2, 2, 0.02
    result = H.simulate(cfg)
    jobs = [figures.FigureJob(result, tmp_path / f"forked{env}", f"env {env}", env) for env in (0, 1)]
    paths = figures.write_figures(jobs, processes=2)
    assert [list(p) for p in paths] == [list(figures.FIGURES)] * 2
    for env, drawn in enumerate(paths):
        alone = figures.paper_figures(result, tmp_path / f"alone{env}", env=env, title=f"env {env}")
        assert list(alone) == list(drawn)
        for name, path in drawn.items():
            assert path == tmp_path / f"forked{env}" / f"{name}.png"
            assert path.read_bytes() == alone[name].read_bytes(), (env, name)
    del result.signals["x"]  # every figure that draws a state fails
    with pytest.raises(KeyError):
        figures.write_figures([figures.FigureJob(result, tmp_path / "broken")], processes=2)


def test_a_figure_that_is_not_a_png_is_refused(tmp_path: Path) -> None:
    from hsuav_torch.experiment.tensorboard import TensorBoardLogger

    (tmp_path / "fig.pdf").write_bytes(b"%PDF-1.4 not an image")
    plt.imsave(tmp_path / "whole.png", [[0.0, 1.0]])
    (tmp_path / "cut.png").write_bytes((tmp_path / "whole.png").read_bytes()[:20])  # its header cut short
    tb = TensorBoardLogger(tmp_path / "tb")
    tb.log_figure_png("whole", tmp_path / "whole.png")
    for name in ("fig.pdf", "cut.png"):
        with pytest.raises(ValueError, match=f"{name} is not a PNG file"):
            tb.log_figure_png("fig", tmp_path / name)
    tb.close()


def test_event_file_checksums_are_tensorboards(tmp_path: Path) -> None:
    """The event file's vectorised masked CRC-32C equals tensorboard's (pure Python) for messages of every length
    class, and tensorboard's reader (which checks both checksums of every record) reads back what it wrote."""
    import random

    from tensorboard.compat.proto.event_pb2 import Event
    from tensorboard.compat.proto.summary_pb2 import Summary
    from tensorboard.compat.tensorflow_stub.pywrap_tensorflow import masked_crc32c as reference

    from hsuav_torch.experiment.event_file import EventFile, masked_crc32c

    rng = random.Random(0)
    for n in (0, 1, 7, 8, 9, 63, 64, 65, 1000, 4095, 4096, 4097, 8192, 8193, 20_000):
        data = bytes(rng.getrandbits(8) for _ in range(n))
        assert masked_crc32c(data) == reference(data), n
    f = EventFile(tmp_path)
    for step in range(300):  # steps past 127 and 16383 change the event's length
        f.add_event(Event(wall_time=1.0, step=step * 100, summary=Summary(value=[
            Summary.Value(tag="x/alpha", simple_value=0.5 * step)])))
    f.close()
    acc = EventAccumulator(str(tmp_path), size_guidance={"scalars": 0})
    acc.Reload()
    values = acc.Scalars("x/alpha")
    assert [v.step for v in values] == [s * 100 for s in range(300)] and values[-1].value == 149.5


def test_sample_events_are_protobufs_serialisation(tmp_path: Path) -> None:
    """A logged sample's event, written from the tags' fixed bytes and the values, is byte for byte what protobuf
    serialises for the same Event (wall time, step, one summary value per tag), at step 0 (left out) and past the
    steps whose varint takes more bytes; from a run's Sample (its blocks' rows) and from a dict of its signals alike."""
    import torch
    from tensorboard.compat.proto.event_pb2 import Event
    from tensorboard.compat.proto.summary_pb2 import Summary

    import hsuav_torch as H
    from hsuav_torch.experiment.tensorboard import _SampleEncoding, _tags
    from hsuav_torch.sim.result import Sample

    cfg = H.ExperimentConfig()
    cfg.sim.duration, cfg.sim.log_dt, cfg.sim.batch_size = 0.02, 0.01, 3
    samples = []
    H.simulate(cfg, on_sample=lambda t, s: samples.append(s))
    sample = samples[-1]
    assert isinstance(sample, Sample) and len(sample.blocks) == 2 and "W3_env0" in sample
    encoding = _SampleEncoding(sample)
    values = encoding.values(sample)
    assert torch.equal(values, encoding.values(dict(sample.items())))
    tags = [t for name, (_, comps) in sample.items() for t in _tags(name, comps)]
    tags += [f"batch/{name}_{comp}/{stat}" for name in encoding.bands for stat in ("p05", "p50", "p95")
             for comp in sample[name][1]]
    assert encoding.bands and len(tags) == values.numel()
    floats = values.to(torch.float32).tolist()
    for step in (0, 20, 127, 128, 16384, 30_000):
        expected = Event(wall_time=1765000000.25, step=step, summary=Summary(value=[
            Summary.Value(tag=tag, simple_value=v) for tag, v in zip(tags, floats)])).SerializeToString()
        assert encoding.events([(step, 1765000000.25, values)]) == [expected], step
