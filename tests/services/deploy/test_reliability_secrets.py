"""Paths and secrets (issue 15, item 6): demo secrets said at start-up, keygen's folder, recording names."""

import stat
from pathlib import Path

import pytest

from jitterloop.services.cli.main import main
from jitterloop.services.deploy.access_control import SecurityConfig, demo_secrets, demo_warning, write_credentials
from jitterloop.services.deploy.router import run_router
from jitterloop.services.deploy.service import safe_recording_stem
from jitterloop.services.deploy.service_config import load_service_config

ROOT = Path(__file__).resolve().parents[3]
DEMO = ROOT / "compose" / "secrets"


def test_the_shipped_demo_secrets_are_recognised_and_fresh_ones_are_not(tmp_path):
    demo = SecurityConfig(secoc=True, key_file=str(DEMO / "jitterloop.key"), credentials=str(DEMO / "users.txt"))
    assert len(demo_secrets(demo)) == 2
    assert "DEMO secrets" in demo_warning("sensor", demo) and "keygen" in demo_warning("sensor", demo)
    one_line = tmp_path / "sensor.txt"  # a per-service file cut from the demo file is still demo
    one_line.write_text([ln for ln in (DEMO / "users.txt").read_text().splitlines() if ln.startswith("sensor:")][0])
    assert demo_secrets(SecurityConfig(credentials=str(one_line)))
    fresh = write_credentials(tmp_path / "users.txt", ("sensor", "bus"))
    assert demo_secrets(SecurityConfig(credentials=str(fresh))) == []
    assert demo_warning("sensor", SecurityConfig()) is None


def test_the_router_says_so_at_start_up(tmp_path, capsys):
    import threading

    from jitterloop.services.runtime.zenoh_config import free_tcp_port

    cfg = tmp_path / "svc.toml"
    cfg.write_text(f'[zenoh]\nlisten = ["tcp/127.0.0.1:{free_tcp_port()}"]\n'
                   f'[security]\ncredentials = "{(DEMO / "users.txt").as_posix()}"\n')
    stop = threading.Event()
    run_router(load_service_config(cfg), stop=stop, ready=lambda s: stop.set())
    assert "DEMO secrets in use" in capsys.readouterr().err


def test_keygen_makes_its_folder_0700_and_replaces_only_demo_files(tmp_path, capsys):
    out = tmp_path / "new" / "secrets"
    assert main(["keygen", str(out)]) == 0
    assert stat.S_IMODE(out.stat().st_mode) == 0o700
    assert stat.S_IMODE((out / "users.txt").stat().st_mode) == 0o600
    assert main(["keygen", str(out)]) == 2  # exists, not demo: never overwritten
    assert "remove it" in capsys.readouterr().err
    demo_dir = tmp_path / "demo"
    demo_dir.mkdir()
    for f in ("users.txt", "jitterloop.key"):
        (demo_dir / f).write_text((DEMO / f).read_text())
    assert main(["keygen", str(demo_dir)]) == 2
    assert "--replace-demo" in capsys.readouterr().err
    assert main(["keygen", "--replace-demo", str(demo_dir)]) == 0
    assert not demo_secrets(SecurityConfig(key_file=str(demo_dir / "jitterloop.key"),
                                           credentials=str(demo_dir / "users.txt")))


@pytest.mark.parametrize("name", ["../../../x/evil", "/tmp/evil", "a/b", "..", ".hidden", "", "x" * 200, "a\nb",
                                  "a\\b", 5, None, ["x"]])
def test_a_recording_name_from_the_network_never_leaves_the_folder(name):
    stem, refused = safe_recording_stem(name, 7)
    assert stem == "run0007" and refused == (name is not None)
