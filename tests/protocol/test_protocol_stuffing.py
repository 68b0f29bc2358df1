"""Tests for jitterloop.protocol.stuffing: frame bits and stuff-bit counting."""

import doctest
import random

import pytest

import jitterloop.protocol.stuffing
from jitterloop.protocol.crc import crc15
from jitterloop.protocol.frame import CanFrame
from jitterloop.protocol.stuffing import (
    count_stuff_bits,
    frame_bits,
    frame_stuff_bits,
    stuffed_bits,
    unstuffed_length,
)


def destuff(stuffed):
    """Independent receiver: drop the bit after every five equal bits, checking it is opposite."""
    out = []
    run_value, run_length = None, 0
    skip = False
    for bit in stuffed:
        if skip:
            assert bit != run_value, "stuff bit must be the complement"
            run_value, run_length, skip = bit, 1, False
            continue
        out.append(bit)
        run_length = run_length + 1 if bit == run_value else 1
        run_value = bit
        if run_length == 5:
            skip = True
    assert not skip, "a run of five at the end must be followed by its stuff bit"
    return out


def longest_run(bits):
    best = run = 0
    last = None
    for bit in bits:
        run = run + 1 if bit == last else 1
        last = bit
        best = max(best, run)
    return best


def random_frame(rng):
    extended = rng.random() < 0.3
    frame_id = rng.getrandbits(29 if extended else 11)
    dlc = rng.randrange(9)
    style = rng.randrange(3)
    if style == 0:
        data = bytes(rng.getrandbits(8) for _ in range(dlc))
    else:  # long runs, to provoke stuffing
        data = bytes(rng.choice((0x00, 0xFF, 0x0F, 0xF0, 0x07, 0x83)) for _ in range(dlc))
    return CanFrame(frame_id, data, is_extended=extended)


def test_doctests():
    assert doctest.testmod(jitterloop.protocol.stuffing).failed == 0


def test_standard_frame_bit_layout():
    frame = CanFrame(0x5A3, b"\xc3\x01")
    bits = frame_bits(frame)
    assert len(bits) == 34 + 16
    text = "".join(map(str, bits))
    assert text[0] == "0"  # SOF
    assert text[1:12] == format(0x5A3, "011b")
    assert text[12:15] == "000"  # RTR, IDE, r0
    assert text[15:19] == "0010"  # DLC 2
    assert text[19:35] == "1100001100000001"
    assert int(text[35:], 2) == crc15(bits[:35])


def test_extended_frame_bit_layout():
    frame_id = (0x4D5 << 18) | 0x2ABCD
    bits = frame_bits(CanFrame(frame_id, b"\xff", is_extended=True))
    text = "".join(map(str, bits))
    assert len(bits) == 54 + 8
    assert text[0] == "0"
    assert text[1:12] == format(0x4D5, "011b")
    assert text[12:14] == "11"  # SRR, IDE recessive
    assert text[14:32] == format(0x2ABCD, "018b")
    assert text[32:35] == "000"  # RTR, r1, r0
    assert text[35:39] == "0001"
    assert text[39:47] == "11111111"
    assert int(text[47:], 2) == crc15(bits[:47])


def test_captured_frame_bits():
    # Same car frame as in the CRC test (github.com/dominic-meads/CAN_2.0):
    # published unstuffed SOF..data bitstream and CRC.
    bits = frame_bits(CanFrame(0x0C1, bytes.fromhex("4001087500000000")))
    published = (
        "0" + "000110000010" + "001000"
        + "0100000000000001000010000111010100000000000000000000000000000000"
        + "101101101000000"
    )
    assert "".join(map(str, bits)) == published


def test_all_zero_8_byte_frame_stuffing_counted_by_hand():
    """Id 0x000, DLC 8, data 00 x 8: 16 stuff bits.

    Unstuffed: SOF, 11 id bits, RTR, IDE, r0 are 15 zeros; DLC = 1000; 64
    data zeros; CRC-15 = 0x145B = 001010001011011 (98 bits).

    - 15 zeros: a stuff 1 after zeros 5, 10 and 15 (3 stuff bits; each
      stuff 1 starts a run of ones, the next zero starts a fresh run).
    - DLC's 1 joins the third stuff bit in a run of two ones: no stuff.
    - DLC 000, 64 data zeros and the CRC's leading 00 are 69 zeros: a stuff
      1 after every fifth, 69 // 5 = 13 stuff bits; four zeros remain.
    - The rest of the CRC, 1010001011011, has no run longer than 3.

    Total 3 + 13 = 16; on the bus 98 + 16 + 13 = 127 bits.
    """
    bits = frame_bits(CanFrame(0x000, bytes(8)))
    assert bits[-15:] == tuple(int(c) for c in format(0x145B, "015b"))
    assert crc15(bits[:-15]) == 0x145B
    assert count_stuff_bits(bits) == 16
    assert frame_stuff_bits(CanFrame(0x000, bytes(8))) == 16
    assert len(stuffed_bits(bits)) == 98 + 16


def test_alternating_frame_has_no_stuff_bits_before_the_crc():
    """Id 0x555, DLC 8, data 55 x 8: no stuff bits up to the end of data, one in the CRC.

    SOF + id = 0 10101010101 alternate. RTR, IDE, r0 = 000 (run of 3),
    DLC = 1000 whose 000 meets the data's first 0: a run of 4, one short of
    stuffing. The data 01010101 x 8 alternates and ends in 1.
    CRC = 0x1B04 = 00 11 0 11 00000 1 00: the run of five zeros takes one
    stuff bit, nothing else does. Total 1.
    """
    frame = CanFrame(0x555, b"\x55" * 8)
    bits = frame_bits(frame)
    header_and_data = 19 + 64
    assert count_stuff_bits(bits[:header_and_data]) == 0
    assert bits[19:header_and_data] == (0, 1) * 32
    assert crc15(bits[:header_and_data]) == 0x1B04
    assert count_stuff_bits(bits) == 1
    assert frame_stuff_bits(frame) == 1


@pytest.mark.parametrize(
    ("bits", "expected"),
    [
        ([], 0),
        ([1, 1, 1, 1], 0),
        ([1] * 5, 1),
        ([1] * 10, 2),
        ([1] * 9, 1),
        # The stuff bit counts in the next run: 00000 [1] 1111 [0] 0000 [1]
        ([0] * 5 + [1] * 4 + [0] * 4, 3),
        ([0] * 5 + [1] * 3, 1),
        ([0, 1] * 20, 0),
    ],
)
def test_count_stuff_bits_small_cases(bits, expected):
    assert count_stuff_bits(bits) == expected


def test_stuffed_bits_inserts_complements():
    assert stuffed_bits([0] * 5 + [1] * 4 + [0] * 4) == (
        0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 1,
    )


def test_random_frames_stuffing_is_consistent_and_decodable():
    rng = random.Random(11898)
    for _ in range(2000):
        frame = random_frame(rng)
        bits = frame_bits(frame)
        assert len(bits) == unstuffed_length(frame.dlc, frame.is_extended)
        stuffed = stuffed_bits(bits)
        count = count_stuff_bits(bits)
        assert len(stuffed) == len(bits) + count
        assert frame_stuff_bits(frame) == count
        assert longest_run(stuffed) <= 5
        assert destuff(stuffed) == list(bits)
        assert count <= (len(bits) - 1) // 4


def test_fast_count_matches_reference_on_run_heavy_sequences():
    rng = random.Random(5)
    for _ in range(3000):
        bits = []
        while len(bits) < 120:
            bits += [rng.randrange(2)] * rng.randrange(1, 13)
        text = "".join(map(str, bits))
        assert jitterloop.protocol.stuffing._count_stuff_string(text) == count_stuff_bits(bits)


def test_unstuffed_length_formula():
    for dlc in range(9):
        assert unstuffed_length(dlc) == 34 + 8 * dlc
        assert unstuffed_length(dlc, extended=True) == 54 + 8 * dlc
    with pytest.raises(ValueError, match="got 9"):
        unstuffed_length(9)
