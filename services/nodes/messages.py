"""Value types that travel between nodes.

``BusFrame`` carries a CAN frame (M1, M2, background) through the bus;
``Read``, ``Output`` and ``Applied`` are the physical signal lines between
the plant and its sensor and actuator. The decoded contents of M1 and M2
are :class:`jitterloop.protocol.codec.Sample` and
:class:`~jitterloop.protocol.codec.Actuation`.
"""

from __future__ import annotations

from dataclasses import dataclass

from jitterloop.protocol.frame import CanFrame

__all__ = ["Read", "Output", "Applied", "BusFrame"]


@dataclass(frozen=True, slots=True)
class Read:
    """The sensor's sample-and-hold strobe at ``kh``."""

    k: int


@dataclass(frozen=True, slots=True)
class Output:
    """The plant output as the sensor's converter sees it."""

    k: int
    y: float


@dataclass(frozen=True, slots=True)
class Applied:
    """The value the actuator drives into the plant from now on."""

    k: int
    u: float


@dataclass(frozen=True, slots=True)
class BusFrame:
    """A CAN frame on its way through the bus, with the stamps analysis needs.

    Attributes
    ----------
    frame : jitterloop.protocol.frame.CanFrame
        What is on the wire (id, data).
    sender : str
        Node that queued it.
    k : int
        Sample index it belongs to (-1 for background traffic).
    t_sample : float
        Sampling instant of sample ``k`` (the start of the sampling-to-
        actuation delay), as stamped by the sensor.
    t_sent : float
        When the sender queued it.
    t_delivered : float
        When the bus delivered it (NaN before delivery).
    """

    frame: CanFrame
    sender: str
    k: int
    t_sample: float
    t_sent: float
    t_delivered: float = float("nan")
