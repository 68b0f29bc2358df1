"""Zenoh key expressions of a jitterloop deployment.

Every key lives under one prefix (default ``"jitterloop"``), then the loop
(``"l1"``, ``"l2"``, ...), then the channel:

======================================  ======================================
``{prefix}/{loop}/bus/tx/{node}``       frames a node sends toward the bus proxy
``{prefix}/{loop}/bus/rx/{node}``       frames the bus proxy delivers to a node
``{prefix}/{loop}/phys/u``              physical actuation, actuator to plant
``{prefix}/{loop}/phys/y``              physical output, plant to sensor
``{prefix}/{loop}/telemetry/{node}``    a node's telemetry
``{prefix}/clock/{topic}``              clock control, shared by all loops
======================================  ======================================

The ``*_all`` properties are the wildcard expressions the bus proxy and the
recorders subscribe to. This module only builds strings; it does not import
Zenoh.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Keys", "KeyExprError", "DEFAULT_PREFIX", "validate_prefix", "validate_chunk"]

#: Prefix of all jitterloop keys unless configured otherwise.
DEFAULT_PREFIX = "jitterloop"

# Zenoh wildcards ('*', '**', '$*') and characters it reserves ('#', '?').
_FORBIDDEN = "*$#?"


class KeyExprError(ValueError):
    """A prefix, loop, node or topic that would make an invalid or wildcard key."""


def validate_prefix(prefix: str) -> str:
    """Check a key prefix: one or more chunks joined by '/'.

    Parameters
    ----------
    prefix : str
        Non-empty; no ``*``, ``$``, ``#`` or ``?``; no leading, trailing or
        doubled ``/``.

    Returns
    -------
    str
        ``prefix`` unchanged.

    Raises
    ------
    KeyExprError
        Naming the offending character or the empty chunk.

    Examples
    --------
    >>> validate_prefix("lab/bench2")
    'lab/bench2'
    >>> validate_prefix("lab/*")
    Traceback (most recent call last):
    ...
    jitterloop.protocol.keys.KeyExprError: prefix: expected no '*' (a Zenoh wildcard or reserved character), got 'lab/*'
    """
    return _validate("prefix", prefix, allow_slash=True)


def validate_chunk(what: str, chunk: str) -> str:
    """Check a single key chunk (loop, node or topic name): no '/' at all.

    Parameters
    ----------
    what : str
        The name of the field, for the error message.
    chunk : str
        The chunk to check.

    Returns
    -------
    str
        ``chunk`` unchanged.

    Raises
    ------
    KeyExprError
        If ``chunk`` is empty or holds ``/``, ``*``, ``$``, ``#`` or ``?``.

    Examples
    --------
    >>> validate_chunk("node", "sensor")
    'sensor'
    """
    return _validate(what, chunk, allow_slash=False)


def _validate(what: str, value: str, allow_slash: bool) -> str:
    if not isinstance(value, str):
        raise KeyExprError(f"{what}: expected a str, got {type(value).__name__}")
    if not value:
        raise KeyExprError(f"{what}: expected a non-empty string, got ''")
    for char in value:
        if char in _FORBIDDEN or (char == "/" and not allow_slash):
            reason = "a chunk separator" if char == "/" else "a Zenoh wildcard or reserved character"
            raise KeyExprError(f"{what}: expected no {char!r} ({reason}), got {value!r}")
    if value.startswith("/") or value.endswith("/"):
        raise KeyExprError(f"{what}: expected no leading or trailing '/', got {value!r}")
    if "//" in value:
        raise KeyExprError(f"{what}: expected no empty chunk ('//'), got {value!r}")
    return value


@dataclass(frozen=True, slots=True)
class Keys:
    """Key expressions of one control loop.

    Parameters
    ----------
    prefix : str, default "jitterloop"
        Common prefix of every key; see :func:`validate_prefix`.
    loop : str, default "l1"
        Loop name, a single chunk.

    Raises
    ------
    KeyExprError
        If ``prefix`` or ``loop`` is invalid.

    Examples
    --------
    >>> keys = Keys()
    >>> keys.bus_tx("sensor")
    'jitterloop/l1/bus/tx/sensor'
    >>> keys.bus_tx_all
    'jitterloop/l1/bus/tx/*'
    >>> Keys(prefix="lab", loop="l2").phys_u
    'lab/l2/phys/u'
    >>> keys.node_from_bus_tx("jitterloop/l1/bus/tx/sensor")
    'sensor'
    """

    prefix: str = DEFAULT_PREFIX
    loop: str = "l1"

    def __post_init__(self) -> None:
        validate_prefix(self.prefix)
        validate_chunk("loop", self.loop)

    @property
    def base(self) -> str:
        """``{prefix}/{loop}``, the root of this loop's keys."""
        return f"{self.prefix}/{self.loop}"

    def bus_tx(self, node: str) -> str:
        """``{prefix}/{loop}/bus/tx/{node}``: frames ``node`` sends to the bus proxy."""
        return f"{self.base}/bus/tx/{validate_chunk('node', node)}"

    def bus_rx(self, node: str) -> str:
        """``{prefix}/{loop}/bus/rx/{node}``: frames the bus proxy delivers to ``node``."""
        return f"{self.base}/bus/rx/{validate_chunk('node', node)}"

    @property
    def bus_tx_all(self) -> str:
        """``{prefix}/{loop}/bus/tx/*``: every sender's frames (the proxy's subscription)."""
        return f"{self.base}/bus/tx/*"

    @property
    def bus_tx_all_loops(self) -> str:
        """``{prefix}/*/bus/tx/*``: every sender of every loop.

        For one bus proxy carrying several loops (and the background
        traffic) on one emulated bus; see :meth:`split_bus_tx`.
        """
        return f"{self.prefix}/*/bus/tx/*"

    @property
    def bus_rx_all(self) -> str:
        """``{prefix}/{loop}/bus/rx/*``: every delivery (for recorders)."""
        return f"{self.base}/bus/rx/*"

    @property
    def phys_u(self) -> str:
        """``{prefix}/{loop}/phys/u``: the actuation the actuator applies to the plant."""
        return f"{self.base}/phys/u"

    @property
    def phys_y(self) -> str:
        """``{prefix}/{loop}/phys/y``: the plant output the sensor samples."""
        return f"{self.base}/phys/y"

    def telemetry(self, node: str) -> str:
        """``{prefix}/{loop}/telemetry/{node}``: ``node``'s telemetry."""
        return f"{self.base}/telemetry/{validate_chunk('node', node)}"

    @property
    def telemetry_all(self) -> str:
        """``{prefix}/{loop}/telemetry/*``: every node's telemetry."""
        return f"{self.base}/telemetry/*"

    def clock(self, topic: str) -> str:
        """``{prefix}/clock/{topic}``: clock control, shared by all loops.

        Parameters
        ----------
        topic : str
            A single chunk chosen by the runtime (e.g. ``"tick"``).
        """
        return f"{self.prefix}/clock/{validate_chunk('topic', topic)}"

    @property
    def clock_all(self) -> str:
        """``{prefix}/clock/*``: every clock-control topic."""
        return f"{self.prefix}/clock/*"

    @property
    def loop_all(self) -> str:
        """``{prefix}/{loop}/**``: everything of this loop."""
        return f"{self.base}/**"

    @property
    def everything(self) -> str:
        """``{prefix}/**``: every key of the deployment, all loops and the clock."""
        return f"{self.prefix}/**"

    def node_from_bus_tx(self, key: str) -> str:
        """The sender of a key matching :attr:`bus_tx_all`.

        Parameters
        ----------
        key : str
            A concrete key, as a sample arrives on the wildcard subscription.

        Returns
        -------
        str
            The ``{node}`` chunk.

        Raises
        ------
        KeyExprError
            If ``key`` is not ``{prefix}/{loop}/bus/tx/{node}`` for this loop.
        """
        head = f"{self.base}/bus/tx/"
        node = key[len(head):] if isinstance(key, str) and key.startswith(head) else ""
        if not node or "/" in node:
            raise KeyExprError(f"key: expected {head}{{node}}, got {key!r}")
        return validate_chunk("node", node)

    def split_bus_tx(self, key: str) -> tuple[str, str]:
        """Loop and sender of a key matching :attr:`bus_tx_all_loops`.

        Parameters
        ----------
        key : str
            A concrete key ``{prefix}/{loop}/bus/tx/{node}``, any loop.

        Returns
        -------
        tuple of str
            ``(loop, node)``.

        Raises
        ------
        KeyExprError
            If ``key`` does not have that form under this prefix.

        Examples
        --------
        >>> Keys().split_bus_tx("jitterloop/l2/bus/tx/controller")
        ('l2', 'controller')
        """
        head = f"{self.prefix}/"
        rest = key[len(head):] if isinstance(key, str) and key.startswith(head) else ""
        parts = rest.split("/")
        if len(parts) != 4 or parts[1:3] != ["bus", "tx"] or not parts[0] or not parts[3]:
            raise KeyExprError(f"key: expected {head}{{loop}}/bus/tx/{{node}}, got {key!r}")
        return validate_chunk("loop", parts[0]), validate_chunk("node", parts[3])
