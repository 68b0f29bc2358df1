"""Several control loops on one CAN bus, with background traffic.

:func:`build_shared_bus` wires one control loop per
:class:`~jitterloop.services.loop.scenario.Scenario` (sensor, controller, actuator and
plant, as :func:`jitterloop.services.loop.scenario.build_loop` does for one) around a
single :class:`~jitterloop.services.nodes.bus.CanBusNode`. Each loop keeps its own frame ids
and so its own priorities (the DBC's ``L1_*`` and ``L2_*`` messages, chosen
by ``Scenario.loop``), its node names carry the loop as a prefix
(``l1_sensor``, ``l1_controller``, ``l1_actuator``, ``l1_plant``; the bus is
``bus``), and the bus injects each loop's delay profile on that loop's M2.
Background frames (:class:`~jitterloop.services.nodes.bus.BackgroundSource`) compete with
the loops' frames, so the delay a loop experiences is its injected profile
plus the MAC delay of arbitration and non-preemptive blocking.

Priorities on the shared bus, highest first (ids from ``jitterloop.protocol.codec``):
BG_Fast 0x080, L1_M2 0x108, L1_M1 0x110, L2_M2 0x118, L2_M1 0x120,
BG_Status 0x200, BG_Sporadic 0x300. The sporadic source has the lowest
priority, so it only ever blocks a loop frame for at most one frame time
and a response-time bound of every loop frame exists.

:data:`DEFAULT_BACKGROUND` is the load the DBC's cycle times describe:
BG_Fast every 10 ms, BG_Status every 100 ms and BG_Sporadic with exponential
inter-arrival times of mean 50 ms, about 3 % of a 500 kbit/s bus. Both
periodic sources start at ``t = 0``, in phase with the loops' sampling
instants (2.8 s and 0.33 s are multiples of 10 ms), so a sample's M1
regularly meets a BG_Fast frame in the same bit and loses arbitration: the
MAC-induced jitter is real, not a rare coincidence.

:func:`run_shared_bus` runs the wiring in process up to the end of the
longest loop (background traffic never stops by itself) and returns a
:class:`SharedBusRun`: one :class:`~jitterloop.analysis.runlog.RunLog` per loop, built
from the telemetry of that loop's nodes only, and the bus's own records.

What it omits: the loops share nothing but the bus (no common clock
drift, no shared processor); each loop's ``Scenario.bitrate`` is ignored in
favour of the one ``bitrate`` of the shared bus.

Examples
--------
>>> from jitterloop.services.loop.scenario import Scenario
>>> wiring = build_shared_bus([Scenario("first", "ref", 1, loop="l1"),
...                            Scenario("second", "ref", 1, loop="l2")])
>>> sorted(wiring.nodes)[:5]
['bus', 'l1_actuator', 'l1_controller', 'l1_plant', 'l1_sensor']
>>> wiring.nodes["bus"].config.senders
('l1_sensor', 'l1_controller', 'l2_sensor', 'l2_controller')
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

from jitterloop.analysis.runlog import RunLog, runlog_from_telemetry
from jitterloop.protocol.codec import ACTUATION_IDS, LOOPS, SAMPLE_IDS

from jitterloop.services.nodes.actuator import ActuatorNode
from jitterloop.services.nodes.bus import BackgroundSource, BusConfig, CanBusNode
from jitterloop.services.nodes.controller import ControllerNode
from jitterloop.services.loop.scenario import BITRATE, Scenario, shared_codec
from jitterloop.services.runtime.inproc import InProcessRuntime
from jitterloop.services.nodes.plant_host import PlantNode
from jitterloop.services.nodes.sensor import SensorNode
from jitterloop.services.loop.wiring import Wiring

__all__ = [
    "DEFAULT_BACKGROUND",
    "BUS_NAME",
    "SharedBusError",
    "SharedBusRun",
    "node_name",
    "loop_links",
    "shared_bus_config",
    "build_shared_bus",
    "run_shared_bus",
]

#: A moderate background load (the DBC's ``GenMsgCycleTime`` for the two
#: periodic messages, a sporadic message of mean inter-arrival 50 ms).
DEFAULT_BACKGROUND: tuple[BackgroundSource, ...] = (
    BackgroundSource("BG_Fast", 0.010),
    BackgroundSource("BG_Status", 0.100),
    BackgroundSource("BG_Sporadic", 0.050, sporadic=True),
)

#: Name of the one bus node.
BUS_NAME = "bus"

_ROLES = ("sensor", "controller", "actuator", "plant")


class SharedBusError(ValueError):
    """Scenarios that cannot share one bus (duplicate or unknown loop)."""


def node_name(loop: str, role: str) -> str:
    """Name of a loop's node on the shared bus, e.g. ``node_name("l2", "sensor")``.

    Examples
    --------
    >>> node_name("l2", "sensor")
    'l2_sensor'
    """
    return f"{loop}_{role}"


def loop_links(loop: str) -> tuple[str, ...]:
    """The links of one loop around the shared bus (as :data:`jitterloop.services.loop.scenario.LINKS`).

    Examples
    --------
    >>> loop_links("l1")[2]
    'l1_sensor.tx -> bus.tx_l1_sensor'
    """
    s, c, a, p = (node_name(loop, role) for role in _ROLES)
    return (
        f"{s}.read -> {p}.read",
        f"{p}.y -> {s}.y",
        f"{s}.tx -> {BUS_NAME}.tx_{s}",
        f"{BUS_NAME}.rx_{c} -> {c}.rx",
        f"{c}.tx -> {BUS_NAME}.tx_{c}",
        f"{BUS_NAME}.rx_{a} -> {a}.rx",
        f"{a}.u -> {p}.u",
    )


def _checked(scenarios: Sequence[Scenario]) -> tuple[Scenario, ...]:
    scenarios = tuple(scenarios)
    if not scenarios:
        raise SharedBusError("scenarios: expected at least one scenario, got none")
    seen: dict[str, int] = {}
    for i, sc in enumerate(scenarios):
        if sc.loop not in LOOPS:
            valid = ", ".join(repr(name) for name in LOOPS)
            raise SharedBusError(f"scenario {i}: expected loop one of {valid}, got {sc.loop!r}")
        if sc.loop in seen:
            raise SharedBusError(
                f"scenario {i}: loop {sc.loop!r} is already used by scenario {seen[sc.loop]}; "
                "each loop needs its own frame ids"
            )
        seen[sc.loop] = i
    return scenarios


def shared_bus_config(
    scenarios: Sequence[Scenario],
    background: Sequence[BackgroundSource] = DEFAULT_BACKGROUND,
    bit_error_rate: float = 0.0,
    bitrate: int = BITRATE,
    seed: int = 0,
) -> BusConfig:
    """The configuration of the one bus that carries every scenario's loop.

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per loop, each with a distinct ``loop``.
    background : sequence of BackgroundSource
        Traffic of other nodes.
    bit_error_rate : float
        Probability that any one bit is corrupted.
    bitrate : int
        The bus bitrate (each scenario's own ``bitrate`` is ignored).
    seed : int
        Seeds the bus's sporadic traffic and bit errors (each scenario's
        delay sequence keeps its own ``seed``).

    Returns
    -------
    BusConfig
        Senders ``lN_sensor`` and ``lN_controller`` per loop; receivers
        ``lN_controller`` (that loop's M1 id) and ``lN_actuator`` (its M2 id);
        each loop's delay sequence injected on its M2 id.
    """
    scenarios = _checked(scenarios)
    senders: list[str] = []
    receivers: dict[str, tuple[int, ...]] = {}
    inject: dict[int, tuple[float, ...]] = {}
    for sc in scenarios:
        loop = sc.loop
        senders += [node_name(loop, "sensor"), node_name(loop, "controller")]
        receivers[node_name(loop, "controller")] = (SAMPLE_IDS[loop],)
        receivers[node_name(loop, "actuator")] = (ACTUATION_IDS[loop],)
        taus = sc.profile().sequence(sc.n_samples, sc.seed)
        inject[ACTUATION_IDS[loop]] = tuple(float(t) for t in taus)
    return BusConfig(
        bitrate=bitrate,
        senders=tuple(senders),
        receivers=receivers,
        inject=inject,
        background=tuple(background),
        bit_error_rate=bit_error_rate,
        seed=seed,
    )


def build_shared_bus(
    scenarios: Sequence[Scenario],
    background: Sequence[BackgroundSource] = DEFAULT_BACKGROUND,
    bit_error_rate: float = 0.0,
    bitrate: int = BITRATE,
    seed: int = 0,
) -> Wiring:
    """Wire one control loop per scenario around one CAN bus.

    Parameters
    ----------
    scenarios, background, bit_error_rate, bitrate, seed
        See :func:`shared_bus_config`.
    on_telemetry : callable, optional
        ``on_telemetry(node, record)`` for every record as it is made (e.g. a
        recording writer's ``add``).

    Returns
    -------
    Wiring
        Checked wiring of ``bus`` and, per loop ``lN``, the nodes
        ``lN_sensor``, ``lN_controller``, ``lN_actuator`` and ``lN_plant``.

    Raises
    ------
    SharedBusError
        If there is no scenario, a loop is unknown or two scenarios use
        the same loop.
    jitterloop.services.loop.wiring.WiringError
        If the wiring fails its checks.
    """
    config = shared_bus_config(scenarios, background, bit_error_rate, bitrate, seed)
    codec = shared_codec()
    nodes: list = [CanBusNode(config, name=BUS_NAME, codec=codec)]
    links: list[str] = []
    for sc in _checked(scenarios):
        loop = sc.loop
        nodes += [
            SensorNode(sc.period, sc.n_samples, loop, name=node_name(loop, "sensor"), codec=codec),
            ControllerNode(sc.controller_config(), loop, name=node_name(loop, "controller"), codec=codec),
            ActuatorNode(loop, name=node_name(loop, "actuator"), codec=codec,
                         **({} if sc.actuator_deadline() is None else {"deadline": sc.actuator_deadline()})),
            PlantNode(sc.preset.plant, sc.noise_std, seed=None if sc.noise_std == 0 else sc.seed + 1,
                      name=node_name(loop, "plant"),
                      **({"input_delay": float(sc.input_delay)} if sc.input_delay else {})),
        ]
        links += loop_links(loop)
    return Wiring(nodes, links)


@dataclass(frozen=True)
class SharedBusRun:
    """Result of :func:`run_shared_bus`.

    Attributes
    ----------
    logs : Mapping[str, RunLog]
        One log per loop name, in scenario order.
    bus : tuple of dict
        The bus's telemetry records in time order (channels ``bus``: one per
        delivered frame; ``bus_error``: one per corrupted transmission).
    stats : Mapping[str, float]
        The bus's counters at the end (``delivered``, ``errors``,
        ``busy_time``, ``late_injections``).
    until : float
        Simulated time the run stopped at.
    """

    logs: Mapping[str, RunLog]
    bus: tuple[dict, ...] = field(repr=False)
    stats: Mapping[str, float] = field(default_factory=dict)
    until: float = 0.0

    def __getitem__(self, loop: str) -> RunLog:
        return self.logs[loop]

    def frames(self, loop: str | None = None) -> tuple[dict, ...]:
        """Delivered-frame records, all or those sent by one loop's nodes."""
        recs = (r for r in self.bus if r["ch"] == "bus")
        if loop is None:
            return tuple(recs)
        prefix = f"{loop}_"
        return tuple(r for r in recs if str(r["sender"]).startswith(prefix))


def run_shared_bus(
    scenarios: Sequence[Scenario],
    background: Sequence[BackgroundSource] = DEFAULT_BACKGROUND,
    bit_error_rate: float = 0.0,
    bitrate: int = BITRATE,
    seed: int = 0,
    on_telemetry=None,
) -> SharedBusRun:
    """Run the loops of :func:`build_shared_bus` in process.

    The run stops at ``max(n_samples * h)`` over the scenarios: every
    loop's last actuation falls before it (the delays are below ``h``),
    while the background traffic would go on for ever.

    Parameters
    ----------
    scenarios, background, bit_error_rate, bitrate, seed
        See :func:`shared_bus_config`.
    on_telemetry : callable, optional
        ``on_telemetry(node, record)`` for every record as it is made (e.g. a
        recording writer's ``add``).

    Returns
    -------
    SharedBusRun
        Per-loop :class:`RunLog` (records of the nodes named ``lN_*``) and
        the bus telemetry.
    """
    scenarios = _checked(scenarios)
    wiring = build_shared_bus(scenarios, background, bit_error_rate, bitrate, seed)
    until = max(sc.n_samples * sc.period for sc in scenarios)
    rt = InProcessRuntime(wiring, on_telemetry=on_telemetry)
    rt.run(until=until)
    logs = {}
    for sc in scenarios:
        prefix = f"{sc.loop}_"
        logs[sc.loop] = runlog_from_telemetry(
            [(name, rec) for name, rec in rt.telemetry if name.startswith(prefix)], h=sc.period
        )
    bus = wiring.nodes[BUS_NAME]
    return SharedBusRun(
        logs=MappingProxyType(logs),
        bus=tuple(rec for name, rec in rt.telemetry if name == BUS_NAME),
        stats=MappingProxyType(dict(bus.stats)),
        until=until,
    )
