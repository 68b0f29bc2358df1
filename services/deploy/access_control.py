"""Who may talk on the loop: Zenoh authentication and access control, SecOC keys,
and the node options a service configuration turns on.

**Zenoh** (zenoh 1.x, checked on eclipse-zenoh 1.10 with a Python router):
the router authenticates every session by user name and password
(``transport/auth/usrpwd``: a ``dictionary_file`` of ``user:password``
lines on the router, ``user``/``password`` on each client; a session without
valid credentials cannot connect at all) and applies an ``access_control``
policy on ingress: only user ``sensor`` may ``put`` on the sample key
``P/port/sensor/tx`` and only user ``controller`` on the actuation key
``P/port/controller/tx`` (every other user is denied there; everything else is
allowed, so clock, telemetry and liveliness traffic is unchanged). A denied
put is dropped by the router: subscribers never see it.

Each service logs in under its own name. With one credentials file shared by
every container, a compromised service could read another's password: give
each container only its own line (``JITTERLOOP_CREDENTIALS``) and the router
the whole file for per-service secrets.

**SecOC**: :func:`secoc_from_config` reads the key file the configuration
names (:func:`jitterloop.protocol.secoc.load_key`).

**Node options**: :func:`node_options` maps the configuration to the
:class:`jitterloop.services.loop.options.NodeOptions` the nodes are built with
(the SecOC layer for the sensor, controller and actuator, the actuator's
watchdog); :func:`configured_factory` builds a service's node with them
(:func:`jitterloop.services.runtime.distributed.make_factory`), and
:func:`configured_checkpoint` gives its host the controller's or the plant's
checkpoint (restored when it belongs to the same run; the host, not the node,
writes it).
"""

from __future__ import annotations

import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path

from jitterloop.protocol.keys import LoopKeys
from jitterloop.protocol.secoc import SecOC, load_key

from jitterloop.services.loop.options import NodeOptions
from jitterloop.services.runtime.checkpoint import NodeCheckpoint
from jitterloop.services.runtime.distributed import make_factory, node_kinds

__all__ = ["SecurityConfig", "acl_config", "router_cfg", "client_cfg", "read_credentials", "write_credentials",
           "write_key_file", "secoc_from_config", "node_options", "configured_factory", "configured_checkpoint",
           "PROTECTED_KEYS"]

#: ``(node, port)`` of each protected key and the only user that may put on it.
PROTECTED_KEYS = {("sensor", "tx"): "sensor", ("controller", "tx"): "controller"}


@dataclass(frozen=True)
class SecurityConfig:
    """The ``[security]``, ``[actuator]`` and ``[controller]`` options of a service file.

    Attributes
    ----------
    secoc : bool
        Authenticate M1 and M2 (needs ``key_file``).
    key_file : str, optional
        SecOC key (hex).
    credentials : str, optional
        ``user:password`` lines; turns Zenoh authentication and access control on.
    watchdog : float, optional
        Actuator deadline in seconds (off: ``None``).
    fail_safe : "hold" or float
        Actuator fail-safe.
    checkpoint_dir : str, optional
        Where the controller (and the plant host) write their checkpoints (off: ``None``).
    """

    secoc: bool = False
    key_file: str | None = None
    credentials: str | None = None
    watchdog: float | None = None
    fail_safe: str | float = "hold"
    checkpoint_dir: str | None = None


def acl_config(prefix: str, users) -> dict:
    """The router's ``access_control`` section for a loop under ``prefix``."""
    users = sorted(set(users))
    rules, subjects, policies = [], [], []
    protected = dict(PROTECTED_KEYS)
    for u in users:  # loops on a shared bus: each loop's sensor and controller own their keys
        role = u.split("_", 1)[-1]
        if "_" in u and role in ("sensor", "controller"):
            protected[(u, "tx")] = u
    for (node, port), owner in sorted(protected.items()):
        others = [u for u in users if u != owner]
        if not others:
            continue
        rid, sid = f"deny-put-{node}-{port}", f"not-{owner}"
        rules.append({"id": rid, "permission": "deny", "flows": ["ingress"], "messages": ["put", "delete"],
                      "key_exprs": [LoopKeys(prefix).port(node, port)]})
        subjects.append({"id": sid, "usernames": others})
        policies.append({"rules": [rid], "subjects": [sid]})
    return {"enabled": True, "default_permission": "allow", "rules": rules, "subjects": subjects,
            "policies": policies}


def read_credentials(path) -> dict[str, str]:
    """``user -> password`` from a ``user:password`` file."""
    out = {}
    for i, line in enumerate(Path(path).read_text().splitlines()):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if ":" not in line:
            raise ValueError(f"{path}: line {i + 1}: expected user:password")
        user, pw = line.split(":", 1)
        out[user.strip()] = pw.strip()
    return out


def write_credentials(path, users) -> Path:
    """A fresh credentials file (random passwords, mode 0600); refuses to overwrite."""
    path = Path(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        for u in users:
            fh.write(f"{u}:{secrets.token_hex(16)}\n")
    return path


def write_key_file(path) -> Path:
    """A fresh random 128-bit SecOC key (hex, mode 0600); refuses to overwrite."""
    path = Path(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(secrets.token_hex(16) + "\n")
    return path


def router_cfg(security: SecurityConfig, prefix: str) -> tuple[str, ...]:
    """``KEY:VALUE`` settings for the router's session (authentication and ACL)."""
    if not security.credentials:
        return ()
    users = read_credentials(security.credentials)
    return (f"transport/auth/usrpwd/dictionary_file:{json.dumps(str(security.credentials))}",
            f"access_control:{json.dumps(acl_config(prefix, users))}")


def client_cfg(security: SecurityConfig, service: str) -> tuple[str, ...]:
    """``KEY:VALUE`` settings for ``service``'s client session (its credentials)."""
    if not security.credentials:
        return ()
    users = read_credentials(security.credentials)
    if service not in users:
        raise ValueError(f"{security.credentials}: no credentials for service {service!r}")
    return (f"transport/auth/usrpwd/user:{json.dumps(service)}",
            f"transport/auth/usrpwd/password:{json.dumps(users[service])}")


def secoc_from_config(security: SecurityConfig, codec=None) -> SecOC | None:
    """The SecOC layer the configuration asks for (``None`` when off)."""
    if not security.secoc:
        return None
    return SecOC(load_key(security.key_file), codec)


def node_options(security: SecurityConfig, secoc: SecOC | None = None) -> NodeOptions:
    """The options the loop's nodes are built with under ``security`` (``secoc``:
    the layer already read from the key file; default: read it now)."""
    if secoc is None:
        secoc = secoc_from_config(security)
    if security.watchdog is None:
        return NodeOptions(secoc=secoc)
    return NodeOptions(secoc=secoc, watchdog=security.watchdog, fail_safe=security.fail_safe)


def configured_factory(name: str, security: SecurityConfig):
    """``factory(setup) -> node`` for node ``name``, built with ``security``'s protections."""
    return make_factory(name, node_options(security))


def configured_checkpoint(name: str, security: SecurityConfig):
    """``checkpoint(setup) -> NodeCheckpoint or None`` for the host of node ``name``
    (``None`` itself when checkpoints are off): the controller and the plant keep one."""
    if not security.checkpoint_dir:
        return None
    kind = node_kinds()[name]
    folder = security.checkpoint_dir
    return lambda setup: NodeCheckpoint.for_node(folder, name, kind, setup)
