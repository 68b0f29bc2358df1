"""Studies built on the loop: reproduce, sweeps, sensitivity, chaos, shared bus, benchmarks."""

__all__: list[str] = []
