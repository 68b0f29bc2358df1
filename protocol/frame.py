"""Classic CAN data frame as an immutable value.

A :class:`CanFrame` is what nodes hand to the bus and what the bus delivers:
an arbitration id, up to eight data bytes and the id format. It validates on
construction, so every frame that exists is one a CAN controller could send.

Remote frames (RTR) and CAN FD are not modelled: the control loop only uses
classic data frames.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "CanFrame",
    "FrameError",
    "MAX_STANDARD_ID",
    "MAX_EXTENDED_ID",
    "MAX_DATA_LENGTH",
]

#: Largest 11-bit (standard) identifier.
MAX_STANDARD_ID = 0x7FF
#: Largest 29-bit (extended) identifier.
MAX_EXTENDED_ID = 0x1FFF_FFFF
#: Largest payload of a classic CAN data frame, in bytes.
MAX_DATA_LENGTH = 8


class FrameError(ValueError):
    """A frame field is outside what classic CAN allows.

    The message names the field, what was expected and what arrived.
    """


@dataclass(frozen=True, slots=True)
class CanFrame:
    """A classic CAN data frame.

    Parameters
    ----------
    arbitration_id : int
        Identifier, 0..0x7FF for a standard frame, 0..0x1FFFFFFF for an
        extended one. A lower id has higher priority on the bus.
    data : bytes
        Payload, 0 to 8 bytes. ``bytearray`` and ``memoryview`` are copied
        into ``bytes``.
    is_extended : bool, default False
        True for a 29-bit identifier (CAN 2.0B extended format).

    Raises
    ------
    FrameError
        If the id is out of range for its format, the payload is longer than
        8 bytes, or a field has the wrong type.

    Examples
    --------
    >>> frame = CanFrame(0x110, bytes(8))
    >>> frame.dlc
    8
    >>> CanFrame(0x800, b"")
    Traceback (most recent call last):
    ...
    jitterloop.protocol.frame.FrameError: arbitration_id: expected a standard (11-bit) id in 0x000..0x7FF, got 0x800
    """

    arbitration_id: int
    data: bytes
    is_extended: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.is_extended, bool):
            raise FrameError(
                f"is_extended: expected a bool, got {type(self.is_extended).__name__}"
            )
        if isinstance(self.arbitration_id, bool) or not isinstance(self.arbitration_id, int):
            raise FrameError(
                f"arbitration_id: expected an int, got {type(self.arbitration_id).__name__}"
            )
        if self.is_extended:
            if not 0 <= self.arbitration_id <= MAX_EXTENDED_ID:
                raise FrameError(
                    "arbitration_id: expected an extended (29-bit) id in "
                    f"0x00000000..0x{MAX_EXTENDED_ID:08X}, got {_hex(self.arbitration_id)}"
                )
        elif not 0 <= self.arbitration_id <= MAX_STANDARD_ID:
            raise FrameError(
                "arbitration_id: expected a standard (11-bit) id in "
                f"0x000..0x{MAX_STANDARD_ID:03X}, got {_hex(self.arbitration_id)}"
            )
        data = self.data
        if isinstance(data, (bytearray, memoryview)):
            data = bytes(data)
            object.__setattr__(self, "data", data)
        elif not isinstance(data, bytes):
            raise FrameError(f"data: expected bytes, got {type(data).__name__}")
        if len(data) > MAX_DATA_LENGTH:
            raise FrameError(
                f"data: expected 0..{MAX_DATA_LENGTH} bytes, got {len(data)} bytes"
            )

    @property
    def dlc(self) -> int:
        """Data length code: the number of data bytes (0..8).

        Examples
        --------
        >>> CanFrame(0x080, b"\\x01\\x02").dlc
        2
        """
        return len(self.data)


def _hex(value: int) -> str:
    return f"-0x{-value:X}" if value < 0 else f"0x{value:X}"
