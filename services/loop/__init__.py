"""The loop: wiring of nodes and the scenario that builds them (which nodes, links, ids and priorities)."""

__all__: list[str] = []
