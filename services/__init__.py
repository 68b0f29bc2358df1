"""Nodes, runtimes, deployment, studies and the command line of jitterloop.

Rooms by role, in import order (each imports only the rooms above it):

``nodes``    the sensor, bus proxy, controller, actuator and plant host: pure state machines
``loop``     the wiring and the scenario that builds a loop of nodes
``runtime``  in process, Zenoh virtual clock, Zenoh wall clock; the recorder; checkpoints
``deploy``   one service per process, its config, the launcher, the router, access control
``studies``  reproduce, sweep, sensitivity, chaos, shared bus, bench
``cli``      the ``jitterloop`` command line
"""

__all__: list[str] = []
