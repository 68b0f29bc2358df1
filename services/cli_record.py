"""``jitterloop view`` and ``jitterloop analyze``: open and analyse saved recordings.

* ``jitterloop view REC.rrd`` starts the Rerun viewer (``rerun REC.rrd``, the
  ``rerun`` executable next to the running Python, else on ``PATH``) and waits
  for it. Without a display (Linux with neither ``DISPLAY`` nor
  ``WAYLAND_DISPLAY``) it says how to open the file elsewhere and exits 1.
  ``--print`` shows ``rerun rrd print`` of the file instead.
* ``jitterloop analyze REC.mcap [--json]``: ISE (sampled and continuous, as
  :func:`jitterloop.analysis.metrics.run_metrics`), final parameters and their
  convergence (:mod:`jitterloop.analysis.convergence`), from the file alone
  (:func:`jitterloop.analysis.recording.analyze_recording`). Warnings (a truncated or
  damaged file) go to stderr and into the JSON.

:func:`bench_analyze` times ``analyze`` on a synthetic one-hour second-order
recording (it lives here, not in ``analysis/``, because it writes the file
with :class:`jitterloop.services.recording.RecordingWriter` and ``analysis/`` never
imports ``services/``).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from jitterloop.analysis.recording import analyze_recording, read_recording
from jitterloop.analysis.theory import zero_delay_params
from jitterloop.plant.lti import preset

from jitterloop.services.cli import CliError
from jitterloop.services.recording import RecordingWriter

__all__ = ["register", "rerun_executable", "has_display", "analyze_text", "synthetic_telemetry", "bench_analyze"]


def rerun_executable() -> str:
    """Path of the ``rerun`` CLI: next to ``sys.executable``, else on ``PATH``."""
    here = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if here.exists():
        return str(here)
    found = shutil.which("rerun")
    if found is None:
        raise CliError("the rerun executable was not found next to Python nor on PATH: "
                       "install rerun-sdk 0.41 (pip install 'rerun-sdk>=0.41,<0.42')")
    return found


def has_display(environ=None) -> bool:
    """Whether a GUI can open here (on Linux: ``DISPLAY`` or ``WAYLAND_DISPLAY`` is set)."""
    env = os.environ if environ is None else environ
    if sys.platform.startswith("linux"):
        return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))
    return True


def _cmd_view(args) -> int:
    path = Path(args.recording)
    if not path.is_file():
        raise CliError(f"no recording {path}")
    rerun = rerun_executable()
    if args.print:
        proc = subprocess.run([rerun, "rrd", "print", *(["-v"] * args.verbose), str(path)])
        return proc.returncode
    if not has_display():
        print(
            f"jitterloop view: no display here (DISPLAY and WAYLAND_DISPLAY are unset), so the viewer cannot open.\n"
            f"  - on a machine with a display: pip install 'rerun-sdk>=0.41,<0.42' and run: rerun {path.name}\n"
            f"  - or serve it to a browser from here: {rerun} {path} --web-viewer  (then open the address it prints)\n"
            f"  - or see the contents here: jitterloop view --print {path}",
            file=sys.stderr,
        )
        return 1
    return subprocess.call([rerun, str(path)])


def _fmt(x, spec: str = ".6g") -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "-"
    return format(x, spec) if isinstance(x, (int, float)) else str(x)


def analyze_text(result) -> str:
    """The human-readable table of an :class:`jitterloop.analysis.recording.RecordingAnalysis`."""
    md, m, log = result.metadata, result.metrics, result.log
    state = "TRUNCATED (read up to its last complete chunk)" if result.truncated else "complete"
    lines = [
        f"recording  {result.path}  ({state})",
        "run        " + "  ".join(f"{k} {md[k]}" for k in ("plant", "delay", "model", "seed", "h") if k in md)
        + f"  samples {log.k.size}",
        "",
        f"ISE (sampled, the paper's)   {_fmt(m.ise)}",
        f"ISE (continuous)             {_fmt(m.ise_continuous)}",
        f"diverged                     {'yes' if m.diverged else 'no'}   (max |y| {_fmt(m.max_abs_y, '.4g')})",
        "",
        f"parameter convergence: band {result.convergence.rtol:g} |ref| + {result.convergence.atol:g}",
        f"{'param':<6} {'final':>12} {'k_final':>8} {'t_final':>9} {'theory':>12} {'k_theory':>9}",
    ]
    for p in result.convergence.params:
        th, kt = (p.theory, p.k_theory) if result.has_theory else (None, None)
        lines.append(f"{p.name:<6} {_fmt(p.final):>12} {p.k_final:>8d} {_fmt(p.t_final, '.2f'):>9} "
                     f"{_fmt(th):>12} {_fmt(kt):>9}")
    return "\n".join(lines)


def _cmd_analyze(args) -> int:
    path = Path(args.recording)
    if not path.is_file():
        raise CliError(f"no recording {path}")
    result = analyze_recording(path)
    for w in result.warnings:
        print(f"jitterloop analyze: warning: {w}", file=sys.stderr)
    if args.json:
        print(json.dumps(result.to_json(), allow_nan=False))
    else:
        print(analyze_text(result))
    return 0


def register(subparsers) -> None:
    """Add ``view`` and ``analyze`` to the ``jitterloop`` parser."""
    p = subparsers.add_parser(
        "view", help="open a Rerun recording (.rrd) in the Rerun viewer",
        description="Start the Rerun viewer on a saved recording (rerun REC.rrd). Without a display, "
                    "say how to open it elsewhere; --print shows `rerun rrd print` of it instead.",
    )
    p.add_argument("recording", metavar="REC.rrd", help="the .rrd file")
    p.add_argument("--print", action="store_true", help="print the file's contents (rerun rrd print) instead")
    p.add_argument("-v", "--verbose", action="count", default=0, help="with --print: more detail (-v, -vv, -vvv)")
    p.set_defaults(func=_cmd_view)

    p = subparsers.add_parser(
        "analyze", help="ISE, parameters and their convergence from one MCAP recording",
        description="Read REC.mcap (a truncated file is read up to its last complete chunk, with a warning) "
                    "and report the sampled and continuous ISE, the final parameter estimates and, per "
                    "parameter, the sample from which it stays within 5 %% + 0.005 of its final value.",
    )
    p.add_argument("recording", metavar="REC.mcap", help="the .mcap file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_analyze)


# -- benchmark -----------------------------------------------------------------

def synthetic_telemetry(n_samples: int = 11_000, h: float = 0.33, seed: int = 0):
    """Telemetry of a wall-clock-like second-order run, synthesised (no loop is run).

    Every channel the loop emits, with wall-clock stamps (``wall_t``) and
    sampling jitter: per sample a ``sample``, two ``bus`` frames, a
    ``control`` and an ``applied`` record; a background ``bus`` frame every 4
    samples, a ``bus_error`` every 500 and a ``drop`` every 1000. The output
    follows the second-order preset's zero-delay model under a fixed
    proportional law (stable, so the ISE is finite); the estimates approach
    fixed values exponentially with noise.

    Returns
    -------
    list of (str, dict), dict
        The records in time order and the metadata to record them with.
    """
    rng = np.random.default_rng(seed)
    p = preset("second")
    th = zero_delay_params(p.plant, h)
    a1, a2, b1, b2 = th["a1"], th["a2"], th["b1"], th["b2"]
    k = np.arange(n_samples)
    t_s = k * h + rng.normal(0.0, 50e-6, n_samples).clip(-2e-4, 2e-4)  # sampling jitter
    r = np.where((k // 60) % 2 == 0, 1.0, -1.0)
    y = np.zeros(n_samples)
    u = np.zeros(n_samples)
    for i in range(n_samples):
        if i >= 2:
            y[i] = -a1 * y[i - 1] - a2 * y[i - 2] + b1 * u[i - 1] + b2 * u[i - 2]
        u[i] = 1.5 * (r[i] - y[i])
    tau = rng.uniform(0.0, 0.75 * h, n_samples)
    target = np.array([a1, a2, b1 * 0.5, b2, b1 * 0.5])
    decay = np.exp(-k / 40.0)[:, None]
    theta = target + (np.array([-1.0, 0.5, 0.1, 0.0, 0.0]) - target) * decay
    theta = theta + rng.normal(0.0, 1e-4, theta.shape)
    wall0 = 1.7e9
    recs: list[tuple[str, dict]] = [("plant", {"ch": "plant_init", "t": 0.0, "x": [0.0, 0.0], "wall_t": wall0})]
    bit = 2e-6
    for i in range(n_samples):
        ts = float(t_s[i])
        ws = wall0 + ts + 1e-4
        m1 = {"ch": "bus", "t": ts + 254 * bit, "id": 0x110, "sender": "sensor", "k": i, "t_sample": ts,
              "t_queued": ts, "t_start": ts + bit, "bits": 127, "retries": 0, "data": bytes(8).hex(),
              "t_deliver": ts + 254 * bit, "wall_t": ws + 254 * bit}
        ctl = {"ch": "control", "k": i, "t": ts + 3e-4, "t_sample": ts, "r": float(r[i]), "y": float(y[i]),
               "u": float(u[i]), "theta": theta[i].tolist(), "R": [1.0, -0.8, 0.1], "S": [1.2, -0.6],
               "T": [0.86, -0.28], "singular": 0, "clipped": 0, "trace_P": 300.0 * math.exp(-i / 200.0) + 1.0,
               "wall_t": ws + 3e-4}
        t_app = ts + float(tau[i])
        m2 = {"ch": "bus", "t": t_app, "id": 0x120, "sender": "controller", "k": i, "t_sample": ts,
              "t_queued": ts + 3e-4, "t_start": t_app - 254 * bit, "bits": 127, "retries": 0,
              "data": bytes(range(8)).hex(), "t_deliver": t_app, "wall_t": ws + float(tau[i])}
        app = {"ch": "applied", "k": i, "t": t_app, "t_sample": ts, "u": float(u[i]), "wall_t": ws + float(tau[i])}
        recs += [("sensor", {"ch": "sample", "k": i, "t": ts, "t_sent": ts, "y": float(y[i]), "wall_t": ws}),
                 ("bus", m1), ("controller", ctl), ("bus", m2), ("actuator", app)]
        if i % 4 == 0:
            recs.append(("bus", {"ch": "bus", "t": ts + 0.1, "id": 0x300, "sender": "bg:Load", "k": -1,
                                 "t_sample": ts + 0.1, "t_queued": ts + 0.1, "t_start": ts + 0.1 - 254 * bit,
                                 "bits": 111, "retries": 0, "data": "00ff", "t_deliver": ts + 0.1}))
        if i % 500 == 250:
            recs.append(("bus", {"ch": "bus_error", "t": ts + 0.2, "id": 0x300, "sender": "bg:Load", "k": -1,
                                 "bit": 17, "lost": 40 * bit}))
        if i % 1000 == 500:
            recs.append(("actuator", {"ch": "drop", "t": ts + 0.2, "node": "actuator", "reason": "stale",
                                      "detail": f"sequence counter repeated at k={i}"}))
    recs.sort(key=lambda nr: nr[1]["t"])  # stable: ties keep the emission order
    metadata = {"plant": "second", "model": 2, "delay": "rd75", "seed": seed, "h": h, "order": 2,
                "bitrate": 500_000, "clock": "wall (synthetic)", "n_samples": n_samples}
    return recs, metadata


def bench_analyze(n_samples: int = 11_000, repeat: int = 3, rrd: bool = True) -> dict:
    """Write a synthetic one-hour second-order recording and time ``analyze`` on it.

    Returns a dict: ``n_samples``, ``n_records``, ``mcap_bytes``,
    ``write_s`` (MCAP + ``.rrd`` when ``rrd``), ``read_s`` (median of
    :func:`jitterloop.analysis.recording.read_recording`), ``analyze_s`` (median of
    ``repeat`` runs of :func:`jitterloop.analysis.recording.analyze_recording`, read
    included), ``analyze_runs_s``, ``target_s`` (2.0) and ``ok``.
    """
    recs, md = synthetic_telemetry(n_samples)
    with tempfile.TemporaryDirectory(prefix="jitterloop-bench-") as d:
        mcap_path = Path(d) / "bench.mcap"
        t0 = time.perf_counter()
        with RecordingWriter(mcap_path, Path(d) / "bench.rrd" if rrd else None, md) as w:
            for node, rec in recs:
                w.add(node, rec)
        write_s = time.perf_counter() - t0
        runs, reads = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            read_recording(mcap_path)
            reads.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            analyze_recording(mcap_path)
            runs.append(time.perf_counter() - t0)
        size = mcap_path.stat().st_size
    med = statistics.median(runs)
    return {
        "name": "analyze one-hour second-order recording",
        "n_samples": n_samples,
        "n_records": len(recs),
        "mcap_bytes": size,
        "write_s": write_s,
        "read_s": statistics.median(reads),
        "analyze_s": med,
        "analyze_runs_s": runs,
        "target_s": 2.0,
        "ok": med < 2.0,
    }
