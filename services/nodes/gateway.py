"""A CAN gateway node: frames from outside the loop onto the bus, the bus's frames out.

The node is pure like every node: it reads no interface. The runtime side
(:mod:`jitterloop.services.runtime.can_bridge`) reads a python-can interface
and hands the frames over as the node's ``schedule`` (frames to transmit at
given simulated times), and it mirrors what the bus delivers (the bus's
``bus`` telemetry, or this node's ``gateway_rx``) onto an interface.

Ports: output ``tx`` (to the bus's ``tx_gateway``), input ``rx`` (from the
bus's ``rx_gateway``, with the acceptance filter the wiring gives it).

Telemetry: ``gateway_tx`` for every frame it queued (``t``, ``id``,
``data`` hex), ``gateway_rx`` for every frame the bus delivered to it.

What it omits: a real gateway's own transmit queue and its timing; an
external frame goes onto the proxy's queue at its scheduled instant and
arbitrates there like any other.
"""

from __future__ import annotations

from dataclasses import dataclass

from jitterloop.protocol.frame import CanFrame

from jitterloop.services.nodes.messages import BusFrame
from jitterloop.services.nodes.node import Send, Step

__all__ = ["CanGatewayNode", "GatewayState"]


@dataclass(frozen=True)
class GatewayState:
    """What the gateway has done: frames sent (the next index into the schedule) and received."""

    sent: int = 0
    received: int = 0


class CanGatewayNode:
    """Puts scheduled external frames on the bus and reports what the bus delivers to it.

    Parameters
    ----------
    schedule : sequence of (float, CanFrame)
        Frames to transmit and the simulated times (s) to queue them; sorted
        here (stable: frames of one instant keep their order).
    name : str
        Node name (default ``gateway``); its bus port is ``tx_<name>``.
    """

    kind = "gateway"

    def __init__(self, schedule=(), name: str = "gateway"):
        self.name = name
        self.inputs = ("rx",)
        self.outputs = ("tx",)
        self.feedthrough = {"rx": ()}
        items = [(float(t), f) for t, f in schedule]
        for t, f in items:
            if not isinstance(f, CanFrame):
                raise TypeError(f"gateway schedule: expected (time, CanFrame) pairs, got a {type(f).__name__}")
            if not t >= 0:
                raise ValueError(f"gateway schedule: expected times >= 0, got {t!r}")
        self.schedule = tuple(sorted(items, key=lambda item: item[0]))
        self._state = GatewayState()

    @property
    def state(self) -> GatewayState:
        return self._state

    def _wake(self) -> float | None:
        i = self._state.sent
        return self.schedule[i][0] if i < len(self.schedule) else None

    def on_start(self, now: float) -> Step:
        return Step(wake=self._wake())

    def on_timer(self, now: float) -> Step:
        sends, tel = [], []
        i = self._state.sent
        while i < len(self.schedule) and self.schedule[i][0] <= now:
            frame = self.schedule[i][1]
            sends.append(Send("tx", BusFrame(frame, self.name, -1, now, now)))
            tel.append({"ch": "gateway_tx", "t": now, "id": frame.arbitration_id, "data": frame.data.hex()})
            i += 1
        self._state = GatewayState(i, self._state.received)
        return Step(sends=tuple(sends), wake=self._wake(), telemetry=tuple(tel))

    def on_message(self, now: float, port: str, bf: BusFrame) -> Step:
        self._state = GatewayState(self._state.sent, self._state.received + 1)
        rec = {"ch": "gateway_rx", "t": now, "id": bf.frame.arbitration_id, "sender": bf.sender,
               "data": bf.frame.data.hex()}
        return Step(wake=self._wake(), telemetry=(rec,))
