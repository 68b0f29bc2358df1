"""One place that turns command-line style options into a Zenoh config.

``--mode``, ``--connect``, ``--listen`` and ``--cfg KEY:VALUE`` (a JSON5
value inserted at a config path) map onto :class:`zenoh.Config` here and only
here (zenoh-python's examples share one such builder). Multicast scouting is
off unless asked for: tests and containers connect explicitly.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import zenoh

__all__ = ["SessionOptions", "zenoh_config", "free_tcp_port"]

MODES = ("peer", "client", "router")


@dataclass(frozen=True)
class SessionOptions:
    """How a node's Zenoh session is opened.

    Attributes
    ----------
    mode : str
        ``peer`` (default), ``client`` or ``router``.
    connect, listen : tuple of str
        Endpoints such as ``tcp/127.0.0.1:7447``.
    cfg : tuple of str
        ``KEY:VALUE`` pairs, VALUE in JSON5 (``scouting/multicast/enabled:true``).
    multicast : bool
        Multicast scouting (off by default).
    """

    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    cfg: tuple[str, ...] = field(default=())
    multicast: bool = False

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"zenoh mode: expected one of {', '.join(MODES)}, got {self.mode!r}")
        for item in self.cfg:
            if ":" not in item:
                raise ValueError(f"--cfg: expected KEY:VALUE, got {item!r}")


def zenoh_config(opts: SessionOptions) -> zenoh.Config:
    """Build the :class:`zenoh.Config` for ``opts``."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(opts.mode))
    conf.insert_json5("scouting/multicast/enabled", "true" if opts.multicast else "false")
    if opts.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(opts.connect)))
    if opts.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(opts.listen)))
    for item in opts.cfg:
        key, value = item.split(":", 1)
        try:
            conf.insert_json5(key, value)
        except Exception as exc:  # zenoh raises its own error type
            raise ValueError(f"--cfg {item!r}: zenoh rejected it: {exc}") from None
    return conf


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port free right now on ``host`` (for tests and local runs)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]
