"""The recorder's file writer: telemetry to MCAP (the record) and Rerun ``.rrd`` (the view).

:class:`RecordingWriter` takes the telemetry pairs ``(node, record)`` of a run
(every record a dict with ``"ch"``, the channel, and usually ``"t"``, the
simulated time in seconds) and writes them as they come.

MCAP file (the record; Foxglove opens it)
-----------------------------------------
* **One MCAP channel per (node, channel)**, topic ``/<node>/<ch>`` without
  repeating the node (:func:`jitterloop.protocol.recording.topic_for`:
  ``/controller/control``, ``/bus``, ``/bus/error``, ``/plant/init``; format 1
  had ``/bus/bus``), message encoding ``json``, channel metadata
  ``{"node": node, "ch": ch}`` (what readers go by). The message is the record
  itself, unchanged, so reading it back gives the same dict.
* **The log**: channel ``/log``, schema ``foxglove.Log`` (:data:`LOG_SCHEMA`,
  Foxglove's Log panel opens it): every ``drop`` record also becomes a
  ``WARNING`` line there, and :meth:`RecordingWriter.log` adds any other
  (the recorder service's own). Readers keep it apart from the records.
* **Attachments**: ``protocol/jitterloop.dbc`` (the wire contract the frames
  of ``/bus`` decode with), ``config/run.json`` (the metadata below, as one
  JSON document), ``config/scenario.json`` (when the metadata holds a
  ``scenario``) and whatever the caller adds (the recorder service adds its
  TOML configuration as ``config/services.toml``).
* **One schema per channel name** ``jitterloop.<ch>``, encoding ``jsonschema``
  (draft 2020-12), built from :data:`CHANNEL_FIELDS`; a channel not in the
  table gets the permissive fallback schema (``ch`` and ``t`` typed, anything
  else allowed), so a new channel needs no code. Every schema allows extra
  fields and types keys starting with ``wall_`` (wall-clock stamps of the
  wall runtime) as numbers.
* **Values**: JSON numbers are written with ``repr`` precision, so floats read
  back bit for bit. ``bytes`` become lowercase hex strings (and stay strings on
  reading). Non-finite floats, which JSON cannot hold, become the strings
  ``"NaN"``, ``"Infinity"``, ``"-Infinity"`` (the protobuf JSON mapping's
  convention) and :func:`jitterloop.analysis.recording.read_recording` turns them back
  into floats. numpy scalars and arrays are converted to Python values.
* **Times**: ``log_time = publish_time = round(t * 1e9)``, the record's
  *simulated* time in nanoseconds (not Unix time: Foxglove shows the run from
  1970-01-01 00:00:00). A record without a finite ``t`` gets the last time
  seen. Wall-clock stamps stay inside the message (keys ``wall_*``).
  ``sequence`` is the writer's arrival counter, which breaks ties.
* **Metadata record** ``jitterloop.run``: the ``metadata`` dict given to the
  writer (the run configuration) as plain strings (a string as it is, any
  other value as JSON text), plus ``format = jitterloop-recording/2``; the
  record ``jitterloop.run.types`` names the keys whose text is JSON
  (:mod:`jitterloop.protocol.recording`). Analysis reads ``h`` (sampling
  period, required), ``plant`` (preset name, for the ISE), ``order``,
  ``model``, ``delay``, ``delay_bound``, ``delay_file`` and ``bitrate``.
* **Chunks**: a chunk closes when it holds ``chunk_size`` bytes (16 KiB by
  default) or spans ``chunk_span`` seconds of simulated time (5 s by
  default), whichever comes first; the closed chunk is written and the file
  flushed to the operating system at once. Chunks are zstd-compressed with
  CRC-32 of their contents; the data section has a CRC too.

What a crash loses
------------------
A process crash (``kill -9``) loses only the open chunk: at most
``chunk_size`` bytes or ``chunk_span`` s of simulated time of telemetry, about
15 samples of the second-order loop on a wall clock. Everything before it is
on disk; the file then lacks its summary and footer, and
:func:`jitterloop.analysis.recording.read_recording` reads it with a warning (it walks
the file sequentially, keeps every complete chunk whose CRC holds, and says
where it stopped). A power cut may lose more (the writer ``fsync``s only when it closes a file, and
not at all with ``durable=False``).
The ``.rrd`` is written in batches of :data:`RERUN_BATCH` points and lacks
its footer after a crash (``rerun rrd verify`` then fails): the MCAP is the
record, the ``.rrd`` is the view.

Rerun file (the view)
---------------------
Application id ``jitterloop``. Timelines: ``sim_time`` (a duration, seconds of
simulated time), ``sample`` (the sample index ``k``; not on ``/bus/load``) and,
for wall-clock runs (metadata ``clock = wall``), ``wall_time`` (a timestamp:
the metadata's ``wall_start``, else the moment the writer opened, plus
``t / speed``). The run's configuration is in the recording as
``/run/config`` (a text document, the metadata as JSON) and ``/run``
(``AnyValues``), both static. Each series is styled once, statically, with
the names and colours of :data:`jitterloop.protocol.recording.SERIES` (the
report's figures use the same): ``r``, ``u`` and ``u_applied`` are
``SeriesLines`` with step interpolation (``StepAfter``: held until the next
value), ``y`` and ``tau`` are ``SeriesPoints`` (samples). Scalar entities:

==================== ==================================================
``/loop/y``          measured output ``y(k)`` at ``t_sample`` (control)
``/loop/r``          reference ``r(k)`` at ``t_sample`` (control)
``/loop/u``          control signal ``u(k)`` at ``t_sample`` (control)
``/loop/u_applied``  ``u(k)`` at its actuation instant ``t`` (applied):
                     the input the plant sees, a staircase
``/loop/tau``        sampling-to-actuation delay ``t - t_sample`` of
                     ``applied``, at ``t_sample``
``/rls/theta/<name>`` RLS estimate ``a1.., b1..`` at ``t_sample``
``/bus/load``        bus utilisation over the last ``bus_load_window`` s:
                     sum of ``bits`` of ``bus`` records / (bitrate x window)
==================== ==================================================

Loops whose nodes are not named plainly ``controller``/``actuator`` (a second
loop on the same bus, ``controller_l2``) go to ``/loop_l2/...`` and
``/rls_l2/theta/...`` (the node name's suffix after the role). The default
blueprint lays out one time-series view per row: output with reference,
control signal, delay, parameter estimates, bus load.

Both paths must be new: the writer never overwrites a file
(:class:`FileExistsError` naming it). The service processes' own log files
go into a closed recording with :func:`add_service_logs` (``jitterloop run``
does it for its run).
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
import uuid
from importlib import resources
from pathlib import Path

import numpy as np

from jitterloop.protocol.codec import DBC_RESOURCE
from jitterloop.protocol.recording import (
    LOG_LEVELS,
    LOG_SCHEMA_NAME,
    LOG_TOPIC,
    METADATA_NAME,
    METADATA_TYPES_NAME,
    PARAMETER_COLOURS,
    RECORDING_FORMAT,
    SERIES,
    encode_metadata,
    topic_for,
)

__all__ = [
    "CHUNK_SIZE",
    "CHUNK_SPAN",
    "CHANNEL_FIELDS",
    "FALLBACK_SCHEMA",
    "METADATA_NAME",
    "FORMAT",
    "LOG_SCHEMA",
    "RERUN_BATCH",
    "RecordingWriter",
    "add_service_logs",
    "channel_schema",
    "topic_for",
    "encode_record",
]

#: Default bytes of messages per chunk.
CHUNK_SIZE = 16 * 1024
#: Default simulated seconds per chunk at most (what a crash can lose).
CHUNK_SPAN = 5.0

#: Format tag stored in the metadata record (:data:`jitterloop.protocol.recording.RECORDING_FORMAT`).
FORMAT = RECORDING_FORMAT
#: Rerun points buffered before one columnar send.
RERUN_BATCH = 4096

_REAL = "real"  # a float; non-finite as "NaN"/"Infinity"/"-Infinity"
_INT = "int"
_STR = "str"
_HEX = "hex"  # bytes as a lowercase hex string
_REALS = "reals"  # list of floats
_ANY = "any"

#: The known channels: field -> type (``real``, ``int``, ``str``, ``hex``,
#: ``reals``, ``any``); a trailing ``?`` marks a field that may be absent.
#: ``ch`` (the channel name) and ``t`` (simulated time, s) are in every one.
CHANNEL_FIELDS: dict[str, dict[str, str]] = {
    # sensor: sample k taken at t, sent at t_sent
    "sample": {"k": _INT, "t_sent": _REAL, "y": _REAL},
    # controller: RLS update and pole-placement design for sample k
    "control": {
        "k": _INT, "t_sample": _REAL, "r": _REAL, "y": _REAL, "u": _REAL, "theta": _REALS,
        "R": _REALS, "S": _REALS, "T": _REALS, "singular": _INT, "clipped": _INT, "trace_P": _REAL,
    },
    # actuator: u(k) applied at t
    "applied": {"k": _INT, "t_sample": _REAL, "u": _REAL},
    # bus: a frame delivered at t (k = -1 for background traffic)
    "bus": {
        "id": _INT, "sender": _STR, "k": _INT, "t_sample": _REAL, "t_queued": _REAL, "t_start": _REAL,
        "bits": _INT, "retries": _INT, "data": _HEX, "t_deliver?": _REAL,
    },
    # bus: a bit error destroyed a frame at bit `bit`; `lost` s of bus time
    "bus_error": {"id": _INT, "sender": _STR, "k": _INT, "bit": _INT, "lost": _REAL},
    # any node: a frame dropped, with the reason
    "drop": {"node": _STR, "reason": _STR, "detail?": _ANY},
    # plant: initial state
    "plant_init": {"x": _REALS},
}

_REAL_SCHEMA = {
    "type": ["number", "string"],
    "pattern": "^(NaN|-?Infinity)$",
    "description": "a number; non-finite values as the strings NaN, Infinity, -Infinity",
}
_TYPE_SCHEMA = {
    _REAL: _REAL_SCHEMA,
    _INT: {"type": "integer"},
    _STR: {"type": "string"},
    _HEX: {"type": "string", "contentEncoding": "base16", "pattern": "^([0-9a-f]{2})*$"},
    _REALS: {"type": "array", "items": _REAL_SCHEMA},
    _ANY: {},
}
_DRAFT = "https://json-schema.org/draft/2020-12/schema"


def _object_schema(ch: str, fields: dict[str, str], description: str) -> dict:
    props = {"ch": {"type": "string", "const": ch}, "t": dict(_REAL_SCHEMA, description="simulated time, s")}
    required = ["ch"]
    for name, kind in fields.items():
        optional = name.endswith("?")
        name = name.rstrip("?")
        props[name] = _TYPE_SCHEMA[kind]
        if not optional:
            required.append(name)
    if ch in CHANNEL_FIELDS:
        required.insert(1, "t")
    return {
        "$schema": _DRAFT,
        "title": f"jitterloop.{ch}",
        "description": description,
        "type": "object",
        "properties": props,
        "patternProperties": {"^wall_": _REAL_SCHEMA},
        "required": required,
        "additionalProperties": True,
    }


#: JSON schema of the log channel, Foxglove's ``foxglove.Log`` (its JSON encoding: ``timestamp`` as
#: ``{sec, nsec}``, ``level`` a ``foxglove.LogLevel`` number 0..5).
LOG_SCHEMA = {
    "$schema": _DRAFT,
    "title": LOG_SCHEMA_NAME,
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "title": "time", "description": "Timestamp of log message",
                      "properties": {"sec": {"type": "integer", "minimum": 0},
                                     "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}},
        "level": {"title": "foxglove.LogLevel", "description": "Log level",
                  "oneOf": [{"title": k, "const": v} for k, v in LOG_LEVELS.items()]},
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}

#: Schema of a channel that is not in :data:`CHANNEL_FIELDS` (``ch`` filled in).
FALLBACK_SCHEMA = _object_schema("?", {}, "jitterloop telemetry of a channel without a declared schema")


def channel_schema(ch: str) -> dict:
    """JSON schema of channel ``ch``: from :data:`CHANNEL_FIELDS`, else the permissive fallback.

    Examples
    --------
    >>> s = channel_schema("applied")
    >>> s["title"], s["required"]
    ('jitterloop.applied', ['ch', 't', 'k', 't_sample', 'u'])
    >>> channel_schema("new_thing")["required"]
    ['ch']
    """
    if ch in CHANNEL_FIELDS:
        return _object_schema(ch, CHANNEL_FIELDS[ch], f"jitterloop telemetry channel {ch!r}")
    return _object_schema(ch, {}, FALLBACK_SCHEMA["description"])


def _default(obj):
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return bytes(obj).hex()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"telemetry value of type {type(obj).__name__} is not JSON-serialisable: {obj!r}")


def _finite(obj):
    """The record with non-finite floats as strings (the slow path, rare)."""
    if isinstance(obj, float):
        if math.isfinite(obj):
            return obj
        return "NaN" if math.isnan(obj) else ("Infinity" if obj > 0 else "-Infinity")
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (np.ndarray, np.generic)):
        return _finite(obj.tolist() if isinstance(obj, np.ndarray) else obj.item())
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return bytes(obj).hex()
    return obj


_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False, default=_default)


def encode_record(record: dict) -> bytes:
    """The JSON bytes of one record (see the module notes for the value mapping).

    Examples
    --------
    >>> encode_record({"ch": "x", "t": 0.1, "y": float("nan"), "data": b"\\x01\\xff"})
    b'{"ch":"x","t":0.1,"y":"NaN","data":"01ff"}'
    """
    try:
        text = _ENCODER.encode(record)
    except ValueError:
        text = _ENCODER.encode(_finite(record))
    return text.encode()


def _loop_suffix(node: str) -> str:
    for role in ("controller", "actuator", "sensor"):
        if node.startswith(role):
            rest = node[len(role):].lstrip("_-.:/")
            return f"_{rest}" if rest else ""
        if node.endswith(role):  # "l2_controller": a loop of a shared bus
            rest = node[: -len(role)].rstrip("_-.:/")
            return f"_{rest}" if rest else ""
    return f"_{node}"


def _param_names(p: int, n) -> list[str]:
    n = p // 2 if n is None else int(n)
    return [f"a{i + 1}" for i in range(n)] + [f"b{i + 1}" for i in range(p - n)]


def _reserve(path: Path):
    try:
        return open(path, "xb")
    except FileExistsError:
        raise FileExistsError(f"recording {path} already exists: choose a new name (nothing was overwritten)") from None


def _rgb(hex_colour: str) -> list[int]:
    return [int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)]


class _RerunSink:
    """Buffers scalar series per entity; sends them as columns in batches."""

    def __init__(self, path: Path, metadata: dict):
        import rerun as rr  # imported here: the MCAP writer must not need Rerun

        self.rr = rr
        self.path = path
        self.bitrate = float(metadata.get("bitrate", 500_000))
        self.window = float(metadata.get("bus_load_window", metadata.get("h", 1.0)))
        self.order = metadata.get("order")
        self.wall = metadata.get("clock") == "wall"
        self.speed = float(metadata.get("speed", 1.0) or 1.0)
        # wall time of simulated t = 0: the wall runtime's start epoch if the metadata has it, else now (the
        # recorder opens the file at the run's setup, a fraction of a second before its start)
        self.epoch = float(metadata.get("wall_start", time.time()))
        self.series: dict[str, tuple[list[float], list[int], list[float]]] = {}
        self.styled: set[str] = set()
        self.pending = 0
        self.loops: dict[str, int] = {}  # loop suffix -> number of parameters
        self.last_u: dict[str, float] = {}
        self.bus_window: list[tuple[float, int]] = []
        self.bus_head = 0
        self.bus_bits = 0
        rid = str(metadata.get("run_id") or metadata.get("recording_id") or uuid.uuid4())
        self.rec = rr.RecordingStream("jitterloop", recording_id=rid)
        self.rec.save(str(path), default_blueprint=self.blueprint({"": 0}))
        # the run's configuration, in the recording (static: it holds on every timeline)
        text = json.dumps(metadata, default=_default, indent=1, sort_keys=True)
        self.rec.log("/run/config", rr.TextDocument(text, media_type="text/plain"), static=True)
        flat = {str(k): (v if isinstance(v, (str, int, float, bool)) else json.dumps(v, default=_default))
                for k, v in metadata.items() if k not in ("taus",)}
        if flat:
            self.rec.log("/run", rr.AnyValues(**flat), static=True)

    # -- layout ----------------------------------------------------------
    def blueprint(self, loops: dict[str, int]):
        import rerun.blueprint as rrb

        views = []
        for sfx in sorted(loops):
            tag = f" ({sfx[1:]})" if sfx else ""
            views += [
                rrb.TimeSeriesView(name=f"Output y and reference r{tag}", origin=f"/loop{sfx}",
                                   contents=[f"/loop{sfx}/y", f"/loop{sfx}/r"]),
                rrb.TimeSeriesView(name=f"Control signal u{tag}", origin=f"/loop{sfx}",
                                   contents=[f"/loop{sfx}/u", f"/loop{sfx}/u_applied"]),
                rrb.TimeSeriesView(name=f"Delay tau (s){tag}", origin=f"/loop{sfx}", contents=[f"/loop{sfx}/tau"]),
                rrb.TimeSeriesView(name=f"Parameter estimates{tag}", origin=f"/rls{sfx}/theta"),
            ]
        views.append(rrb.TimeSeriesView(name="Bus load (fraction of the bitrate)", origin="/bus",
                                        contents=["/bus/load"]))
        return rrb.Blueprint(rrb.Vertical(*views), collapse_panels=True)

    # -- styles ----------------------------------------------------------
    def _style(self, entity: str) -> None:
        """The entity's series style, logged once (static), from :data:`SERIES`."""
        rr = self.rr
        leaf = entity.rsplit("/", 1)[-1]
        tag = ""
        head = entity.split("/")[1]
        if head.startswith(("loop_", "rls_")):
            tag = f" ({head.split('_', 1)[1]})"
        if "/theta/" in entity:
            names = _param_names(max(self.loops.get(head[3:], 0), 1), self.order)
            i = names.index(leaf) if leaf in names else 0
            style = rr.SeriesLines(colors=[_rgb(PARAMETER_COLOURS[i % len(PARAMETER_COLOURS)])], names=[leaf + tag])
        elif leaf in ("r", "u", "u_applied"):  # held between samples: drawn as a staircase
            name, colour = SERIES[leaf]
            style = rr.SeriesLines(colors=[_rgb(colour)], names=[name + tag], interpolation_mode="StepAfter")
        elif leaf in ("y", "tau"):  # samples: points
            name, colour = SERIES[leaf]
            style = rr.SeriesPoints(colors=[_rgb(colour)], names=[name + tag], markers=["circle"], marker_sizes=[2.0])
        else:
            name, colour = SERIES["bus_load"]
            style = rr.SeriesLines(colors=[_rgb(colour)], names=[name])
        self.rec.log(entity, style, static=True)
        self.styled.add(entity)

    # -- data ------------------------------------------------------------
    def _point(self, entity: str, t, v, k=-1) -> None:
        t, v, k = float(t), float(v), int(k)  # raises on a malformed record before anything is buffered
        s = self.series.get(entity)
        if s is None:
            s = self.series[entity] = ([], [], [])
        s[0].append(t)
        s[1].append(k)
        s[2].append(v)
        self.pending += 1

    def add(self, node: str, rec: dict) -> None:
        ch = rec.get("ch")
        try:
            if ch == "control":
                sfx = _loop_suffix(node)
                t, k = rec["t_sample"], rec.get("k", -1)
                base = f"/loop{sfx}"
                y, r, u = float(rec["y"]), float(rec["r"]), float(rec["u"])
                theta = rec.get("theta") or ()
                self._point(f"{base}/y", t, y, k)
                self._point(f"{base}/r", t, r, k)
                self._point(f"{base}/u", t, u, k)
                self.loops[sfx] = len(theta)
                for name, v in zip(_param_names(len(theta), self.order), theta):
                    self._point(f"/rls{sfx}/theta/{name}", t, v, k)
            elif ch == "applied":
                sfx = _loop_suffix(node)
                k = rec.get("k", -1)
                self._point(f"/loop{sfx}/tau", rec["t_sample"], rec["t"] - rec["t_sample"], k)
                self._point(f"/loop{sfx}/u_applied", rec["t"], rec["u"], k)
            elif ch == "bus":
                t, bits = float(rec["t"]), int(rec["bits"])
                w = self.bus_window
                w.append((t, bits))
                self.bus_bits += bits
                while w[self.bus_head][0] <= t - self.window:
                    self.bus_bits -= w[self.bus_head][1]
                    self.bus_head += 1
                if self.bus_head > 4096:
                    del w[: self.bus_head]
                    self.bus_head = 0
                self._point("/bus/load", t, self.bus_bits / (self.bitrate * self.window))
        except (KeyError, TypeError, ValueError):
            return  # a malformed record is in the MCAP as it came; the view skips it
        if self.pending >= RERUN_BATCH:
            self.send()

    def send(self) -> None:
        rr = self.rr
        for entity, (ts, ks, vs) in self.series.items():
            if ts:
                if entity not in self.styled:
                    self._style(entity)
                t = np.asarray(ts, float)
                indexes = [rr.TimeColumn("sim_time", duration=t)]
                if entity != "/bus/load":  # a bus frame is of no one sample (background traffic)
                    indexes.append(rr.TimeColumn("sample", sequence=np.asarray(ks, np.int64)))
                if self.wall:
                    indexes.append(rr.TimeColumn("wall_time", timestamp=self.epoch + t / self.speed))
                self.rec.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=np.asarray(vs, float)))
                ts.clear()
                ks.clear()
                vs.clear()
        self.pending = 0

    def close(self) -> None:
        self.send()
        if set(self.loops) - {""}:
            self.rec.send_blueprint(self.blueprint(self.loops), make_active=True, make_default=True)
        self.rec.flush()
        self.rec.disconnect()


class RecordingWriter:
    """Write a run's telemetry to an MCAP file and, optionally, a Rerun ``.rrd``.

    Parameters
    ----------
    mcap_path : str or Path
        The MCAP file to create (must not exist).
    rrd_path : str or Path, optional
        The Rerun file to create (must not exist); none by default.
    metadata : dict
        The run configuration, stored in the MCAP metadata record
        ``jitterloop.run`` (plain strings; non-strings as JSON text, named in
        ``jitterloop.run.types``) and as the attachment ``config/run.json``. Keys read back by analysis:
        ``h`` (required there), ``plant``, ``order``, ``model``, ``delay``,
        ``delay_bound``, ``delay_file``; by the Rerun view: ``bitrate``
        (bit/s, default 500 000), ``bus_load_window`` (s, default ``h`` or 1),
        ``order``, ``run_id`` (the Rerun recording id).
    chunk_size : int
        Bytes of messages per MCAP chunk (a crash loses at most one chunk).
    chunk_span : float
        Seconds of simulated time per chunk at most.
    durable : bool
        ``fsync`` the MCAP when it is closed (default; off for batches that
        can be re-run, where it costs more than the write itself).
    attachments : dict, optional
        More files to store: name to ``bytes``/``str`` or to
        ``(media_type, data)``; the DBC and the configuration are always stored.

    Raises
    ------
    FileExistsError
        If either path exists (nothing is overwritten; the caller picks a new
        name).

    Notes
    -----
    :meth:`add` is thread-safe (one lock); a Zenoh callback should only
    enqueue, and the runtime thread calls :meth:`add`. See the module notes
    for the file layout and what a crash loses.

    Examples
    --------
    >>> import tempfile, os
    >>> d = tempfile.mkdtemp()
    >>> with RecordingWriter(os.path.join(d, "run.mcap"), metadata={"h": 0.33}) as w:
    ...     w.add("sensor", {"ch": "sample", "k": 0, "t": 0.0, "t_sent": 0.0, "y": 0.0})
    >>> w.count
    1
    """

    def __init__(self, mcap_path, rrd_path=None, metadata: dict | None = None, *, chunk_size: int = CHUNK_SIZE,
                 chunk_span: float = CHUNK_SPAN, durable: bool = True, attachments: dict | None = None):
        from mcap.writer import CompressionType, Writer

        if chunk_size <= 0 or not chunk_span > 0:
            raise ValueError(f"chunk_size and chunk_span must be positive, got {chunk_size} and {chunk_span}")
        self.mcap_path = Path(mcap_path)
        self.rrd_path = None if rrd_path is None else Path(rrd_path)
        self.metadata = dict(metadata or {})
        self.durable = bool(durable)
        for p in (self.mcap_path, self.rrd_path):
            if p is not None and p.exists():
                raise FileExistsError(f"recording {p} already exists: choose a new name (nothing was overwritten)")
        self.chunk_size = int(chunk_size)
        self.chunk_span_ns = int(chunk_span * 1e9)
        self._lock = threading.Lock()
        self._closed = False
        self._file = _reserve(self.mcap_path)
        self._rerun = None
        created = [self.mcap_path]
        try:
            if self.rrd_path is not None:
                _reserve(self.rrd_path).close()  # claim the name; Rerun writes into our empty file
                created.append(self.rrd_path)
                self._rerun = _RerunSink(self.rrd_path, self.metadata)
            self._mcap = Writer(self._file, chunk_size=1 << 40, compression=CompressionType.ZSTD,
                                enable_crcs=True, enable_data_crcs=True)
            self._mcap.start(profile="", library="jitterloop")
            plain, types = encode_metadata(dict(self.metadata, format=FORMAT), default=_default)
            self._mcap.add_metadata(METADATA_NAME, plain)
            self._mcap.add_metadata(METADATA_TYPES_NAME, types)
            for name, (media_type, data) in self._attachments(attachments).items():
                self._mcap.add_attachment(0, 0, name, media_type, data)
            self._mcap.flush()
        except BaseException:
            self._file.close()
            for p in created:  # only the files this writer just created, still (nearly) empty
                p.unlink(missing_ok=True)
            raise
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._log_channel: int | None = None
        self._seq = 0
        self._now = 0
        self._chunk_bytes = 0
        self._chunk_t0: int | None = None
        self.count = 0  #: records written
        self.logs = 0  #: log lines written (``/log``)
        self.errors: list[str] = []  #: what went wrong with the Rerun view (the MCAP is unaffected)

    def _attachments(self, extra: dict | None) -> dict:
        """The files stored in the recording: the DBC, the run configuration, then ``extra``."""
        out = {
            f"protocol/{DBC_RESOURCE}": ("text/plain",
                                         resources.files("jitterloop.protocol").joinpath(DBC_RESOURCE).read_bytes()),
            "config/run.json": ("application/json",
                                json.dumps(self.metadata, default=_default, indent=1, sort_keys=True).encode()),
        }
        if isinstance(self.metadata.get("scenario"), dict):
            out["config/scenario.json"] = ("application/json",
                                           json.dumps(self.metadata["scenario"], default=_default, indent=1).encode())
        for name, value in (extra or {}).items():
            media_type, data = value if isinstance(value, tuple) else ("application/octet-stream", value)
            out[str(name)] = (str(media_type), data.encode() if isinstance(data, str) else bytes(data))
        return out

    # -- context manager -------------------------------------------------
    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- writing ---------------------------------------------------------
    def _channel(self, node: str, ch: str) -> int:
        key = (node, ch)
        cid = self._channels.get(key)
        if cid is None:
            sid = self._schemas.get(ch)
            if sid is None:
                data = json.dumps(channel_schema(ch), separators=(",", ":")).encode()
                sid = self._schemas[ch] = self._mcap.register_schema(f"jitterloop.{ch}", "jsonschema", data)
            cid = self._channels[key] = self._mcap.register_channel(
                topic_for(node, ch), "json", sid, {"node": node, "ch": ch})
        return cid

    def _log_record(self, name: str, level: int, message: str, t_ns: int) -> None:
        if self._log_channel is None:
            sid = self._mcap.register_schema(LOG_SCHEMA_NAME, "jsonschema",
                                             json.dumps(LOG_SCHEMA, separators=(",", ":")).encode())
            self._log_channel = self._mcap.register_channel(LOG_TOPIC, "json", sid, {"kind": "log"})
        doc = {"timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}, "level": int(level),
               "message": message, "name": name, "file": "", "line": 0}
        data = json.dumps(doc, separators=(",", ":")).encode()
        self._mcap.add_message(self._log_channel, t_ns, data, t_ns, self._seq & 0xFFFFFFFF)
        self._seq += 1
        self.logs += 1
        self._chunk_bytes += len(data) + 31

    def log(self, name: str, level: str | int, message: str, t: float | None = None) -> None:
        """Write one log line to the ``/log`` channel (``foxglove.Log``; thread-safe).

        Parameters
        ----------
        name : str
            The node or service that says it.
        level : str or int
            ``DEBUG``, ``INFO``, ``WARNING``, ``ERROR``, ``FATAL`` (or 0..5).
        message : str
        t : float, optional
            Simulated time, s (default: the last time written).
        """
        lv = LOG_LEVELS.get(str(level).upper()) if isinstance(level, str) else int(level)
        if lv is None or not 0 <= lv <= 5:
            raise ValueError(f"log level: expected one of {', '.join(LOG_LEVELS)} or 0..5, got {level!r}")
        with self._lock:
            if self._closed:
                raise ValueError(f"recording {self.mcap_path} is closed")
            t_ns = self._now if t is None or not math.isfinite(t) else max(0, round(t * 1e9))
            self._log_record(str(name), lv, str(message), t_ns)

    def add(self, node: str, record: dict) -> None:
        """Write one telemetry record of ``node`` (thread-safe)."""
        ch = record.get("ch")
        if not isinstance(ch, str) or not ch:
            raise ValueError(f"telemetry record of {node!r} without a channel name 'ch': {record!r}")
        data = encode_record(record)
        t = record.get("t")
        with self._lock:
            if self._closed:
                raise ValueError(f"recording {self.mcap_path} is closed")
            if isinstance(t, (int, float)) and math.isfinite(t):
                self._now = max(0, round(t * 1e9))
            cid = self._channel(str(node), ch)
            self._mcap.add_message(cid, self._now, data, self._now, self._seq & 0xFFFFFFFF)
            self._seq += 1
            self.count += 1
            self._chunk_bytes += len(data) + 31
            if ch == "drop":  # a drop is also a warning in the log (Foxglove's Log panel)
                detail = record.get("detail")
                self._log_record(str(record.get("node", node)), LOG_LEVELS["WARNING"],
                                 f"drop: {record.get('reason', '?')}" + (f" ({detail})" if detail not in (None, "") else ""),
                                 self._now)
            if self._chunk_t0 is None:
                self._chunk_t0 = self._now
            if self._chunk_bytes >= self.chunk_size or abs(self._now - self._chunk_t0) >= self.chunk_span_ns:
                self._flush_chunk()
            if self._rerun is not None:
                try:
                    self._rerun.add(str(node), record)
                except Exception as exc:  # the view must never cost the record
                    self._rerun_failed(exc)

    def _rerun_failed(self, exc: Exception) -> None:
        self.errors.append(f"Rerun view {self.rrd_path} abandoned: {type(exc).__name__}: {exc} "
                           "(the MCAP record goes on)")
        sink, self._rerun = self._rerun, None
        try:
            sink.rec.disconnect()
        except Exception:
            pass

    def add_many(self, records) -> None:
        """Write ``(node, record)`` pairs in order."""
        for node, rec in records:
            self.add(node, rec)

    def _flush_chunk(self) -> None:
        self._mcap.flush()  # closes the chunk, writes it and flushes the file to the OS
        self._chunk_bytes = 0
        self._chunk_t0 = None

    def flush(self) -> None:
        """Close the open chunk now and push it to the operating system."""
        with self._lock:
            if not self._closed:
                self._flush_chunk()

    def close(self) -> None:
        """Finish both files (summary, indexes, footers). Safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                if self._rerun is not None:
                    try:
                        self._rerun.close()
                    except Exception as exc:
                        self._rerun_failed(exc)
            finally:
                try:
                    self._mcap.finish()
                finally:
                    self._file.flush()
                    if self.durable:
                        os.fsync(self._file.fileno())
                    self._file.close()

    @property
    def closed(self) -> bool:
        return self._closed


def add_service_logs(path, logs: dict, level: str = "INFO") -> int:
    """Put the log files of a run's service processes into its closed recording.

    The file is rewritten (a new file beside it, then renamed over it, so a
    crash leaves the old one): every record as it was, plus each log file as
    the attachment ``logs/<service>.log`` and each of its lines as a
    ``foxglove.Log`` message on ``/log``, named after the service. The lines
    carry no simulated time (the processes print on wall time), so they are
    stamped at the end of the recording, in their order; a line holding
    ``error``/``Traceback`` is an ``ERROR``, one holding ``warning`` a ``WARNING``.

    Parameters
    ----------
    path : str or Path
        A complete recording (one with a summary).
    logs : dict
        Service name to its log file's path (a missing file is skipped).
    level : str
        Level of the other lines (default ``INFO``).

    Returns
    -------
    int
        Log lines added.
    """
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    path = Path(path)
    texts = {}
    for name, log in logs.items():
        try:
            texts[str(name)] = Path(log).read_bytes()
        except OSError:
            continue
    tmp = path.with_name(path.name + ".tmp")
    added = 0
    with open(path, "rb") as src, open(tmp, "xb") as dst:
        reader = make_reader(src, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None:
            raise ValueError(f"{path}: no summary (not closed): service logs are added to complete recordings only")
        w = Writer(dst, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True)
        w.start(profile="", library="jitterloop")
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        for a in reader.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        sids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        cids = {cid: w.register_channel(c.topic, c.message_encoding, sids.get(c.schema_id, 0), dict(c.metadata))
                for cid, c in summary.channels.items()}
        log_cid = next((cids[cid] for cid, c in summary.channels.items()
                        if summary.schemas.get(c.schema_id) is not None
                        and summary.schemas[c.schema_id].name == LOG_SCHEMA_NAME), None)
        end = seq = 0
        for _, channel, message in reader.iter_messages(log_time_order=False):
            w.add_message(cids[channel.id], message.log_time, message.data, message.publish_time, message.sequence)
            end = max(end, message.log_time)
            seq = max(seq, message.sequence + 1)
        if log_cid is None and texts:
            sid = w.register_schema(LOG_SCHEMA_NAME, "jsonschema", json.dumps(LOG_SCHEMA, separators=(",", ":")).encode())
            log_cid = w.register_channel(LOG_TOPIC, "json", sid, {"kind": "log"})
        for name, data in texts.items():
            w.add_attachment(0, end, f"logs/{name}.log", "text/plain", data)
            for line in data.decode(errors="replace").splitlines():
                if not line.strip():
                    continue
                low = line.lower()
                lv = "ERROR" if ("error" in low or "traceback" in low) else "WARNING" if "warning" in low else level
                doc = {"timestamp": {"sec": end // 1_000_000_000, "nsec": end % 1_000_000_000},
                       "level": LOG_LEVELS[lv], "message": line, "name": name, "file": "", "line": 0}
                w.add_message(log_cid, end, json.dumps(doc, separators=(",", ":")).encode(), end, seq & 0xFFFFFFFF)
                seq += 1
                added += 1
        w.finish()
        dst.flush()
        os.fsync(dst.fileno())
    os.replace(tmp, path)
    return added
