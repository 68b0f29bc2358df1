"""Tests for jitterloop.protocol.keys."""

import dataclasses
import doctest

import pytest

import jitterloop.protocol.keys
from jitterloop.protocol.keys import KeyExprError, Keys, validate_chunk, validate_prefix


def test_doctests():
    assert doctest.testmod(jitterloop.protocol.keys).failed == 0


def test_default_keys():
    keys = Keys()
    assert (keys.prefix, keys.loop) == ("jitterloop", "l1")
    assert keys.bus_tx("sensor") == "jitterloop/l1/bus/tx/sensor"
    assert keys.bus_rx("controller") == "jitterloop/l1/bus/rx/controller"
    assert keys.bus_tx_all == "jitterloop/l1/bus/tx/*"
    assert keys.bus_rx_all == "jitterloop/l1/bus/rx/*"
    assert keys.phys_u == "jitterloop/l1/phys/u"
    assert keys.phys_y == "jitterloop/l1/phys/y"
    assert keys.telemetry("actuator") == "jitterloop/l1/telemetry/actuator"
    assert keys.telemetry_all == "jitterloop/l1/telemetry/*"
    assert keys.clock("tick") == "jitterloop/clock/tick"
    assert keys.clock_all == "jitterloop/clock/*"
    assert keys.loop_all == "jitterloop/l1/**"
    assert keys.everything == "jitterloop/**"


def test_clock_is_shared_between_loops():
    assert Keys(loop="l1").clock("tick") == Keys(loop="l2").clock("tick")
    assert Keys(loop="l1").phys_y != Keys(loop="l2").phys_y


def test_multi_chunk_prefix():
    assert Keys(prefix="lab/bench2", loop="l2").bus_rx("bus") == "lab/bench2/l2/bus/rx/bus"


@pytest.mark.parametrize("char", ["*", "$", "#", "?"])
def test_prefix_rejects_wildcards_naming_the_character(char):
    with pytest.raises(KeyExprError) as info:
        Keys(prefix=f"jitter{char}loop")
    assert repr(char) in str(info.value)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    ("prefix", "fragment"),
    [("", "non-empty"), ("/jitterloop", "leading or trailing"), ("jitterloop/", "leading or trailing"),
     ("a//b", "empty chunk")],
)
def test_prefix_shape(prefix, fragment):
    with pytest.raises(KeyExprError, match=fragment):
        validate_prefix(prefix)


def test_prefix_must_be_a_string():
    with pytest.raises(KeyExprError, match="expected a str"):
        Keys(prefix=None)


@pytest.mark.parametrize("loop", ["", "l/1", "l*", "**"])
def test_loop_is_one_chunk(loop):
    with pytest.raises(KeyExprError, match="loop"):
        Keys(loop=loop)


@pytest.mark.parametrize("node", ["", "a/b", "*", "node?"])
def test_node_is_one_chunk(node):
    keys = Keys()
    for method in (keys.bus_tx, keys.bus_rx, keys.telemetry):
        with pytest.raises(KeyExprError, match="node"):
            method(node)
    with pytest.raises(KeyExprError, match="topic"):
        keys.clock(node)


def test_node_from_bus_tx():
    keys = Keys(prefix="lab", loop="l2")
    assert keys.node_from_bus_tx(keys.bus_tx("sensor")) == "sensor"
    for bad in ("lab/l1/bus/tx/sensor", "lab/l2/bus/rx/sensor", "lab/l2/bus/tx/", "lab/l2/bus/tx/a/b"):
        with pytest.raises(KeyExprError, match="expected lab/l2/bus/tx/"):
            keys.node_from_bus_tx(bad)


def test_split_bus_tx_for_a_shared_bus_proxy():
    keys = Keys(prefix="lab/bench")
    assert keys.bus_tx_all_loops == "lab/bench/*/bus/tx/*"
    assert keys.split_bus_tx(Keys(prefix="lab/bench", loop="l2").bus_tx("sensor")) == ("l2", "sensor")
    for bad in ("lab/bench/l2/bus/rx/sensor", "lab/l2/bus/tx/sensor", "lab/bench/l2/bus/tx/a/b",
                "lab/bench//bus/tx/a", "lab/bench/l2/bus/tx/"):
        with pytest.raises(KeyExprError, match="expected lab/bench/"):
            keys.split_bus_tx(bad)


def test_validate_chunk_returns_value():
    assert validate_chunk("node", "plant") == "plant"


def test_keys_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        Keys().prefix = "other"
