"""Tests for jitterloop.protocol.crc, against an independent long division and published values."""

import doctest
import random

import pytest

import jitterloop.protocol.crc
from jitterloop.protocol.crc import crc15, crc15_int

# x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1, leading term included.
GENERATOR = 0b1100_0101_1001_1001


def naive_crc15(bits):
    """Remainder of message(x) * x^15 divided by the generator, by long division over GF(2)."""
    dividend = 0
    for bit in bits:
        dividend = (dividend << 1) | bit
    dividend <<= 15
    while dividend.bit_length() > 15:
        dividend ^= GENERATOR << (dividend.bit_length() - GENERATOR.bit_length())
    return dividend


def bits_of(value, width):
    return [(value >> k) & 1 for k in range(width - 1, -1, -1)]


def test_doctests():
    assert doctest.testmod(jitterloop.protocol.crc).failed == 0


def test_matches_long_division_on_random_sequences():
    rng = random.Random(20240601)
    for _ in range(2000):
        width = rng.randrange(0, 140)
        bits = [rng.randrange(2) for _ in range(width)]
        assert crc15(bits) == naive_crc15(bits)


def test_int_variant_matches_bitwise_variant():
    rng = random.Random(7)
    for _ in range(2000):
        width = rng.randrange(0, 140)
        value = rng.getrandbits(width) if width else 0
        assert crc15_int(value, width) == crc15(bits_of(value, width))


def test_catalogue_check_value():
    # CRC-15/CAN in the reveng CRC catalogue: check = 0x059E over ASCII "123456789".
    bits = bits_of(int.from_bytes(b"123456789", "big"), 72)
    assert crc15(bits) == 0x059E
    assert naive_crc15(bits) == 0x059E


def test_captured_frame_crc():
    # A frame captured from a car's OBD2 port, with the CRC read off the bus
    # (github.com/dominic-meads/CAN_2.0, README): id 0x0C1, DLC 8,
    # data 40 01 08 75 00 00 00 00, CRC 101101101000000.
    body = "0" + "00011000001" + "0" + "001000" + "0100000000000001000010000111010100000000000000000000000000000000"
    assert crc15([int(c) for c in body]) == 0b101101101000000


def test_single_one_gives_the_polynomial():
    assert crc15([1]) == 0x4599
    assert crc15([0] * 100) == 0


def test_remainder_of_message_plus_crc_is_zero():
    rng = random.Random(3)
    bits = [rng.randrange(2) for _ in range(83)]
    assert naive_crc15(bits + bits_of(crc15(bits), 15)) == 0


@pytest.mark.parametrize("bad", [[2], [0, -1], [True, 0.5]])
def test_rejects_non_bits(bad):
    with pytest.raises(ValueError, match="expected 0 or 1"):
        crc15(bad)


def test_int_variant_rejects_values_wider_than_width():
    with pytest.raises(ValueError, match="width 3"):
        crc15_int(0b1000, 3)
