"""Loop wiring: which output port feeds which input port, checked up front.

Building a :class:`Wiring` fails fast, naming the culprit, on a duplicate
node name, an unknown node or port, an input nobody feeds, or a zero-delay
cycle (a chain of same-instant feedthroughs that leads back to itself).
Nodes declare their same-instant feedthrough as ``feedthrough = {input:
(outputs...)}``; a node without one is taken to feed every input through to
every output.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Link", "Wiring", "WiringError"]


class WiringError(ValueError):
    """The loop cannot be built as wired."""


@dataclass(frozen=True, slots=True)
class Link:
    """``src.src_port -> dst.dst_port``."""

    src: str
    src_port: str
    dst: str
    dst_port: str

    @classmethod
    def parse(cls, text: str) -> "Link":
        """From ``"sensor.tx -> network.from_sensor"``."""
        try:
            left, right = (part.strip() for part in text.split("->"))
            src, src_port = left.split(".")
            dst, dst_port = right.split(".")
        except ValueError:
            raise WiringError(f"expected 'node.port -> node.port', got {text!r}") from None
        return cls(src, src_port, dst, dst_port)


class Wiring:
    """Checked wiring of named nodes.

    Parameters
    ----------
    nodes : sequence of node
    links : sequence of Link or str
    """

    def __init__(self, nodes, links):
        self.nodes: dict = {}
        for node in nodes:
            if node.name in self.nodes:
                raise WiringError(f"duplicate node name {node.name!r}")
            self.nodes[node.name] = node
        self.links = tuple(Link.parse(l) if isinstance(l, str) else l for l in links)
        self.fanout: dict[tuple[str, str], list[tuple[str, str]]] = {}
        fed = set()
        for link in self.links:
            for name, port, side in ((link.src, link.src_port, "outputs"), (link.dst, link.dst_port, "inputs")):
                node = self.nodes.get(name)
                if node is None:
                    raise WiringError(f"link {link}: unknown node {name!r}; nodes: {', '.join(self.nodes)}")
                if port not in getattr(node, side):
                    raise WiringError(
                        f"link {link}: node {name!r} has no {side[:-1]} port {port!r}; "
                        f"its {side}: {', '.join(getattr(node, side)) or 'none'}"
                    )
            self.fanout.setdefault((link.src, link.src_port), []).append((link.dst, link.dst_port))
            fed.add((link.dst, link.dst_port))
        for node in self.nodes.values():
            for port in node.inputs:
                if (node.name, port) not in fed:
                    raise WiringError(f"input {node.name}.{port} is not fed by any link")
        self._check_cycles()

    def _feeds(self, name: str, port: str) -> tuple[str, ...]:
        node = self.nodes[name]
        ft = getattr(node, "feedthrough", None)
        return tuple(node.outputs) if ft is None else tuple(ft.get(port, ()))

    def _check_cycles(self) -> None:
        # Depth-first search over input ports; an edge in -> out -> linked inputs.
        WHITE, GREY, BLACK = 0, 1, 2
        color: dict[tuple[str, str], int] = {}

        def visit(v, path):
            color[v] = GREY
            for out in self._feeds(*v):
                for w in self.fanout.get((v[0], out), ()):
                    c = color.get(w, WHITE)
                    if c == GREY:
                        cycle = path[path.index(w):] + [w]
                        raise WiringError("zero-delay cycle: " + " -> ".join(f"{n}.{p}" for n, p in cycle))
                    if c == WHITE:
                        visit(w, path + [w])
            color[v] = BLACK

        for name, node in self.nodes.items():
            for port in node.inputs:
                if color.get((name, port), WHITE) == WHITE:
                    visit((name, port), [(name, port)])
