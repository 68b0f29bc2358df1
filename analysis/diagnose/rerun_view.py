"""A Rerun view of a diagnosis: recording, nominal and augmented runs, residuals.

Written with a private :class:`rerun.RecordingStream` saved to a file (no
viewer, no global state), with a blueprint of two time-series views on the
``sim_time`` timeline. Check a file with ``rerun rrd verify FILE``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jitterloop.analysis.diagnose.result import Diagnosis

__all__ = ["write_rrd"]


def write_rrd(d: Diagnosis, path, recording_id: str = "jitterloop-diagnose") -> Path:
    """Save ``d`` as an ``.rrd`` file at ``path``."""
    import rerun as rr
    import rerun.blueprint as rrb

    path = Path(path)
    rec = rr.RecordingStream("jitterloop_diagnose", recording_id=recording_id, send_properties=False)
    blueprint = rrb.Blueprint(
        rrb.Vertical(
            rrb.TimeSeriesView(origin="/signals", name="output: recorded, nominal, augmented"),
            rrb.TimeSeriesView(origin="/residual", name="residual before / after"),
        ),
        collapse_panels=True,
    )
    rec.save(path, default_blueprint=blueprint)
    times = rr.TimeColumn("sim_time", duration=np.asarray(d.t, float))
    series = {
        "/signals/recorded": d.y,
        "/signals/nominal": d.y_nominal,
        "/signals/augmented": d.y_augmented,
        "/signals/input": d.u,
        "/residual/nominal": d.y - d.y_nominal,
        "/residual/augmented": d.y - d.y_augmented,
    }
    for entity, values in series.items():
        rec.send_columns(entity, indexes=[times], columns=rr.Scalars.columns(scalars=np.asarray(values, float)))
    rec.log("/diagnosis", rr.TextDocument(d.to_json(), media_type="text/markdown"), static=True)
    rec.flush()
    rec.disconnect()
    return path
