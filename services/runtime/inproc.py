"""In-process runtime: every node in one event loop, virtual time.

The reference runtime and the fast path for sweeps. Time is virtual and
owned here alone. The execution model (shared with the Zenoh virtual-clock
runtime, which must give bit-identical results) is *rounds within an
instant*:

1. time advances to the earliest pending wake-up ``T``;
2. round 0: every node whose wake-up is ``T`` runs ``on_timer(T)``;
3. every message sent in round ``r`` is delivered in round ``r + 1``; in a
   round a node first runs a timer that fell due at ``T`` (requested during
   the previous round), then its messages, sorted by (sender priority, sender
   name, sender's own send counter) - an order that does not depend on how a
   transport interleaves arrivals;
4. rounds repeat until no message is left at ``T``, then time advances.

Node priorities (:data:`jitterloop.services.nodes.node.PRIORITY`) make same-instant work
follow the stated order: sample, bus, controller, actuator, plant.
"""

from __future__ import annotations

import heapq
import math

from jitterloop.services.nodes.node import PRIORITY
from jitterloop.services.loop.wiring import Wiring

__all__ = ["InProcessRuntime", "node_order"]


def node_order(wiring: Wiring) -> list[str]:
    """Node names by (priority, name): the order of work within a round."""
    return sorted(wiring.nodes, key=lambda n: (PRIORITY.get(wiring.nodes[n].kind, 9), n))


class InProcessRuntime:
    """Host a :class:`~jitterloop.services.loop.wiring.Wiring` of nodes in one process.

    Parameters
    ----------
    wiring : Wiring
    on_telemetry : callable, optional
        Also called as ``on_telemetry(node_name, record)`` for every
        telemetry record as it is made (a recording writer's ``add``).
    keep : bool
        Collect the records in :attr:`telemetry` (default).
    """

    def __init__(self, wiring: Wiring, on_telemetry=None, keep: bool = True):
        self.wiring = wiring
        self.now = 0.0
        self.telemetry: list[tuple[str, dict]] = []
        append = self.telemetry.append
        if on_telemetry is None:
            self._sink = (lambda name, rec: append((name, rec))) if keep else (lambda name, rec: None)
        elif keep:
            self._sink = lambda name, rec: (append((name, rec)), on_telemetry(name, rec))
        else:
            self._sink = on_telemetry
        self._order = node_order(wiring)
        self._rank = {n: i for i, n in enumerate(self._order)}
        self._prio = {n: PRIORITY.get(wiring.nodes[n].kind, 9) for n in wiring.nodes}
        self._timer: dict[str, float] = {}
        self._heap: list[tuple[float, str]] = []
        self._sent = {n: 0 for n in wiring.nodes}
        self.rounds = 0
        self.events = 0

    def _collect(self, name: str, step, outbox: dict) -> None:
        if step.telemetry:
            sink = self._sink
            for rec in step.telemetry:
                sink(name, rec)
        if step.sends:
            prio = self._prio[name]
            fanout = self.wiring.fanout
            for send in step.sends:
                seq = self._sent[name]
                self._sent[name] = seq + 1
                for dst, port in fanout.get((name, send.port), ()):
                    box = outbox.get(dst)
                    if box is None:
                        box = outbox[dst] = []
                    box.append(((prio, name, seq), port, send.msg))
        wake = step.wake
        if wake is not None and self._timer.get(name) != wake:
            if not wake >= self.now:
                raise RuntimeError(f"node {name!r} asked to wake at {wake!r}, before now = {self.now!r}")
            self._timer[name] = wake
            heapq.heappush(self._heap, (wake, name))

    def run(self, until: float = math.inf) -> "InProcessRuntime":
        """Start every node, then run instants until nothing is pending or ``until``."""
        nodes = self.wiring.nodes
        outbox: dict = {}
        for name in self._order:  # the start round
            self._collect(name, nodes[name].on_start(self.now), outbox)
        self._instant(outbox, timers=True)
        heap = self._heap
        while heap:
            t = heap[0][0]
            if t > until:
                break
            self.now = t
            self._instant({}, timers=True)
        return self

    def _due(self) -> list[str]:
        due = []
        heap = self._heap
        timer = self._timer
        now = self.now
        while heap and heap[0][0] <= now:
            t, name = heapq.heappop(heap)
            if timer.get(name) == t:
                del timer[name]
                due.append(name)
        return due

    def _instant(self, inbox: dict, timers: bool) -> None:
        nodes = self.wiring.nodes
        rank = self._rank
        now = self.now
        check_timers = timers
        while True:
            due = self._due() if check_timers else ()
            check_timers = True
            if not due and not inbox:
                return
            self.rounds += 1
            outbox: dict = {}
            if not inbox and len(due) == 1:
                active = due
            elif not due and len(inbox) == 1:
                active = list(inbox)
            else:
                active = sorted(set(due).union(inbox), key=rank.__getitem__)
            for name in active:
                node = nodes[name]
                if name in due:
                    self.events += 1
                    self._collect(name, node.on_timer(now), outbox)
                msgs = inbox.get(name)
                if msgs:
                    if len(msgs) > 1:
                        msgs.sort(key=lambda m: m[0])
                    for _, port, msg in msgs:
                        self.events += 1
                        self._collect(name, node.on_message(now, port, msg), outbox)
            inbox = outbox
