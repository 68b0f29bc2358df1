"""Issue 15, item 7: every bad input is one line naming the field, exit status 2, before anything starts.

Each traceback, hang and silent acceptance the issue lists is a case here. Commands run through
``jitterloop.services.cli.main.main`` in this process (nothing is started: the checks come first).
"""

import json

import pytest

from jitterloop.services.cli.main import main
from jitterloop.services.deploy.service_config import ConfigError, load_service_config


def _one_line_exit_2(capsys, argv, field):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert field in err, err
    return err


@pytest.mark.parametrize("argv, field", [
    (["run", "--samples", "-3"], "--samples"),
    (["run", "--samples", "1000000000000"], "--samples"),
    (["run", "--bitrate", "12345"], "--bitrate"),
    (["run", "--seed", "-1"], "--seed"),
    (["run", "--speed", "inf"], "--speed"),
    (["run", "--speed", "0"], "--speed"),
    (["chaos", "kill9", "--speed", "0"], "--speed"),
    (["chaos", "kill9", "--samples", "0"], "--samples"),
    (["chaos", "kill9", "--kill-after", "-5"], "--kill-after"),
    (["chaos", "kill9", "--service", "router"], "--service"),
    (["chaos", "forge", "--plant", "third"], "--plant"),
])
def test_bad_command_line_values(tmp_path, capsys, argv, field):
    _one_line_exit_2(capsys, argv + ["--out", str(tmp_path / "o")], field)
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").rglob("*.mcap"))


def test_a_delay_file_shorter_than_the_run(tmp_path, capsys):
    f = tmp_path / "short.csv"
    f.write_text("tau\n0.1\n")
    _one_line_exit_2(capsys, ["run", "--delay", "file", "--delay-file", str(f), "--out", str(tmp_path / "o")],
                     "--delay-file")


@pytest.mark.parametrize("doc", [{"runs": 5}, [], {"runs": [5]}, {"runs": [{"plant": "first"}]}])
def test_report_on_a_report_json_that_is_no_report(tmp_path, capsys, doc):
    (tmp_path / "report.json").write_text(json.dumps(doc))
    _one_line_exit_2(capsys, ["report", str(tmp_path)], "report.json")


SCEN = '{ plant = "first", delay = "ref", model = 1 %s }'


@pytest.mark.parametrize("text, field", [
    ("zenoh = 5\n", "'zenoh'"),
    ("run = 5\n", "'run'"),
    ("recorder = 5\n", "'recorder'"),
    ("[run]\nscenarios = 5\n", "'run.scenarios'"),
    ("[zenoh]\ncfg = [1]\n", "'zenoh.cfg'"),
    ("[zenoh]\nconnect = 5\n", "'zenoh.connect'"),
    ("[recorder]\nout = 5\n", "'recorder.out'"),
    ('[run]\nscenarios = [{ plant = ["first"], delay = "ref", model = 1 }]\n', "'run.scenarios[0].plant'"),
    ("[run]\nscenarios = [" + SCEN % ', seed = "x"' + "]\n", "'run.scenarios[0].seed'"),
    ("[run]\nscenarios = [" + SCEN % ", seed = -1" + "]\n", "'run.scenarios[0].seed'"),
    ("[run]\nscenarios = [" + SCEN % ", delay_bound = -1" + "]\n", "'run.scenarios[0].delay_bound'"),
    ("[run]\nscenarios = [" + SCEN % ", h = true" + "]\n", "'run.scenarios[0].h'"),
    ("[run]\nscenarios = [" + SCEN % ", n_samples = 1e12" + "]\n", "'run.scenarios[0].n_samples'"),
    ("[run]\nscenarios = [" + SCEN % ", n_samples = 1000000000000" + "]\n", "'run.scenarios[0].n_samples'"),
    ('[run]\nscenarios = [{ plant = "first", delay = "ref", model = true }]\n', "'run.scenarios[0].model'"),
    ("[run]\nspeed = inf\n", "'run.speed'"),
    ("[run]\nspeed = true\n", "'run.speed'"),
])
def test_bad_service_configuration(tmp_path, text, field):
    f = tmp_path / "c.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_service_config(f, env={})
    msg = str(e.value)
    assert str(f) in msg and field in msg and "\n" not in msg, msg


def test_bad_service_configuration_through_the_command(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text("zenoh = 5\n")
    _one_line_exit_2(capsys, ["service", "sensor", "--config", str(f)], "zenoh")
