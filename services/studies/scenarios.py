"""Scenario files with everything the analysis can add: the entry point of the Python API.

:func:`load_scenario` reads a scenario file as
:func:`jitterloop.services.loop.scenario_file.load_scenario_file` does and
also resolves ``delay.recording`` (the delays an earlier recording measured,
read by :func:`jitterloop.analysis.recording.applied_delays`), which the
loop room cannot read itself. :func:`recording_scenario` gives back the
scenario file a recording carries. :data:`SHIPPED` lists the files of the
``scenarios/`` folder, installed with the package.

Examples
--------
>>> sf = load_scenario(shipped("servo"))
>>> sf.loops[0].den
(1.0, 2.0, 0.0)
"""

from __future__ import annotations

from pathlib import Path

from jitterloop.analysis.recording import RecordingError, applied_delays, read_recording

from jitterloop.services.loop.scenario_file import ScenarioError, ScenarioFile, load_scenario_file, scenario_from_toml

__all__ = ["SCENARIO_DIR", "SHIPPED", "shipped", "load_scenario", "recording_scenario"]

#: The shipped scenario files (the repository's top-level ``scenarios/``, installed as package data).
SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"

#: Names of the shipped files (without ``.toml``).
SHIPPED = tuple(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))


def shipped(name: str) -> Path:
    """Path of a shipped scenario file; an unknown name lists the valid ones."""
    path = SCENARIO_DIR / f"{name}.toml"
    if not path.is_file():
        raise ScenarioError(f"unknown shipped scenario {name!r}; valid: {', '.join(SHIPPED)}")
    return path


def _applied(path, loop):
    try:
        return applied_delays(path, loop)
    except RecordingError as exc:
        raise ValueError(str(exc)) from None


def load_scenario(path) -> ScenarioFile:
    """Read and validate a scenario file (a :class:`ScenarioError` naming the field).

    ``path`` may also be the name of a shipped file (``"dc-motor"``).
    """
    p = Path(path)
    if not p.exists() and p.suffix == "" and (SCENARIO_DIR / f"{p.name}.toml").is_file():
        p = SCENARIO_DIR / f"{p.name}.toml"
    return load_scenario_file(p, applied_delays=_applied)


def recording_scenario(recording) -> str:
    """The scenario file a recording carries (metadata ``scenario_file``), checked to read back."""
    rec = recording if hasattr(recording, "metadata") else read_recording(recording)
    text = rec.metadata.get("scenario_file")
    if not isinstance(text, str):
        raise RecordingError(f"{rec.path}: metadata has no 'scenario_file' (recorded before scenario files)")
    scenario_from_toml(text, f"{rec.path}: scenario_file")
    return text
