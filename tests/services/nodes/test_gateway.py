"""jitterloop.services.nodes.gateway: a pure node that queues scheduled frames and reports deliveries."""

from __future__ import annotations

import pytest

from jitterloop.protocol.frame import CanFrame
from jitterloop.services.nodes.gateway import CanGatewayNode, GatewayState
from jitterloop.services.nodes.messages import BusFrame


def test_sends_each_scheduled_frame_at_its_time_in_order():
    a, b, c = CanFrame(0x300, b"\x01"), CanFrame(0x301, b"\x02"), CanFrame(0x302, b"")
    node = CanGatewayNode([(0.5, b), (0.2, a), (0.5, c)])
    assert node.on_start(0.0).wake == 0.2
    step = node.on_timer(0.2)
    assert [s.msg.frame for s in step.sends] == [a] and step.wake == 0.5
    step = node.on_timer(0.5)
    assert [s.msg.frame for s in step.sends] == [b, c] and step.wake is None  # stable within an instant
    assert [r["id"] for r in step.telemetry] == [0x301, 0x302] and node.state == GatewayState(3, 0)
    step = node.on_message(0.7, "rx", BusFrame(a, "bus", -1, 0.7, 0.7, 0.7))
    assert step.telemetry[0]["ch"] == "gateway_rx" and node.state == GatewayState(3, 1)


def test_refuses_a_bad_schedule():
    with pytest.raises(TypeError, match="CanFrame"):
        CanGatewayNode([(0.0, b"\x01")])
    with pytest.raises(ValueError, match="times >= 0"):
        CanGatewayNode([(-1.0, CanFrame(1, b""))])
