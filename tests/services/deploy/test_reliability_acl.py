"""Item 4: Zenoh authentication and access control on a Python router."""

import json
import threading

import pytest
import zenoh

from jitterloop.services.deploy.access_control import SecurityConfig, acl_config, client_cfg, router_cfg, write_credentials
from jitterloop.services.runtime.zenoh_config import SessionOptions, free_tcp_port, zenoh_config

USERS = ("sensor", "bus", "controller", "actuator", "plant", "recorder", "coordinator")


def test_foreign_puts_on_the_protected_keys_are_dropped(tmp_path):
    creds = write_credentials(tmp_path / "users.txt", USERS)
    sec = SecurityConfig(credentials=str(creds))
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = zenoh.open(zenoh_config(SessionOptions("router", (), (ep,), router_cfg(sec, "P"))))
    client = lambda who: zenoh.open(zenoh_config(SessionOptions("client", (ep,), (), client_cfg(sec, who))))  # noqa: E731
    got, ev = [], threading.Event()
    sessions = []
    try:
        bus = client("bus")
        sessions.append(bus)

        def on(s):
            got.append((str(s.key_expr), s.payload.to_bytes().decode()))
            if s.payload.to_bytes() == b"end":
                ev.set()

        sub = bus.declare_subscriber("P/**", on)
        for who in ("sensor", "controller", "plant"):
            s = client(who)
            sessions.append(s)
            for key in ("P/port/controller/tx", "P/port/sensor/tx"):
                pub = s.declare_publisher(key)
                pub.put(f"{who}")
                pub.undeclare()
        # no credentials or a wrong password: the router refuses the session
        for cfg in ((), ('transport/auth/usrpwd/user:"controller"', 'transport/auth/usrpwd/password:"guess"')):
            with pytest.raises(Exception):
                zenoh.open(zenoh_config(SessionOptions("client", (ep,), (), cfg)))
        sessions[-1].put("P/end", "end")  # the plant's, after its refused puts (one session: in order)
        assert ev.wait(10)
        sub.undeclare()
    finally:
        for s in sessions:
            s.close()
        router.close()
    by_key = {k: sorted(v for kk, v in got if kk == k) for k in ("P/port/controller/tx", "P/port/sensor/tx")}
    assert by_key == {"P/port/controller/tx": ["controller"], "P/port/sensor/tx": ["sensor"]}


def test_acl_names_every_other_user():
    acl = acl_config("jl", USERS)
    assert acl["default_permission"] == "allow"
    subj = {s["id"]: set(s["usernames"]) for s in acl["subjects"]}
    assert subj["not-controller"] == set(USERS) - {"controller"}
    assert {r["key_exprs"][0] for r in acl["rules"]} == {"jl/port/controller/tx", "jl/port/sensor/tx"}
    json.dumps(acl)
