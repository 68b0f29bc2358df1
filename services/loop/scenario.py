"""The paper's experiment: one scenario, built as a loop of nodes and run.

A :class:`Scenario` names a plant preset, a delay profile, a model and a
seed; :func:`build_loop` wires sensor, CAN bus, controller, actuator and
plant; :func:`jitterloop.services.studies.experiment.run_inproc` runs it on
the in-process runtime and returns the telemetry as a
:class:`jitterloop.analysis.runlog.RunLog`.

The bus carries M1 and M2 as real frames (500 kbit/s by default) and holds
M2 of sample ``k`` so that the actuator applies ``u(k)`` at
``kh + tau_k``, ``tau_k`` from the delay profile: the sampling-to-actuation
delay the paper prescribes, with the frames' own bus time inside it.
"""

from __future__ import annotations

from dataclasses import MISSING, asdict, dataclass, fields, replace

from jitterloop.plant.arx import arx_model
from jitterloop.plant.delays import DelayProfile, delay_profile
from jitterloop.plant.lti import preset
from jitterloop.protocol.codec import ACTUATION_IDS, SAMPLE_IDS, Codec

from jitterloop.services.nodes.actuator import ActuatorNode
from jitterloop.services.nodes.controller import ControllerConfig, ControllerNode
from jitterloop.services.nodes.bus import BusConfig, CanBusNode
from jitterloop.services.nodes.plant_host import PlantNode
from jitterloop.services.nodes.pole_placement import design_spec
from jitterloop.services.nodes.sensor import SensorNode
from jitterloop.services.loop.options import NodeOptions
from jitterloop.services.loop.wiring import Wiring
from jitterloop.plant.paper import N_SAMPLES as PAPER_N_SAMPLES

__all__ = ["Scenario", "N_SAMPLES", "LINKS", "NODE_NAMES", "BITRATE", "bus_config", "build_node", "build_nodes",
           "build_loop", "paper_scenarios"]

#: The paper's run length (:data:`jitterloop.plant.paper.N_SAMPLES`).
N_SAMPLES = PAPER_N_SAMPLES

LINKS = (
    "sensor.read -> plant.read",
    "plant.y -> sensor.y",
    "sensor.tx -> bus.tx_sensor",
    "bus.rx_controller -> controller.rx",
    "controller.tx -> bus.tx_controller",
    "bus.rx_actuator -> actuator.rx",
    "actuator.u -> plant.u",
)

#: Default bus bitrate (bit/s): an 8-byte frame takes about 0.25 ms, so M1
#: and M2 fit inside the second-order plant's 0.76 ms reference delay.
BITRATE = 500_000


@dataclass(frozen=True)
class Scenario:
    """One run of the paper's experiment.

    Attributes
    ----------
    plant : str
        ``"first"`` or ``"second"``.
    delay : str
        ``"ref"``, ``"rd75"``, ``"rd100"``, ``"gam"`` or ``"file"``.
    model : int
        1 (ignores the delay) or 2 (fractional dead-time).
    seed : int
        Seeds the delay sequence and the measurement noise.
    n_samples : int
    noise_std : float
        Measurement noise (0: the paper's noise-free simulation).
    delay_file : str, optional
        CSV of delays for ``delay == "file"``.
    delay_bound : float
        Bound of a ``"uniform"`` delay as a fraction of ``h`` (sweeps).
    h : float, optional
        Overrides the preset's sampling period (sweeps).
    bitrate : int
        CAN bitrate.
    loop : str
        Which loop's frame ids (``"l1"`` or ``"l2"``) the nodes use.
    half_period : int, optional
        Overrides the reference's half period in samples (sweeps keep the
        experiment in seconds when they change ``h``).
    """

    plant: str
    delay: str
    model: int
    seed: int = 0
    n_samples: int = N_SAMPLES
    noise_std: float = 0.0
    delay_file: str | None = None
    delay_bound: float = 1.0
    h: float | None = None
    bitrate: int = BITRATE
    loop: str = "l1"
    half_period: int | None = None

    @property
    def preset(self):
        return preset(self.plant)

    @property
    def period(self) -> float:
        return self.preset.h if self.h is None else float(self.h)

    def to_dict(self) -> dict:
        """Every field as plain values: what a recording stores to be run again (:meth:`from_dict`)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Scenario":
        """The scenario of :meth:`to_dict`; an unknown or missing field is a ``ValueError`` naming it."""
        if not isinstance(d, dict):
            raise ValueError(f"scenario: expected an object, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"scenario: unknown field(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        missing = [f.name for f in fields(cls) if f.name not in d and f.default is MISSING]
        if missing:
            raise ValueError(f"scenario: missing field(s) {', '.join(missing)}")
        return cls(**d)

    def profile(self) -> DelayProfile:
        p = self.preset
        return delay_profile(self.delay, self.period, p.ref_delay, self.delay_file, self.delay_bound)

    def controller_config(self) -> ControllerConfig:
        p = self.preset
        hp = self.half_period
        if hp is not None and not (isinstance(hp, int) and not isinstance(hp, bool) and hp >= 1):
            raise ValueError(f"scenario: half_period must be a whole number of samples >= 1, got {hp!r}")
        cfg = ControllerConfig(arx_model(p.plant.order, self.model), design_spec(self.plant, self.period))
        return cfg if self.half_period is None else replace(cfg, half_period=int(self.half_period))


def bus_config(scenario: Scenario) -> BusConfig:
    """The bus of one loop: M1 to the controller, M2 (delay injected) to the actuator."""
    taus = scenario.profile().sequence(scenario.n_samples, scenario.seed)
    loop = scenario.loop
    return BusConfig(
        bitrate=scenario.bitrate,
        senders=("sensor", "controller"),
        receivers={"controller": (SAMPLE_IDS[loop],), "actuator": (ACTUATION_IDS[loop],)},
        inject={ACTUATION_IDS[loop]: tuple(taus)},
        seed=scenario.seed,
    )


_CODEC: list[Codec] = []


def shared_codec() -> Codec:
    """One parsed DBC per process (a codec holds no per-run state)."""
    if not _CODEC:
        _CODEC.append(Codec())
    return _CODEC[0]


_BUILD = {
    "sensor": lambda sc, o, codec: SensorNode(sc.period, sc.n_samples, sc.loop, codec=codec, secoc=o.secoc),
    "bus": lambda sc, o, codec: CanBusNode(bus_config(sc), codec=codec),
    "controller": lambda sc, o, codec: ControllerNode(sc.controller_config(), sc.loop, codec=codec, secoc=o.secoc),
    "actuator": lambda sc, o, codec: ActuatorNode(sc.loop, codec=codec, secoc=o.secoc, watchdog=o.watchdog,
                                                  fail_safe=o.fail_safe),
    "plant": lambda sc, o, codec: PlantNode(sc.preset.plant, sc.noise_std,
                                            seed=None if sc.noise_std == 0 else sc.seed + 1),
}

#: The nodes of one loop, in the order of the wiring.
NODE_NAMES = tuple(_BUILD)


def build_node(scenario: Scenario, name: str, options: NodeOptions | None = None):
    """Node ``name`` of one scenario, fresh, with ``options``' protections (only that node is built)."""
    try:
        build = _BUILD[name]
    except KeyError:
        raise KeyError(f"no node {name!r} in the loop; nodes: {', '.join(NODE_NAMES)}") from None
    return build(scenario, options or NodeOptions(), shared_codec())


def build_nodes(scenario: Scenario, options: NodeOptions | None = None) -> list:
    """The five nodes of one scenario, fresh, with ``options``' protections."""
    return [build_node(scenario, name, options) for name in NODE_NAMES]


def build_loop(scenario: Scenario, options: NodeOptions | None = None) -> Wiring:
    """Wire the five nodes of one scenario."""
    return Wiring(build_nodes(scenario, options), LINKS)


def paper_scenarios(seeds) -> list[Scenario]:
    """All 16 runs of the paper (2 plants x 4 delays x 2 models) per seed."""
    return [
        Scenario(plant, delay, model, seed)
        for seed in seeds
        for plant in ("first", "second")
        for delay in ("ref", "rd75", "rd100", "gam")
        for model in (1, 2)
    ]
