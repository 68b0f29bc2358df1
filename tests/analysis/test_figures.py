"""Figures exist and show data: checked on the image arrays read back."""

import numpy as np
import pytest
from matplotlib.image import imread

from jitterloop.analysis.figures import delay_figure, ise_boxplots, paper_figures, parameters_figure, signals_figure
from jitterloop.plant.lti import preset
from jitterloop.services.loop.scenario import Scenario
from jitterloop.services.studies.experiment import run_inproc


def assert_shows_data(path, min_colours=8):
    """Not blank: the pixels vary and carry several distinct colours (lines, markers, text)."""
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
    rgb = img[..., :3].reshape(-1, 3)
    q = (rgb * 255).round().astype(np.int64)
    colours = np.unique(q[:, 0] << 16 | q[:, 1] << 8 | q[:, 2])
    assert rgb.std() > 0.05, f"{path} looks blank"
    assert len(colours) >= min_colours, f"{path} has {len(colours)} colours"
    # not almost all one colour: at least 2 % of the pixels differ from white
    assert np.mean(np.any(rgb < 0.95, axis=1)) > 0.02
    return img


def _coloured(img, rgb, tol=0.08):
    """Pixels near a given colour."""
    return int(np.sum(np.all(np.abs(img[..., :3] - np.asarray(rgb)) < tol, axis=-1)))


@pytest.fixture(scope="module")
def logs():
    return {(p, d, m, 0): run_inproc(Scenario(p, d, m, 0)) for p, d, m in (("first", "gam", 2), ("second", "gam", 1))}


def test_paper_figures_skips_missing_runs_and_names_files(logs, tmp_path):
    """Figures 8, 9 and 4 (4 is drawn from the second-order gam run); figures 3-12 in full: test_report.py."""
    written = paper_figures(logs, tmp_path, seed=0)
    assert sorted(written) == [4, 8, 9, 12]
    assert {p.name for p in written.values()} == {"fig04.png", "fig08.png", "fig09.png", "fig12.png"}
    assert_shows_data(written[12])


def test_signals_figure_draws_the_signals(logs, tmp_path):
    log = logs[("first", "gam", 2, 0)]
    img = assert_shows_data(signals_figure(log, preset("first").plant, tmp_path / "s.png"))
    blue, red = (0.122, 0.467, 0.706), (0.839, 0.153, 0.157)  # tab:blue (y), tab:red (u)
    assert _coloured(img, blue) > 300 and _coloured(img, red) > 300


def test_delay_and_parameter_figures(logs, tmp_path):
    log = logs[("second", "gam", 1, 0)]
    img = assert_shows_data(delay_figure(log, tmp_path / "d.png"))
    orange = (1.0, 0.498, 0.055)  # the histogram
    assert _coloured(img, orange) > 500
    assert_shows_data(parameters_figure(log, tmp_path / "p.png", theory={"a1": -1.7, "a2": 0.85}))


def test_a_blank_image_fails_the_check(tmp_path):
    from matplotlib.figure import Figure

    Figure(figsize=(5, 4)).savefig(tmp_path / "blank.png")
    with pytest.raises(AssertionError):
        assert_shows_data(tmp_path / "blank.png")


def test_boxplots_over_seeds(tmp_path):
    rng = np.random.default_rng(0)
    runs = [
        {"plant": p, "delay": d, "model": m, "seed": s, "ise": None if (p, d, m) == ("first", "gam", 1) else float(rng.uniform(5, 50))}
        for p in ("first", "second") for d in ("ref", "rd75", "rd100", "gam") for m in (1, 2) for s in range(5)
    ]
    img = assert_shows_data(ise_boxplots(runs, tmp_path / "b.png"))
    assert _coloured(img, (0.58, 0.74, 0.86), tol=0.1) > 200  # the half-transparent blue boxes


# -- formats, legends, units (issue 14) --------------------------------------------------------------

import re  # noqa: E402
import xml.etree.ElementTree as ET  # noqa: E402

from jitterloop.analysis.figures import BOXPLOT_CAPTION, FIGURE_FORMATS, MODEL_COLOURS  # noqa: E402
from jitterloop.protocol.recording import PARAMETER_COLOURS, SERIES  # noqa: E402

MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF-", "svg": b"<?xml"}


def svg_texts(path):
    """Every text of an SVG written with svg.fonttype none (an independent reading: the XML itself)."""
    root = ET.parse(path).getroot()
    return [("".join(e.itertext())).strip() for e in root.iter() if e.tag.endswith("text")]


def svg_colours(path):
    return set(re.findall(r"#[0-9a-f]{6}", path.read_text()))


def box_runs():
    rng = np.random.default_rng(1)
    return [{"plant": "second", "delay": d, "model": m, "seed": s, "ise": float(rng.uniform(5, 50)),
             "ise_continuous": float(rng.uniform(5, 50))}
            for d in ("ref", "rd75") for m in (1, 2) for s in range(4)]


@pytest.mark.parametrize("fmt", FIGURE_FORMATS)
def test_every_figure_writes_every_format(logs, tmp_path, fmt):
    log = logs[("second", "gam", 1, 0)]
    paths = [signals_figure(log, preset("second").plant, tmp_path / f"s.{fmt}"),
             delay_figure(log, tmp_path / f"d.{fmt}"), parameters_figure(log, tmp_path / f"p.{fmt}"),
             ise_boxplots(box_runs(), tmp_path / f"b.{fmt}")]
    for p in paths:
        assert p.read_bytes().startswith(MAGIC[fmt]), p
    assert {p.suffix for p in paper_figures(logs, tmp_path / "paper", seed=0, fmt=fmt).values()} == {f".{fmt}"}


def test_unknown_figure_format_is_refused(logs, tmp_path):
    with pytest.raises(ValueError, match="expected a suffix .png, .pdf, .svg"):
        delay_figure(logs[("second", "gam", 1, 0)], tmp_path / "d.jpg")
    with pytest.raises(ValueError, match="figure format"):
        paper_figures(logs, tmp_path, seed=0, fmt="gif")


def test_boxplot_legend_names_the_models_and_its_axis_has_units(tmp_path):
    texts = svg_texts(ise_boxplots(box_runs(), tmp_path / "b.svg"))
    assert "model 1" in texts and "model 2" in texts
    assert any("(s)" in t and "ISE" in t for t in texts)
    assert "ise" not in texts  # no bare key as the axis label
    assert "interquartile" in BOXPLOT_CAPTION and "whiskers" in BOXPLOT_CAPTION
    colours = svg_colours(tmp_path / "b.svg")
    from matplotlib.colors import to_hex

    assert {to_hex(MODEL_COLOURS[1]), to_hex(MODEL_COLOURS[2])} <= colours


def test_signal_and_parameter_figures_use_the_recording_s_series_names_and_colours(logs, tmp_path):
    log = logs[("second", "gam", 1, 0)]
    s = signals_figure(log, preset("second").plant, tmp_path / "s.svg")
    texts, colours = svg_texts(s), svg_colours(s)
    for key in ("r", "y", "y_continuous", "u", "u_applied"):
        name, colour = SERIES[key]
        assert name in texts, name
        assert colour in colours, (key, colour)
    assert "t (s)" in texts and "u (1)" in texts and "r, y (1)" in texts
    p = parameters_figure(log, tmp_path / "p.svg", theory={"a1": -1.7})
    texts, colours = svg_texts(p), svg_colours(p)
    assert set(log.names) <= set(texts) and "theory (dashed)" in texts
    assert set(PARAMETER_COLOURS[: len(log.names)]) <= colours
    d = delay_figure(log, tmp_path / "d.svg")
    assert any("fraction of the period" in t for t in svg_texts(d))
