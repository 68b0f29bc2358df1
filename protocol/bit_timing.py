"""Bit timing: how long frames and error frames occupy the bus.

A :class:`BitTiming` is the nominal bit rate of a classic CAN bus. Frame
length counts the stuff bits actually inserted into the frame's own bits
(:mod:`jitterloop.protocol.stuffing`), rather than the worst case or none at all (as
TrueTime's CAN model does), and adds the fixed-form tail: CRC delimiter,
ACK slot and delimiter, end of frame and the interframe space.

Not modelled: bit-level synchronisation (segments, sample point, SJW),
propagation delay, overload frames and the error-passive suspend
transmission period (see :data:`SUSPEND_TRANSMISSION_BITS`).
"""

from __future__ import annotations

from dataclasses import dataclass

from jitterloop.protocol.frame import CanFrame
from jitterloop.protocol.stuffing import frame_stuff_bits, unstuffed_length

__all__ = [
    "BitTiming",
    "InvalidBitrateError",
    "VALID_BITRATES",
    "CRC_DELIMITER_BITS",
    "ACK_BITS",
    "EOF_BITS",
    "INTERFRAME_BITS",
    "TAIL_BITS",
    "ERROR_FLAG_BITS",
    "ERROR_ECHO_MAX_BITS",
    "ERROR_DELIMITER_BITS",
    "ERROR_FRAME_BITS",
    "SUSPEND_TRANSMISSION_BITS",
    "frame_bit_length",
    "frame_duration",
    "worst_case_bits",
    "error_frame_bits",
    "error_recovery_duration",
]

#: Bit rates a :class:`BitTiming` accepts, in bit/s (the CiA 301 rates the
#: jitterloop scenarios use).
VALID_BITRATES = (125_000, 250_000, 500_000, 1_000_000)

#: CRC delimiter, one recessive bit.
CRC_DELIMITER_BITS = 1
#: ACK slot and ACK delimiter.
ACK_BITS = 2
#: End of frame, seven recessive bits.
EOF_BITS = 7
#: Interframe space (intermission), three recessive bits.
INTERFRAME_BITS = 3
#: Unstuffed bits after the CRC sequence, up to the next possible SOF.
TAIL_BITS = CRC_DELIMITER_BITS + ACK_BITS + EOF_BITS + INTERFRAME_BITS

#: Error flag: six dominant (error active) bits.
ERROR_FLAG_BITS = 6
#: Most bits the other nodes' error flags can extend the flag by.
ERROR_ECHO_MAX_BITS = 6
#: Error delimiter, eight recessive bits.
ERROR_DELIMITER_BITS = 8
#: Worst-case bus time of an error frame plus the interframe space that
#: follows it: 6 + 6 + 8 + 3 = 23 bits.
ERROR_FRAME_BITS = ERROR_FLAG_BITS + ERROR_ECHO_MAX_BITS + ERROR_DELIMITER_BITS + INTERFRAME_BITS
#: Extra wait of an error-passive transmitter before it may retransmit
#: (not included in :data:`ERROR_FRAME_BITS`; 23 + 8 = 31 bits is the
#: per-error overhead some CAN response-time analyses use).
SUSPEND_TRANSMISSION_BITS = 8


class InvalidBitrateError(ValueError):
    """A bit rate that is not one of :data:`VALID_BITRATES`."""


@dataclass(frozen=True, slots=True)
class BitTiming:
    """Nominal bit timing of a classic CAN bus.

    Parameters
    ----------
    bitrate : int
        Bits per second, one of :data:`VALID_BITRATES`.

    Raises
    ------
    InvalidBitrateError
        If ``bitrate`` is not a valid rate; the message lists the valid ones.

    Examples
    --------
    >>> timing = BitTiming.from_bitrate(500_000)
    >>> timing.bit_time
    2e-06
    """

    bitrate: int

    def __post_init__(self) -> None:
        if isinstance(self.bitrate, bool) or self.bitrate not in VALID_BITRATES:
            valid = ", ".join(str(rate) for rate in VALID_BITRATES)
            raise InvalidBitrateError(
                f"bitrate: expected one of {valid} bit/s, got {self.bitrate!r}"
            )

    @classmethod
    def from_bitrate(cls, bitrate: int) -> BitTiming:
        """Timing for a nominal bit rate.

        Parameters
        ----------
        bitrate : int
            Bits per second, one of :data:`VALID_BITRATES`.

        Returns
        -------
        BitTiming
            The timing.

        Examples
        --------
        >>> BitTiming.from_bitrate(125_000).bitrate
        125000
        """
        return cls(bitrate)

    @property
    def bit_time(self) -> float:
        """Duration of one bit in seconds, ``1 / bitrate``."""
        return 1.0 / self.bitrate

    def duration(self, bits: int) -> float:
        """Bus time of ``bits`` bits in seconds.

        Examples
        --------
        >>> BitTiming(1_000_000).duration(111)
        0.000111
        """
        return bits / self.bitrate


def frame_bit_length(frame: CanFrame) -> int:
    """Bits a data frame occupies on the bus, stuff bits included.

    Stuffed SOF..CRC bits, plus CRC delimiter (1), ACK slot and delimiter
    (2), end of frame (7) and interframe space (3): the time from this
    frame's SOF to the earliest next SOF.

    Parameters
    ----------
    frame : CanFrame
        The data frame.

    Returns
    -------
    int
        The length in bits, between ``unstuffed_length + 13`` and
        :func:`worst_case_bits`.

    Examples
    --------
    >>> frame_bit_length(CanFrame(0x000, bytes(8)))  # 98 + 16 stuff + 13
    127
    """
    return unstuffed_length(frame.dlc, frame.is_extended) + frame_stuff_bits(frame) + TAIL_BITS


def frame_duration(frame: CanFrame, timing: BitTiming) -> float:
    """Bus time of a data frame in seconds, interframe space included.

    Parameters
    ----------
    frame : CanFrame
        The data frame.
    timing : BitTiming
        The bus bit timing.

    Returns
    -------
    float
        ``frame_bit_length(frame) / timing.bitrate``.

    Examples
    --------
    >>> frame_duration(CanFrame(0x000, bytes(8)), BitTiming(500_000))
    0.000254
    """
    return timing.duration(frame_bit_length(frame))


def worst_case_bits(dlc: int, extended: bool = False) -> int:
    """Upper bound on a data frame's bus length, interframe space included.

    ``55 + 10 s`` bits for 11-bit ids and ``80 + 10 s`` for 29-bit ids,
    ``s`` the number of data bytes: ``g + 8 s + 13 + floor((g + 8 s - 1) / 4)``
    with ``g = 34`` or ``54`` stuffable bits outside the data field.

    Parameters
    ----------
    dlc : int
        Number of data bytes, 0..8.
    extended : bool, default False
        True for a 29-bit identifier.

    Returns
    -------
    int
        The worst-case length in bits.

    References
    ----------
    R. I. Davis, A. Burns, R. J. Bril, J. J. Lukkien, "Controller Area
    Network (CAN) schedulability analysis: refuted, revisited and revised",
    Real-Time Systems 35(3), 2007 (frame transmission time ``C_m``).

    Examples
    --------
    >>> worst_case_bits(8), worst_case_bits(8, extended=True)
    (135, 160)
    """
    stuffable = unstuffed_length(dlc, extended)
    return stuffable + TAIL_BITS + (stuffable - 1) // 4


def error_frame_bits(echo_bits: int = ERROR_ECHO_MAX_BITS) -> int:
    """Bus time of an error frame and the interframe space after it, in bits.

    Error flag (6) + echo of the other nodes' flags (0..6) + error
    delimiter (8) + interframe space (3). The default takes the worst-case
    echo of 6, giving :data:`ERROR_FRAME_BITS` = 23: the bus model then never
    underestimates the cost of an error. Error-active nodes only; an
    error-passive transmitter also waits :data:`SUSPEND_TRANSMISSION_BITS`.

    Parameters
    ----------
    echo_bits : int, default 6
        Bits the superposed error flags of other nodes add, 0..6.

    Returns
    -------
    int
        The error frame length in bits, 17..23.

    Raises
    ------
    ValueError
        If ``echo_bits`` is outside 0..6.

    Examples
    --------
    >>> error_frame_bits(), error_frame_bits(echo_bits=0)
    (23, 17)
    """
    if isinstance(echo_bits, bool) or not isinstance(echo_bits, int) or not (
        0 <= echo_bits <= ERROR_ECHO_MAX_BITS
    ):
        raise ValueError(
            f"echo_bits: expected an int in 0..{ERROR_ECHO_MAX_BITS}, got {echo_bits!r}"
        )
    return ERROR_FLAG_BITS + echo_bits + ERROR_DELIMITER_BITS + INTERFRAME_BITS


def error_recovery_duration(
    timing: BitTiming, bits_before_error: int = 0, echo_bits: int = ERROR_ECHO_MAX_BITS
) -> float:
    """Bus time lost to a corrupted frame, in seconds, before the retransmission.

    The bits of the frame sent up to and including the one where the error
    was detected (the error flag starts at the next bit), plus
    :func:`error_frame_bits`. The retransmission itself is a new frame that
    arbitrates again; the bus model schedules it.

    Parameters
    ----------
    timing : BitTiming
        The bus bit timing.
    bits_before_error : int, default 0
        Bits of the failed frame already on the bus when the error flag
        starts, 0 up to its stuffed length before the ACK delimiter.
    echo_bits : int, default 6
        See :func:`error_frame_bits`.

    Returns
    -------
    float
        ``(bits_before_error + error_frame_bits(echo_bits)) / bitrate``.

    Raises
    ------
    ValueError
        If ``bits_before_error`` is negative or ``echo_bits`` is invalid.

    Examples
    --------
    >>> error_recovery_duration(BitTiming(1_000_000), bits_before_error=77)
    0.0001
    """
    if isinstance(bits_before_error, bool) or not isinstance(bits_before_error, int) or (
        bits_before_error < 0
    ):
        raise ValueError(
            f"bits_before_error: expected an int >= 0, got {bits_before_error!r}"
        )
    return timing.duration(bits_before_error + error_frame_bits(echo_bits))
