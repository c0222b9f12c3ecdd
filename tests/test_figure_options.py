"""Figures for a paper: ``hsuav-plot --dpi --no-title --style --format`` and the same as the logger config's
``figure_*`` keys; the labels (φ is the fuel equivalence ratio) and the batch band (5-95 % needs 20 environments)."""

from __future__ import annotations

import struct
from pathlib import Path

import matplotlib
import pytest

import hsuav_torch as H
from hsuav_torch import plot
from hsuav_torch.experiment import figures
from hsuav_torch.experiment.figures import FigureJob, FigureStyle, figure_options
from hsuav_torch.experiment.trajectory import save_trajectory
from hsuav_torch.sim.result import SimResult


def _tiny_config() -> H.ExperimentConfig:
    cfg = H.ExperimentConfig()
    cfg.sim.duration, cfg.sim.batch_size, cfg.sim.log_dt = 0.1, 2, 0.05
    cfg.uncertainty.ranges = {"aero": 0.2}
    return cfg


@pytest.fixture(scope="module")
def tiny() -> SimResult:
    """Two environments for 0.1 s, logged every 0.05 s: the cheapest result that draws every figure."""
    return H.simulate(_tiny_config())


def _png_size(path: Path) -> tuple[int, int]:
    """(width, height) in pixels from the PNG's IHDR chunk."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def _draw(result: SimResult, name: str, tmp_path: Path, monkeypatch, **job) -> tuple[matplotlib.figure.Figure, dict]:
    """Figure ``name`` drawn as a run draws it (its job's style), with the figure and the rcParams it was saved at."""
    seen = {}
    real_finish = figures._finish

    def keep(fig, path):
        seen.update(fig=fig, font_size=matplotlib.rcParams["font.size"], path=path)
        return real_finish(fig, path)

    monkeypatch.setattr(figures, "_finish", keep)
    tmp_path.mkdir(parents=True, exist_ok=True)
    figures._draw((0, name), [FigureJob(result, tmp_path, "scenario X, approximator=mlp", **job)])
    return seen["fig"], seen


def test_titles_dpi_and_style_sheet(tiny, tmp_path: Path, monkeypatch) -> None:
    fig, seen = _draw(tiny, "fig3_alpha", tmp_path / "default", monkeypatch)
    assert fig.axes[0].get_title() == "scenario X, approximator=mlp"
    assert _png_size(seen["path"]) == (round(7.5 * 110), round(3.6 * 110))  # figsize 7.5 x 3.6 in at 110 dpi
    fig, seen = _draw(tiny, "fig7_W3", tmp_path / "default", monkeypatch)
    assert fig._suptitle.get_text().startswith("scenario X, approximator=mlp\n")

    sheet = tmp_path / "journal.mplstyle"
    sheet.write_text("font.size: 14  # the journal's\nsavefig.dpi: 50\naxes.grid: True\n")
    style = FigureStyle.of(None, False, str(sheet))
    fig, seen = _draw(tiny, "fig3_alpha", tmp_path / "paper", monkeypatch, style=style)
    assert fig.axes[0].get_title() == "" and seen["font_size"] == 14.0
    assert fig.axes[0].get_legend().get_texts()[0].get_fontsize() == pytest.approx(8 * 14 / 10)  # scaled with it
    assert _png_size(seen["path"]) == (round(7.5 * 50), round(3.6 * 50))  # the sheet's savefig.dpi
    fig, seen = _draw(tiny, "fig7_W3", tmp_path / "paper", monkeypatch, style=style)
    assert fig._suptitle is None
    fig, seen = _draw(tiny, "fig3_alpha", tmp_path / "dpi", monkeypatch, style=style._replace(dpi=80.0))
    assert _png_size(seen["path"]) == (600, 288)  # an explicit dpi wins over the sheet's
    assert matplotlib.rcParams["font.size"] == 10.0  # the style is undone after the figure


def test_labels_and_the_batch_band(tiny, tmp_path: Path, monkeypatch) -> None:
    fig, _ = _draw(tiny, "control_surfaces", tmp_path, monkeypatch)
    assert fig.axes[3].get_ylabel() == "fuel equivalence ratio φ [-]"
    fig, _ = _draw(tiny, "fig3_alpha", tmp_path, monkeypatch)
    assert "min-max of the 2 environments" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    # the same two vehicles ten times over: 20 environments, enough for a 5-95 % band
    many = SimResult(tiny.time, {k: v.repeat_interleave(10, 1) if v.shape[1] == 2 else v
                                 for k, v in tiny.signals.items()}, tiny.components)
    fig, _ = _draw(many, "fig3_alpha", tmp_path, monkeypatch)
    assert "5-95 % of the 20 environments" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def test_vector_formats_and_hsuav_plot_with_the_options(tiny, tmp_path: Path, monkeypatch) -> None:
    for fmt, head in {"pdf": b"%PDF", "eps": b"%!PS-Adobe", "svg": b"<?xml"}.items():
        _, seen = _draw(tiny, "fig3_alpha", tmp_path / fmt, monkeypatch, fmt=fmt)
        assert seen["path"].suffix == f".{fmt}" and seen["path"].read_bytes().startswith(head), fmt
    assert b"scenario X" in (tmp_path / "svg" / "fig3_alpha.svg").read_bytes()  # the title's text, as a comment
    monkeypatch.undo()
    run = tmp_path / "run"
    run.mkdir()
    save_trajectory(tiny, run / "trajectory.npz", "scenario X, env 0")
    assert plot.main([str(run), "--out", str(tmp_path / "cli"), "--format", "svg", "--no-title", "--dpi", "200",
                      "--style", "seaborn-v0_8-paper"]) == 0
    files = sorted((tmp_path / "cli").iterdir())
    assert [p.stem for p in files] == sorted(figures.FIGURES) and all(p.suffix == ".svg" for p in files)
    assert not any(b"scenario X" in p.read_bytes() for p in files)  # --no-title


def test_bad_options_name_their_key(tmp_path: Path, capsys) -> None:
    assert plot.main([str(tmp_path), "--style", "no-such-style"]) == 2
    assert "--style" in capsys.readouterr().err
    assert plot.main([str(tmp_path), "--dpi", "-3"]) == 2
    assert "--dpi" in capsys.readouterr().err
    bad = tmp_path / "bad.mplstyle"
    bad.write_text("font.size: 12\nno.such.param: 3\n")
    with pytest.raises(H.ConfigError, match="line 2"):
        FigureStyle.of(style=str(bad))
    bad.write_text("font.size: big\n")
    with pytest.raises(H.ConfigError, match="line 1"):
        FigureStyle.of(style=str(bad))
    logger = H.ExperimentConfig().logger
    assert figure_options(logger) == {"fmt": "png", "style": FigureStyle()}
    logger.figure_format = "jpg"
    with pytest.raises(H.ConfigError, match="logger.figure_format"):
        figure_options(logger)
    logger.figure_format, logger.figure_style = "pdf", "nope"
    with pytest.raises(H.ConfigError, match="logger.figure_style"):
        figure_options(logger)


def test_a_run_writes_its_figures_as_its_logger_config_says(tiny, tmp_path: Path) -> None:
    """logger.figure_format=pdf: the run's figures are PDF files, and its TensorBoard events (which show PNG images
    only) are written all the same."""
    from omegaconf import OmegaConf

    from hsuav_torch.experiment.app import write_outputs

    cfg = _tiny_config()
    cfg.logger.figure_format, cfg.logger.figure_titles, cfg.logger.figure_processes = "pdf", False, 1
    write_outputs(cfg, tiny, OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True), tmp_path)
    files = sorted((tmp_path / "figures").iterdir())
    assert [p.stem for p in files] == sorted(figures.FIGURES) and all(p.suffix == ".pdf" for p in files)
    assert all(p.read_bytes().startswith(b"%PDF") for p in files)
    assert any((tmp_path / "tensorboard").iterdir())
