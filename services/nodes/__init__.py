"""The nodes: sensor, CAN bus proxy, controller (with its pole placement), actuator, plant host; pure state machines."""

__all__: list[str] = []
