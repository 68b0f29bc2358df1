"""Bytes on Zenoh: the messages between nodes and the clock's control messages.

Every Zenoh payload is one JSON object. Floats round-trip exactly (Python
writes the shortest repr that reads back to the same double), so a run over
Zenoh sees bit-identical values to an in-process run. A ``BusFrame`` carries
the CAN frame itself (id, extended flag, data as hex; the DLC is the data
length) plus the timestamps the analysis needs.

Data envelope (key ``{prefix}/port/{node}/{port}``)::

    {"t": T, "r": round, "src": node, "seq": n, "msg": {...message...}}

Messages::

    {"type": "frame", "id": 272, "ext": false, "data": "88d61200...", "sender": "sensor",
     "k": 3, "t_sample": 8.4, "t_sent": 8.4, "t_delivered": null}
    {"type": "read", "k": 3}
    {"type": "output", "k": 3, "y": 0.73}
    {"type": "applied", "k": 3, "u": 1.27}
"""

from __future__ import annotations

import json
import math

from jitterloop.protocol.frame import CanFrame

from jitterloop.services.nodes.messages import Applied, BusFrame, Output, Read

__all__ = ["WireError", "encode_message", "decode_message", "dumps", "loads"]


class WireError(ValueError):
    """A payload that is not a message of this protocol."""


def _f(value: float):
    return None if value != value else value  # NaN -> null


def encode_message(msg) -> dict:
    """A node message as a JSON-ready dict."""
    if isinstance(msg, BusFrame):
        f = msg.frame
        return {
            "type": "frame", "id": f.arbitration_id, "ext": f.is_extended, "data": f.data.hex(),
            "sender": msg.sender, "k": msg.k, "t_sample": msg.t_sample, "t_sent": msg.t_sent,
            "t_delivered": _f(msg.t_delivered),
        }
    if isinstance(msg, Read):
        return {"type": "read", "k": msg.k}
    if isinstance(msg, Output):
        return {"type": "output", "k": msg.k, "y": msg.y}
    if isinstance(msg, Applied):
        return {"type": "applied", "k": msg.k, "u": msg.u}
    raise WireError(f"expected a BusFrame, Read, Output or Applied message, got {type(msg).__name__}")


def decode_message(d: dict):
    """Inverse of :func:`encode_message`; a malformed dict raises :class:`WireError`."""
    try:
        kind = d["type"]
        if kind == "frame":
            frame = CanFrame(int(d["id"]), bytes.fromhex(d["data"]), bool(d["ext"]))
            td = d.get("t_delivered")
            return BusFrame(frame, str(d["sender"]), int(d["k"]), float(d["t_sample"]), float(d["t_sent"]),
                            math.nan if td is None else float(td))
        if kind == "read":
            return Read(int(d["k"]))
        if kind == "output":
            return Output(int(d["k"]), float(d["y"]))
        if kind == "applied":
            return Applied(int(d["k"]), float(d["u"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise WireError(f"malformed {d.get('type', 'untyped') if isinstance(d, dict) else 'non-object'} message: {exc}") from None
    raise WireError(f"unknown message type {kind!r}; expected frame, read, output or applied")


def dumps(obj) -> bytes:
    """JSON bytes of a control message or envelope."""
    return json.dumps(obj, separators=(",", ":")).encode()


def loads(payload: bytes):
    """Parse JSON bytes; anything else raises :class:`WireError`."""
    try:
        return json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WireError(f"expected a JSON payload: {exc}") from None
