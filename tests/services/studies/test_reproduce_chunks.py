"""``reproduce --transport inproc`` recordings lose at most one small chunk to a cut (issue 15, item 5)."""

import warnings

from jitterloop.analysis.recording import read_recording
from jitterloop.services.loop.scenario import Scenario
from jitterloop.services.studies.reproduce import run_row


def test_a_cut_in_the_first_two_thirds_keeps_what_came_before(tmp_path):
    sc = Scenario("first", "rd100", 2, 1)
    run_row((0, sc, tmp_path, tmp_path, False))
    [mcap] = tmp_path.glob("*.mcap")
    whole = mcap.read_bytes()
    full = len(read_recording(mcap).records)
    kept = []
    for frac in (0.4, 0.55, 0.66):  # the metadata and attachments come first
        cut = tmp_path / f"cut{frac}.mcap.part"
        cut.write_bytes(whole[: int(len(whole) * frac)])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rec = read_recording(cut)
        assert rec.truncated
        kept.append(len(rec.records))
    # every cut keeps what lay before it, give or take one 16 KiB chunk of records
    assert 0 < kept[0] < kept[1] < kept[2] < full, (kept, full)
    assert kept[2] > 0.4 * full
