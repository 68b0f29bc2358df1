"""``analyze`` timed on a synthetic one-hour second-order recording (the ``analyze`` benchmark).

It lives among the studies, not in ``analysis/``, because it writes the
file with :class:`jitterloop.services.runtime.recording.RecordingWriter` and
``analysis/`` never imports ``services/``.
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from jitterloop.analysis.recording import analyze_recording, read_recording
from jitterloop.analysis.theory import zero_delay_params
from jitterloop.plant.lti import preset
from jitterloop.services.runtime.recording import RecordingWriter

__all__ = ["synthetic_telemetry", "bench_analyze"]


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
