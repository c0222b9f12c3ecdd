"""TensorBoard logging of a run: signals of environment 0, weights (the paper's Fig. 7), metrics, figures."""

from __future__ import annotations

import math
import re
import struct
import time
from pathlib import Path
from typing import Mapping, Sequence

import torch
from tensorboard.compat.proto.summary_pb2 import Summary
from tensorboard.plugins.hparams import api_pb2, metadata, plugin_data_pb2
from torch import Tensor
from torch.utils.tensorboard import SummaryWriter
from torch.utils.tensorboard.writer import FileWriter

from ..sim.result import Sample, SimResult, signal_units
from .config import OBJECTIVE_CHANNELS
from .event_file import EventFile

__all__ = ["TensorBoardLogger", "hparam_metrics"]

# The adapted weights of environment 0 by tensor and step (W3, V3, the deep network's V13, V23, theta3, ...); carried
# state that is not a weight (concurrent learning's history stack) is logged with the trajectory, not charted.
_WEIGHTS = re.compile(r"^((?:W|V\d?|C|Wd|theta)\d)_env0$")
_BANDS = ("z1", "z2", "z3")  # errors whose spread over the batch is logged as percentiles (deg, deg/s)
_QUANTILES = torch.tensor([0.05, 0.5, 0.95], dtype=torch.float64)
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# A PNG's colour type (its IHDR header) -> the channels of TensorBoard's image summary (grey, grey + alpha, RGB and
# palette, RGBA).
_PNG_CHANNELS = {0: 1, 4: 2, 2: 3, 3: 3, 6: 4}


def _scale(name: str, comps: tuple[str, ...]) -> Tensor:
    """Per-component factor [n] to the logged units: rad -> deg for angles and their rates (the components whose
    unit in :func:`~hsuav_torch.sim.result.signal_units` is rad, rad/s or rad/s^2), 1 otherwise."""
    return torch.tensor([180.0 / math.pi if u.startswith("rad") else 1.0 for u in signal_units(name, comps)],
                        dtype=torch.float64)


def _tags(name: str, comps: tuple[str, ...]) -> list[str]:
    """The scalar tag of each component of a logged signal."""
    m = _WEIGHTS.match(name)
    if m:
        return [f"weights/{m.group(1)}/{c}" for c in comps]
    if name.startswith("weight_norm_"):
        return [f"weights/{name[len('weight_norm_'):]}/{c}_norm" for c in comps]
    return [f"{name}/{c}" for c in comps]


# The outputs of each step's approximator (the columns of its W): step 1 corrects (alpha_d, mu_d), step 2 models
# the attitude dynamics (alpha, beta, mu), step 3 the rate dynamics (p, q, r).
_OUTPUTS = {"1": ("alpha_d", "mu_d"), "2": ("alpha", "beta", "mu"), "3": ("p", "q", "r")}


def _weight_chart(tensor: str, col: int, signals: dict[str, tuple[Tensor, tuple[str, ...]]]) -> str:
    """The title of the Custom Scalars chart of column ``col`` of an adapted tensor (e.g. ``W3``), which says what
    the column and each of its lines (one per row, tag ``<e><row>_<col>``) are. W: a column is an output, a line a
    hidden unit (MLP: the run logs V of that step), a centre (RBF) or the bias; V: a column is a hidden unit, a line
    an input (the last row: the bias); V1, V2 (the deep network's inner layers): a column is a unit of that layer;
    C: a column is an input, a line a centre; theta: the minimal-learning-parameter estimate of |W*|^2."""
    kind, step = tensor[:-1], tensor[-1]
    rows = sum(1 for c in signals[f"{tensor}_env0"][1] if c.endswith(f"_{col}"))
    if kind == "W":
        names = _OUTPUTS.get(step, ())
        output = f"{col} ({names[col]})" if col < len(names) else str(col)
        hidden = any(f"{v}{step}_env0" in signals for v in ("V", "V1", "V2"))
        unit = "hidden unit" if hidden else "bias" if rows == 1 else "basis function"
        if unit == "bias":
            return f"{tensor} output {output}: the adaptive bias, w0_{col} (environment 0)"
        return f"{tensor} output {output}: one line per {unit}, w<{unit.split()[-1]}>_{col} (environment 0)"
    if kind == "V":
        return f"{tensor} hidden unit {col}: one line per input, v<input>_{col}, the last the bias (environment 0)"
    if kind in ("V1", "V2"):
        return (f"{tensor} unit {col} of hidden layer {kind[1]}: one line per input of the layer, the last the bias "
                "(environment 0)")
    if kind == "theta":
        return f"{tensor}: the estimate of |W*|^2 (environment 0)"
    if kind == "C":
        return f"{tensor} input {col}: change of each centre from its grid, c<centre>_{col} (environment 0)"
    return f"{tensor} widths: change of each centre's width from its initial value, wd<centre>_0 (environment 0)"


def _layout(signals: dict[str, tuple[Tensor, tuple[str, ...]]]) -> dict:
    """The Custom Scalars layout: command / reference / actual on one chart per channel, every adapted tensor as one
    multi-line chart per output column, errors with their batch percentile band, each approximator's N_i against the
    true lumped uncertainty Delta_i, surfaces, Lyapunov value."""
    tracking = {}
    for comp in ("gamma", "chi"):
        if "x1c" in signals:
            tracking[f"{comp} [deg]: command, reference, actual"] = ["Multiline", [f"x1c/{comp}", f"ref1/{comp}",
                                                                                  f"x/{comp}"]]
    for comp in ("alpha", "beta", "mu"):
        tags = ([f"x2c/{comp}"] if "x2c" in signals else []) + [f"x2d/{comp}", f"x/{comp}"]
        tracking[f"{comp} [deg]: " + ("command, " if "x2c" in signals else "") + "reference x2d, actual"] = [
            "Multiline", tags]
    for comp in ("p", "q", "r"):
        tracking[f"{comp} [deg/s]: virtual control x3d, actual"] = ["Multiline", [f"x3d/{comp}", f"x/{comp}"]]
    weights = {}
    # Step 3's output weights first (the paper's Fig. 7), then the other tensors, step by step.
    adapted = sorted((m.group(1) for m in map(_WEIGHTS.match, signals) if m), key=lambda t: (-int(t[-1]), t[0] != "W", t))
    for tensor in adapted:
        comps = signals[f"{tensor}_env0"][1]
        for col in sorted({c.rsplit("_", 1)[1] for c in comps}, key=int):
            weights[_weight_chart(tensor, int(col), signals)] = ["Multiline", [rf"weights/{tensor}/[a-z]+\d+_{col}$"]]
    errors = {f"{name} {comp} [deg{'/s' if name == 'z3' else ''}]: batch p05, p50, p95": [
        "Margin", [f"batch/{name}_{comp}/p50", f"batch/{name}_{comp}/p05", f"batch/{name}_{comp}/p95"]]
        for name in _BANDS if name in signals for comp in signals[name][1]}
    errors.update({f"{name} (environment 0)": ["Multiline", [rf"{name}/"]] for name in _BANDS if name in signals})
    approximation = {f"N{i} {comp} [deg/s{'²' if i == 3 else ''}]: estimate N{i}, true lumped uncertainty Delta{i}": [
        "Multiline", [f"N{i}/{comp}", f"Delta{i}/{comp}"]] for i in (2, 3) if f"Delta{i}" in signals
        for comp in signals[f"Delta{i}"][1]}
    surfaces = {f"{c} [deg]: command, actuator": ["Multiline", [f"u_cmd/{c}", f"u/{c}"]]
                for c in ("delta_e", "delta_a", "delta_r")}
    return {"tracking": tracking, "adapted weights": weights, "errors": errors, "approximation": approximation,
            "surfaces": surfaces,
            "lyapunov": {"composite Lyapunov value V": ["Multiline", ["lyapunov/V"]]}}


def _fmt(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.4g}"


# The HParams dashboard's metrics, every one a run may have: TensorBoard takes the list of one run for every run it
# shows (the experiment record is read from one run only), so the list holds every tracked channel of either
# controller mode, and a sweep that mixes the modes keeps all its columns.
_HPARAM_CHANNELS = OBJECTIVE_CHANNELS + ("V",)
_HPARAM_METRICS = ("hparam/objective", "hparam/n_diverged", "hparam/t_end_s",
                   *(f"hparam/{c}_{'rms' if c == 'V' else 'rms_deg'}_mean" for c in _HPARAM_CHANNELS),
                   "hparam/effort_rms_deg_mean")


def hparam_metrics(summary: dict) -> dict[str, float]:
    """The HParams metrics of a run or grid point from its metrics.json content ``summary``: the objective, the
    number of diverged environments, the simulated time reached (s; short of the duration for a partial run), the
    mean RMS error of every tracked channel (deg; V in m/s) and the mean control effort (deg)."""
    metrics = {"hparam/objective": summary["objective"]["value"], "hparam/n_diverged": float(summary["n_diverged"]),
               "hparam/t_end_s": summary["t_end_s"]}
    for ch, block in summary["channels"].items():
        key = "rms" if ch == "V" else "rms_deg"
        metrics[f"hparam/{ch}_{key}_mean"] = block[key]["mean"]
    metrics["hparam/effort_rms_deg_mean"] = summary["control"]["effort_rms_deg"]["mean"]
    return {k: float("nan") if v is None else float(v) for k, v in metrics.items()}


def _hparams_summary(tag: str, data: plugin_data_pb2.HParamsPluginData) -> Summary:
    """A summary of the HParams plugin's record ``data`` under ``tag``."""
    return Summary(value=[Summary.Value(tag=tag, metadata=metadata.create_summary_metadata(data))])


def _hparam_value(info: api_pb2.HParamInfo, start: plugin_data_pb2.SessionStartInfo, name: str, v: object) -> bool:
    """Set hyper-parameter ``name`` to ``v`` in ``start`` and describe it in ``info``; False for a value of a type
    HParams cannot show (None, a list)."""
    if isinstance(v, bool):
        start.hparams[name].bool_value, kind = v, "DATA_TYPE_BOOL"
    elif isinstance(v, (int, float)):
        start.hparams[name].number_value, kind = float(v), "DATA_TYPE_FLOAT64"
    elif isinstance(v, str):
        start.hparams[name].string_value, kind = v, "DATA_TYPE_STRING"
    else:
        return False
    info.name, info.type = name, api_pb2.DataType.Value(kind)
    return True


def _varint(n: int) -> bytes:
    """``n`` (>= 0) as a protobuf varint."""
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


class _SampleEncoding:
    """The scalars of a logged sample as one serialised ``Event`` holding a ``Summary``: every tag's bytes are fixed
    for a run, so a sample is its values (environment 0's components in the logged units, then the batch percentiles
    of the errors) packed between them with one ``struct.pack``. The same bytes as torch's ``add_summary`` of a
    ``Summary`` of ``Summary.Value(tag, simple_value)`` entries in that order (protobuf's encoding: a Value is field
    1 of Summary, its tag field 1, simple_value field 2, a 32-bit float; the Event's wall_time is field 1, a double,
    its step field 2, a varint left out when 0, its summary field 5)."""

    def __init__(self, signals: Mapping[str, tuple[Tensor, tuple[str, ...]]]) -> None:
        self.names = tuple(signals)
        self.bands = tuple(n for n in _BANDS if n in signals and signals[n][0].shape[0] > 1)
        tags = [t for name, (_, comps) in signals.items() for t in _tags(name, comps)]
        tags += [f"batch/{name}_{comp}/{stat}" for name in self.bands for stat in ("p05", "p50", "p95")
                 for comp in signals[name][1]]
        self.scale = torch.cat([_scale(name, comps) for name, (_, comps) in signals.items()])
        prefixes = []
        for tag in tags:
            t = tag.encode()
            value = b"\x0a" + _varint(len(t)) + t + b"\x15"  # tag (field 1, bytes), simple_value (field 2, float)
            prefixes.append(b"\x0a" + _varint(len(value) + 4) + value)
        self.prefixes = prefixes
        self.format = "<" + "".join(f"{len(p)}sf" for p in prefixes)

    def values(self, signals: Mapping[str, tuple[Tensor, tuple[str, ...]]]) -> Tensor:
        """The sample's values [m] (float64, on the signals' device), in the order of the tags. A
        :class:`~hsuav_torch.sim.result.Sample` gives environment 0's row of each of its blocks."""
        if isinstance(signals, Sample):
            first = torch.cat([value[0] for value, _ in signals.blocks])
        else:
            first = torch.cat([value[0] for value, _ in signals.values()])
        parts = [first.to(torch.float64) * self.scale.to(first.device)]
        for name in self.bands:  # rows p05, p50, p95, components along them
            v = signals[name][0].double()
            parts.append(torch.quantile(v * (180.0 / math.pi), _QUANTILES.to(v.device), dim=0).flatten())
        return torch.cat(parts)

    def events(self, samples: Sequence[tuple[int, float, Tensor]]) -> list[bytes]:
        """Serialised events of ``samples`` (step, wall time [s], values [m]), their values taken together."""
        rows = torch.stack([v for _, _, v in samples]).to(torch.float32).cpu().tolist()  # out of range: inf
        out = []
        for (step, wall, _), values in zip(samples, rows):
            summary = struct.pack(self.format, *(x for pair in zip(self.prefixes, values) for x in pair))
            head = b"\x09" + struct.pack("<d", wall) + (b"\x10" + _varint(step) if step else b"")
            out.append(head + b"\x2a" + _varint(len(summary)) + summary)
        return out


class _FileWriter(FileWriter):
    """torch's ``FileWriter`` over an :class:`~.event_file.EventFile`: events written where they are made, with a
    vectorised checksum, instead of through tensorboard's writer thread (whose pure-Python CRC holds the GIL while the
    run waits; docs/performance.md)."""

    def __init__(self, log_dir: str) -> None:  # not FileWriter's: it would open the threaded writer
        self.event_writer = EventFile(log_dir)


class _SummaryWriter(SummaryWriter):
    """``SummaryWriter`` whose events go to an :class:`~.event_file.EventFile` (:class:`_FileWriter`)."""

    def _get_file_writer(self) -> FileWriter:
        if self.all_writers is None or self.file_writer is None:
            self.file_writer = _FileWriter(self.log_dir)
            self.all_writers = {self.file_writer.get_logdir(): self.file_writer}
        return self.file_writer


class TensorBoardLogger:
    """Writes a run to TensorBoard event files under ``log_dir``, live: :meth:`log_sample` is called by the simulation
    at every logged sample and the events reach the disk every ``flush_s`` seconds of wall time, so TensorBoard
    shows the run while it goes.

    Tags (docs/tensorboard.md has the glossary with units): ``<signal>/<component>`` for environment 0 (angles in
    deg, rates in deg/s; the step is the simulated time in ms), ``weights/W3/w<i>_<j>`` per-element traces (shown
    together, one chart per output, in the Custom Scalars dashboard) and ``weights/W3`` histograms of environment
    0's adapted tensors (likewise ``V3``, ``W2``, ...), ``weights/<loop>/<tensor>_norm``, ``batch/<error>/p05``,
    ``p50``, ``p95`` percentiles over the Monte-Carlo set, ``figures/<name>`` images, the run's metrics as a text
    summary, and the HParams records: the run's configuration from its start (:meth:`log_hparams_start`), its
    metrics and status at its end (:meth:`log_hparams_end`). ``weight_elements=False`` leaves out the per-element
    traces (and their charts): the adapted tensors then appear as histograms and norms only.
    """

    def __init__(self, log_dir: Path, flush_s: float = 5.0, weight_elements: bool = True) -> None:
        self.log_dir, self.weight_elements = Path(log_dir), weight_elements
        self.writer = _SummaryWriter(log_dir=str(log_dir))
        self.flush_s, self._flushed = flush_s, time.monotonic()
        self._layout_written = False
        self._sample: _SampleEncoding | None = None
        self._pending: list[tuple[int, float, Tensor]] = []  # samples not yet encoded: (step, wall time, values)

    def log_sample(self, t: float, signals: Mapping[str, tuple[Tensor, tuple[str, ...]]]) -> None:
        """One logged sample at time ``t`` (s): ``signals`` maps a name to (values [B, n], component names), as the
        simulation records them (a :class:`~hsuav_torch.sim.result.Sample`, or a dict). Writes environment 0's
        components and the batch percentiles of the errors."""
        step = round(t * 1000.0)
        if not self.weight_elements:  # the adapted tensors then appear as histograms and norms only
            signals = {k: v for k, v in signals.items() if not _WEIGHTS.match(k)}
        if not self._layout_written:
            self.writer.add_custom_scalars(_layout(signals))
            self._layout_written = True
        # Every scalar of the sample in one event (what add_scalar writes, one summary value per tag, but ~170 values
        # per sample as one event instead of ~170 events), encoded from the tags' bytes (fixed per run) and the values
        # gathered in one tensor: no Python object per value. The values are kept and the samples since the last
        # flush encoded together at the next one.
        if self._sample is None or self._sample.names != tuple(signals):
            self._encode_pending()
            self._sample = _SampleEncoding(signals)
        self._pending.append((step, time.time(), self._sample.values(signals)))
        if time.monotonic() - self._flushed >= self.flush_s:
            self._encode_pending()
            self.writer.flush()
            self._flushed = time.monotonic()

    def _encode_pending(self) -> None:
        """Write the samples not yet encoded to the event file."""
        if self._pending:
            events = self.writer._get_file_writer().event_writer
            for data in self._sample.events(self._pending):
                events.add_serialized(data)
            self._pending = []

    def log_signals(self, result: SimResult) -> None:
        """Every logged sample of a finished ``result``, as :meth:`log_sample` writes them during a run."""
        for i, t in enumerate(result.time.tolist()):
            self.log_sample(t, {k: (v[i], result.components[k]) for k, v in result.signals.items()})

    def log_histograms(self, result: SimResult, histograms: int = 50) -> None:
        """Histograms (``histograms`` evenly spaced samples) of every adapted tensor of environment 0:
        ``weights/W3`` (the paper's Fig. 7), ``weights/V3``, ``weights/W2``, ... (centres and widths of the fully
        tuned RBF as their change from the initial grid)."""
        steps = (result.time * 1000.0).round().long().tolist()
        for name, sig in result.signals.items():
            m = _WEIGHTS.match(name)
            if not m:
                continue
            w, n = sig[:, 0].double(), sig.shape[0]
            for i in sorted({round(k * (n - 1) / max(histograms - 1, 1)) for k in range(min(histograms, n))}):
                self.writer.add_histogram(f"weights/{m.group(1)}", w[i], steps[i])

    def log_summary(self, summary: dict) -> None:
        """The run's metrics (metrics.json's batch statistics) as one markdown table in the Text dashboard."""
        lines = ["| metric | mean | std | p50 | p95 | max |", "|---|---|---|---|---|---|"]
        blocks = [(f"{ch} {name}", stats) for ch, block in summary["channels"].items() for name, stats in block.items()]
        blocks += list(summary["control"].items())
        for label, st in blocks:
            lines.append(f"| {label} | " + " | ".join(_fmt(st[k]) for k in ("mean", "std", "p50", "p95", "max")) + " |")
        head = (f"{summary['n_envs']} environments, {summary['n_diverged']} diverged, "
                f"{'partial (stopped at t = %.3f s)' % summary['t_end_s'] if summary['partial'] else 'complete'}, "
                f"{summary['wall_time_s']:.1f} s wall")
        warnings = "".join(f"\n\n**Warning**: {w}" for w in summary.get("warnings", ()))
        self.writer.add_text("summary", head + warnings + "\n\n" + "\n".join(lines), 0)

    def log_hparams_start(self, hp: dict) -> None:
        """The HParams records of the run's start, on disk at once: its configuration ``hp`` (name -> bool, number
        or string; other values are left out), the session's start time, and the experiment, which names the
        hyper-parameters and every metric :meth:`log_hparams_end` may write. TensorBoard then lists the run with its
        configuration while it goes."""
        start = plugin_data_pb2.SessionStartInfo(start_time_secs=time.time())
        infos = []
        for name, v in hp.items():
            info = api_pb2.HParamInfo()
            if _hparam_value(info, start, name, v):
                infos.append(info)
        experiment = api_pb2.Experiment(hparam_infos=infos, time_created_secs=start.start_time_secs,
                                        metric_infos=[api_pb2.MetricInfo(name=api_pb2.MetricName(tag=m))
                                                      for m in _HPARAM_METRICS])
        fw, data = self.writer._get_file_writer(), plugin_data_pb2.HParamsPluginData
        fw.add_summary(_hparams_summary(metadata.EXPERIMENT_TAG, data(experiment=experiment)))
        fw.add_summary(_hparams_summary(metadata.SESSION_START_INFO_TAG, data(session_start_info=start)))
        self.writer.flush()

    def log_hparams_end(self, summary: dict | None) -> None:
        """The HParams records of the run's end: its metrics (:func:`hparam_metrics` of its metrics.json content
        ``summary``, as scalars at step 0) and the session's status and end time. The status is success when the run
        reached its end with an environment that did not diverge; failure when it stopped early (interrupted,
        pruned) or every environment diverged, and for a run that raised (``summary`` None: no metrics)."""
        ok = summary is not None and not summary["partial"] and summary["n_diverged"] < summary["n_envs"]
        if summary is not None:
            for k, v in hparam_metrics(summary).items():
                self.writer.add_scalar(k, v, 0)
        end = plugin_data_pb2.SessionEndInfo(status=api_pb2.Status.Value("STATUS_SUCCESS" if ok else "STATUS_FAILURE"),
                                             end_time_secs=time.time())
        self.writer._get_file_writer().add_summary(
            _hparams_summary(metadata.SESSION_END_INFO_TAG, plugin_data_pb2.HParamsPluginData(session_end_info=end)))

    def log_figure_png(self, tag: str, path: Path) -> None:
        """A PNG written by :mod:`.figures`, as the image ``figures/<tag>``: the file's bytes as they are (TensorBoard
        shows PNG data, so decoding the file and encoding it again would be wasted work)."""
        data = Path(path).read_bytes()
        if data[:8] != _PNG_SIGNATURE or data[12:16] != b"IHDR" or len(data) < 26 or data[25] not in _PNG_CHANNELS:
            raise ValueError(f"{path} is not a PNG file")
        width, height, _, color_type = struct.unpack(">IIBB", data[16:26])
        image = Summary.Image(height=height, width=width, colorspace=_PNG_CHANNELS[color_type],
                              encoded_image_string=data)
        self.writer._get_file_writer().add_summary(Summary(value=[Summary.Value(tag=f"figures/{tag}", image=image)]), 0)

    def close(self) -> None:
        """Flush and close the event file."""
        self._encode_pending()
        self.writer.flush()
        self.writer.close()
