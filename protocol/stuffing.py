"""Frame bit sequences and bit stuffing.

CAN is NRZ-coded: to keep receivers synchronised, a transmitter inserts a
bit of opposite value after five consecutive bits of the same value, from
the start of frame to the end of the CRC sequence (ISO 11898-1, frame
coding; Bosch CAN 2.0, "bit stream coding"). The inserted stuff bit counts as the
first bit of the run that follows, so ``00000 1 1111 0`` stuffs twice.
The stuff condition is also checked on the last CRC bit: five equal bits
ending the CRC sequence get a stuff bit before the CRC delimiter.

Here 0 is dominant and 1 recessive, as on the wire.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

from jitterloop.protocol.crc import CRC15_BITS, crc15_int
from jitterloop.protocol.frame import CanFrame

__all__ = [
    "STUFF_RUN",
    "frame_bits",
    "unstuffed_length",
    "count_stuff_bits",
    "stuffed_bits",
    "frame_stuff_bits",
]

#: Number of equal consecutive bits after which a stuff bit is inserted.
STUFF_RUN = 5

# Header bits (SOF through DLC) per format, before the data field.
_STANDARD_HEADER_BITS = 1 + 11 + 1 + 1 + 1 + 4
_EXTENDED_HEADER_BITS = 1 + 11 + 1 + 1 + 18 + 1 + 1 + 1 + 4


def _header(frame: CanFrame) -> tuple[int, int]:
    """Header (SOF..DLC) as an integer, most significant bit first, and its width."""
    if frame.is_extended:
        base = frame.arbitration_id >> 18
        ext = frame.arbitration_id & 0x3FFFF
        # SOF=0, base id, SRR=1, IDE=1, ext id, RTR=0, r1=0, r0=0, DLC
        value = (base << 27) | (1 << 26) | (1 << 25) | (ext << 7) | frame.dlc
        return value, _EXTENDED_HEADER_BITS
    # SOF=0, id, RTR=0, IDE=0, r0=0, DLC
    value = (frame.arbitration_id << 7) | frame.dlc
    return value, _STANDARD_HEADER_BITS


def _frame_bit_string(frame: CanFrame) -> str:
    """Unstuffed bits SOF..CRC as a string of '0' and '1'."""
    header, width = _header(frame)
    n_data = 8 * frame.dlc
    value = (header << n_data) | int.from_bytes(frame.data, "big")
    width += n_data
    crc = crc15_int(value, width)
    return format((value << CRC15_BITS) | crc, f"0{width + CRC15_BITS}b")


def frame_bits(frame: CanFrame) -> tuple[int, ...]:
    """Unstuffed bits of a data frame from SOF to the last CRC bit.

    Standard frame: SOF, 11-bit id, RTR, IDE, r0, DLC (4), data, CRC (15);
    34 + 8 s bits for s data bytes. Extended frame: SOF, 11-bit base id,
    SRR, IDE, 18-bit id extension, RTR, r1, r0, DLC, data, CRC; 54 + 8 s
    bits. SOF, RTR, IDE (standard), r0 and r1 are dominant (0), SRR and IDE
    (extended) recessive (1). Data bytes go most significant bit first.

    Parameters
    ----------
    frame : CanFrame
        The data frame.

    Returns
    -------
    tuple of int
        The bits, 0 dominant, in transmission order; the last 15 are the
        CRC-15 of the ones before.

    References
    ----------
    Bosch, CAN Specification 2.0 (1991), part B, "Data Frame" (standard and
    extended formats).

    Examples
    --------
    >>> bits = frame_bits(CanFrame(0x7FF, b""))
    >>> len(bits)
    34
    >>> bits[:16]
    (0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0)
    """
    return tuple(map(int, _frame_bit_string(frame)))


def unstuffed_length(dlc: int, extended: bool = False) -> int:
    """Number of bits from SOF to the end of the CRC, before stuffing.

    Parameters
    ----------
    dlc : int
        Number of data bytes, 0..8.
    extended : bool, default False
        True for a 29-bit identifier.

    Returns
    -------
    int
        34 + 8 dlc for standard frames, 54 + 8 dlc for extended ones.

    Examples
    --------
    >>> unstuffed_length(8), unstuffed_length(8, extended=True)
    (98, 118)
    """
    if isinstance(dlc, bool) or not isinstance(dlc, int) or not 0 <= dlc <= 8:
        raise ValueError(f"dlc: expected an int in 0..8, got {dlc!r}")
    header = _EXTENDED_HEADER_BITS if extended else _STANDARD_HEADER_BITS
    return header + 8 * dlc + CRC15_BITS


def count_stuff_bits(bits: Iterable[int]) -> int:
    """Number of stuff bits a transmitter inserts into a bit sequence.

    A stuff bit follows every fifth equal consecutive bit; the stuff bit
    then starts the next run (it counts towards it).

    Parameters
    ----------
    bits : iterable of int
        Unstuffed bits, each 0 or 1, e.g. from :func:`frame_bits`.

    Returns
    -------
    int
        The number of stuff bits inserted.

    Examples
    --------
    >>> count_stuff_bits([0, 0, 0, 0, 0])
    1
    >>> count_stuff_bits([0, 0, 0, 0, 0, 1, 1, 1, 1])
    2
    >>> count_stuff_bits([0, 1] * 10)
    0
    """
    count = 0
    last = -1
    run = 0
    for bit in bits:
        if bit == last:
            run += 1
        else:
            last = bit
            run = 1
        if run == STUFF_RUN:
            count += 1
            last = 1 - last
            run = 1
    return count


def stuffed_bits(bits: Iterable[int]) -> tuple[int, ...]:
    """The bit sequence with its stuff bits inserted, as transmitted.

    Parameters
    ----------
    bits : iterable of int
        Unstuffed bits, each 0 or 1.

    Returns
    -------
    tuple of int
        The stuffed sequence; its length is the input length plus
        :func:`count_stuff_bits` of the input.

    Examples
    --------
    >>> stuffed_bits([0, 0, 0, 0, 0, 1, 1, 1, 1])
    (0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 0)
    """
    out: list[int] = []
    last = -1
    run = 0
    for bit in bits:
        out.append(bit)
        if bit == last:
            run += 1
        else:
            last = bit
            run = 1
        if run == STUFF_RUN:
            last = 1 - last
            out.append(last)
            run = 1
    return tuple(out)


# Maximal runs of four or more equal bits: shorter runs never stuff, even
# when they start with a stuff bit of their own value.
_LONG_RUN = re.compile(r"0{4,}|1{4,}")


def _count_stuff_string(bits: str) -> int:
    """:func:`count_stuff_bits` on a '0'/'1' string, run by run.

    A maximal run of ``n`` equal bits, preceded by a stuff bit of the same
    value when the previous run ended in one (``c = 1``), holds
    ``(n + c) // 5`` stuff bits and ends in one when ``(n + c) % 5 == 0``.
    """
    count = 0
    carry_at = -1
    for match in _LONG_RUN.finditer(bits):
        start, end = match.span()
        length = end - start + (start == carry_at)
        if length >= STUFF_RUN:
            runs, rest = divmod(length, STUFF_RUN)
            count += runs
            carry_at = end if rest == 0 else -1
    return count


def frame_stuff_bits(frame: CanFrame) -> int:
    """Number of stuff bits in a frame's SOF..CRC section.

    Equal to ``count_stuff_bits(frame_bits(frame))``, computed on runs of
    the bit string rather than bit by bit (about ten times faster), for the
    bus model that prices every frame.

    Parameters
    ----------
    frame : CanFrame
        The data frame.

    Returns
    -------
    int
        The number of stuff bits.

    Examples
    --------
    >>> frame_stuff_bits(CanFrame(0x000, bytes(8)))
    16
    """
    return _count_stuff_string(_frame_bit_string(frame))
