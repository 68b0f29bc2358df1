"""Tests for jitterloop.protocol.arbitration, against a wired-AND simulation of the bus."""

import doctest
import random

import pytest

import jitterloop.protocol.arbitration
from jitterloop.protocol.arbitration import arbitrate, arbitration_key
from jitterloop.protocol.frame import CanFrame
from jitterloop.protocol.stuffing import frame_bits


def wired_and_winner(frames):
    """Send the frames' bits together; a node reading 0 where it sent 1 backs off.

    Unstuffed bits suffice: stuff bits depend only on the bits before them,
    so contenders still in the race insert identical stuff bits.
    """
    contenders = list(range(len(frames)))
    streams = [frame_bits(frame) for frame in frames]
    position = 0
    while len(contenders) > 1:
        bus = min(streams[i][position] for i in contenders)
        contenders = [i for i in contenders if streams[i][position] == bus]
        position += 1
    return contenders[0]


def test_doctests():
    assert doctest.testmod(jitterloop.protocol.arbitration).failed == 0


def test_lower_id_wins():
    frames = [CanFrame(0x110, bytes(8)), CanFrame(0x108, bytes(8)), CanFrame(0x300, b"")]
    assert arbitrate(frames) == 1


def test_standard_beats_extended_with_same_base_id():
    base = 0x110
    standard = CanFrame(base, bytes(8))
    extended = CanFrame(base << 18, bytes(8), is_extended=True)
    assert arbitrate([extended, standard]) == 1
    assert arbitrate([standard, extended]) == 0
    assert wired_and_winner([extended, standard]) == 1


def test_extended_with_lower_base_id_beats_standard():
    standard = CanFrame(0x111, b"")
    extended = CanFrame((0x110 << 18) | 0x3FFFF, b"", is_extended=True)
    assert arbitrate([standard, extended]) == 1


def test_among_extended_the_lower_29_bit_id_wins():
    a = CanFrame(0x1234_5678, b"", is_extended=True)
    b = CanFrame(0x1234_5677, b"", is_extended=True)
    assert arbitrate([a, b]) == 1


def test_key_orders_like_the_wire_on_random_sets():
    rng = random.Random(1962)
    for _ in range(500):
        frames = []
        seen = set()
        count = rng.randrange(2, 6)
        while len(frames) < count:
            extended = rng.random() < 0.5
            base = rng.choice((0x110, 0x111, rng.getrandbits(11)))
            frame_id = (base << 18) | rng.getrandbits(18) if extended else base
            if (frame_id, extended) in seen:
                continue
            seen.add((frame_id, extended))
            frames.append(CanFrame(frame_id, bytes(rng.getrandbits(8) for _ in range(rng.randrange(9))), extended))
        assert arbitrate(frames) == wired_and_winner(frames)


def test_single_frame_wins():
    assert arbitrate([CanFrame(0x7FF, b"")]) == 0


def test_empty_is_an_error():
    with pytest.raises(ValueError, match="at least one frame"):
        arbitrate([])


def test_duplicate_id_is_an_error_naming_the_id():
    frames = [CanFrame(0x080, b""), CanFrame(0x110, b"\x01"), CanFrame(0x110, b"\x02")]
    with pytest.raises(ValueError, match=r"standard id 0x110 at indices 1 and 2"):
        arbitrate(frames)


def test_same_number_in_different_formats_is_not_a_duplicate():
    frames = [CanFrame(0x110, b""), CanFrame(0x110, b"", is_extended=True)]
    # Extended id 0x110 has base id 0, so it wins.
    assert arbitrate(frames) == 1


def test_key_values():
    assert arbitration_key(CanFrame(0x001, b"")) == 1 << 20
    assert arbitration_key(CanFrame(0x1FFF_FFFF, b"", is_extended=True)) == (1 << 31) - 1
