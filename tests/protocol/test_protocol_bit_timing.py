"""Tests for jitterloop.protocol.bit_timing."""

import dataclasses
import doctest
import random

import pytest

import jitterloop.protocol.bit_timing
from jitterloop.protocol.bit_timing import (
    ERROR_FRAME_BITS,
    VALID_BITRATES,
    BitTiming,
    InvalidBitrateError,
    error_frame_bits,
    error_recovery_duration,
    frame_bit_length,
    frame_duration,
    worst_case_bits,
)
from jitterloop.protocol.crc import crc15
from jitterloop.protocol.frame import CanFrame
from jitterloop.protocol.stuffing import frame_bits, unstuffed_length


def test_doctests():
    assert doctest.testmod(jitterloop.protocol.bit_timing).failed == 0


@pytest.mark.parametrize("bitrate", [125_000, 250_000, 500_000, 1_000_000])
def test_valid_bitrates(bitrate):
    timing = BitTiming.from_bitrate(bitrate)
    assert timing.bitrate == bitrate
    assert timing.bit_time == pytest.approx(1 / bitrate, rel=0, abs=0)
    assert timing == BitTiming(bitrate)


@pytest.mark.parametrize("bitrate", [0, 100_000, 500_001, 2_000_000, 500_000.5, True, "500000"])
def test_invalid_bitrate_lists_the_valid_ones(bitrate):
    with pytest.raises(InvalidBitrateError) as info:
        BitTiming.from_bitrate(bitrate)
    assert isinstance(info.value, ValueError)
    message = str(info.value)
    for valid in VALID_BITRATES:
        assert str(valid) in message
    assert repr(bitrate) in message


def test_timing_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        BitTiming(500_000).bitrate = 1_000_000


def test_worst_case_is_davis_formula():
    for s in range(9):
        assert worst_case_bits(s) == 55 + 10 * s
        assert worst_case_bits(s, extended=True) == 80 + 10 * s


def test_all_zero_frame_length_and_duration():
    # 98 unstuffed + 16 stuff bits (counted by hand in the stuffing tests) + 13.
    frame = CanFrame(0x000, bytes(8))
    assert frame_bit_length(frame) == 127
    assert frame_duration(frame, BitTiming(500_000)) == 127 / 500_000
    assert frame_duration(frame, BitTiming(125_000)) == pytest.approx(1.016e-3, rel=1e-12)


def test_empty_frame_recessive_id_counted_by_hand():
    """Id 0x7FF, DLC 0: 34 + 3 stuff bits + 13 = 50 bits.

    SOF 0, then eleven 1s: a stuff 0 after the fifth and after the tenth;
    the eleventh 1 follows the second stuff 0. RTR, IDE, r0 and DLC 0000 are
    seven 0s: a stuff 1 after the fifth, two 0s left. CRC-15 = 0x272F =
    010011100101111: its leading 0 makes a run of three zeros, and no later
    run reaches five. Stuff bits: 3.
    """
    frame = CanFrame(0x7FF, b"")
    assert crc15(frame_bits(frame)[:19]) == 0x272F
    assert frame_bit_length(frame) == 50
    assert frame_duration(frame, BitTiming(1_000_000)) == 50e-6


def test_random_frames_lie_between_unstuffed_and_worst_case():
    rng = random.Random(2007)
    for _ in range(2000):
        extended = rng.random() < 0.3
        dlc = rng.randrange(9)
        if rng.random() < 0.5:
            data = bytes(rng.getrandbits(8) for _ in range(dlc))
        else:
            data = bytes(rng.choice((0x00, 0xFF, 0x78, 0x87, 0x3C)) for _ in range(dlc))
        frame = CanFrame(rng.getrandbits(29 if extended else 11), data, is_extended=extended)
        length = frame_bit_length(frame)
        assert unstuffed_length(dlc, extended) + 13 <= length <= worst_case_bits(dlc, extended)


def test_error_frame_bits():
    assert ERROR_FRAME_BITS == 23
    assert error_frame_bits() == 23
    assert [error_frame_bits(echo) for echo in range(7)] == list(range(17, 24))
    for bad in (-1, 7, 1.0, True):
        with pytest.raises(ValueError, match="echo_bits"):
            error_frame_bits(bad)


def test_error_recovery_duration():
    timing = BitTiming(250_000)
    assert error_recovery_duration(timing) == 23 / 250_000
    assert error_recovery_duration(timing, bits_before_error=40, echo_bits=0) == 57 / 250_000
    with pytest.raises(ValueError, match="bits_before_error"):
        error_recovery_duration(timing, bits_before_error=-1)
