"""Tests for jitterloop.protocol.frame."""

import dataclasses
import doctest

import pytest

import jitterloop.protocol.frame
from jitterloop.protocol.frame import CanFrame, FrameError


def test_doctests():
    assert doctest.testmod(jitterloop.protocol.frame).failed == 0


@pytest.mark.parametrize("frame_id", [0, 0x123, 0x7FF])
def test_standard_ids_in_range_are_accepted(frame_id):
    assert CanFrame(frame_id, b"").arbitration_id == frame_id


@pytest.mark.parametrize("frame_id", [0, 0x800, 0x1FFF_FFFF])
def test_extended_ids_in_range_are_accepted(frame_id):
    assert CanFrame(frame_id, b"", is_extended=True).arbitration_id == frame_id


@pytest.mark.parametrize(
    ("frame_id", "extended", "fragment"),
    [
        (0x800, False, "0x000..0x7FF, got 0x800"),
        (-1, False, "got -0x1"),
        (0x2000_0000, True, "0x00000000..0x1FFFFFFF, got 0x20000000"),
    ],
)
def test_out_of_range_id_says_expected_and_got(frame_id, extended, fragment):
    with pytest.raises(FrameError, match="arbitration_id") as info:
        CanFrame(frame_id, b"", is_extended=extended)
    assert fragment in str(info.value)
    assert isinstance(info.value, ValueError)


def test_payload_longer_than_8_bytes_is_rejected():
    with pytest.raises(FrameError, match="expected 0..8 bytes, got 9 bytes"):
        CanFrame(0x100, bytes(9))


@pytest.mark.parametrize("bad", ["abc", [1, 2], 5])
def test_data_must_be_bytes_like(bad):
    with pytest.raises(FrameError, match="data: expected bytes"):
        CanFrame(0x100, bad)


@pytest.mark.parametrize("bad", [True, 1.0, "0x100"])
def test_id_must_be_int(bad):
    with pytest.raises(FrameError, match="arbitration_id: expected an int"):
        CanFrame(bad, b"")


def test_is_extended_must_be_bool():
    with pytest.raises(FrameError, match="is_extended"):
        CanFrame(0x100, b"", is_extended=1)


def test_bytearray_is_copied_to_bytes():
    buffer = bytearray(b"\x01\x02")
    frame = CanFrame(0x100, buffer)
    buffer[0] = 0xFF
    assert frame.data == b"\x01\x02"
    assert type(frame.data) is bytes


@pytest.mark.parametrize("length", range(9))
def test_dlc_is_data_length(length):
    assert CanFrame(0x100, bytes(length)).dlc == length


def test_frame_is_frozen_slotted_and_hashable():
    frame = CanFrame(0x100, b"\x01")
    with pytest.raises(dataclasses.FrozenInstanceError):
        frame.arbitration_id = 0x200
    assert not hasattr(frame, "__dict__")
    assert frame == CanFrame(0x100, b"\x01")
    assert frame != CanFrame(0x100, b"\x01", is_extended=True)
    assert len({frame, CanFrame(0x100, b"\x01")}) == 1
