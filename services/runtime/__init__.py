"""The runtimes that host nodes (in process, Zenoh virtual clock, Zenoh wall clock), the recorder and checkpoints."""

__all__: list[str] = []
