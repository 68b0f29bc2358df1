"""Plant node: hosts the physical process (the event-driven simulator).

With a checkpoint (set by the service factory) the host saves the plant's
state ``(t, x, u)`` after every event; a host restarted after a crash
restores it, and its first event propagates it to the present with the input
held (exactly: the physics does not stop while its simulator is down;
commands sent meanwhile reached no one, and the measurement noise stream
starts again from its seed).
"""

from __future__ import annotations

import warnings

from jitterloop.plant.lti import LtiPlant
from jitterloop.plant.simulator import PlantSimulator

from jitterloop.services.nodes.messages import Applied, Output, Read
from jitterloop.services.nodes.node import Send, Step

__all__ = ["PlantNode"]


class PlantNode:
    """Answers the sensor's strobe with ``y(t)`` and holds the actuator's input.

    Ports: in ``read`` (strobe), in ``u`` (actuator), out ``y`` (to sensor).
    """

    kind = "plant"
    inputs = ("read", "u")
    outputs = ("y",)
    feedthrough = {"read": ("y",), "u": ()}

    def __init__(self, plant: LtiPlant, noise_std: float = 0.0, seed: int | None = None, name: str = "plant"):
        self.name = name
        self.sim = PlantSimulator(plant, noise_std=noise_std, seed=seed)
        self.checkpoint = None  # set by the service factory: gets the state after every event
        self.restored = False  # True when the state came from a checkpoint

    @property
    def state(self):
        return self.sim.state

    def on_start(self, now: float) -> Step:
        if self.restored and self.sim.state.t > now:  # not this run's past: never run time backwards
            warnings.warn(f"plant: the checkpoint is at t = {self.sim.state.t:g} s, after the start at {now:g} s "
                          "(another campaign's?): starting from rest", RuntimeWarning, stacklevel=2)
            self.sim = PlantSimulator(self.sim.plant, noise_std=self.sim.noise_std, seed=self.sim.seed)
            self.restored = False
        if self.restored:  # a restarted host: the physics went on meanwhile with the input held
            return Step(telemetry=({"ch": "restart", "t": now, "node": self.name, "restored": True,
                                    "t_checkpoint": self.sim.state.t, "x": self.sim.state.x.tolist()},))
        return Step(telemetry=({"ch": "plant_init", "t": now, "x": self.sim.state.x.tolist()},))

    def on_timer(self, now: float) -> Step:
        return Step()

    def on_message(self, now: float, port: str, msg) -> Step:
        if isinstance(msg, Read):
            step = Step(sends=(Send("y", Output(msg.k, self.sim.measure(now))),))
        elif isinstance(msg, Applied):
            self.sim.apply(now, msg.u)
            step = Step()
        else:
            raise TypeError(f"plant: unexpected message {type(msg).__name__} on port {port!r}")
        if self.checkpoint is not None:
            self.checkpoint.save(self.sim.state)
        return step
