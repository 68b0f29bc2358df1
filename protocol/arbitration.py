"""Bitwise arbitration between frames that start transmitting together.

CAN arbitrates on the wire: every node sends its arbitration field bit by
bit, a dominant 0 overwrites a recessive 1, and a node that reads back a 0
where it sent a 1 stops. The lowest arbitration field, read as a binary
number, wins. For a standard frame the field is the 11-bit id and RTR; for
an extended one the 11-bit base id, SRR (1), IDE (1), the 18-bit extension
and RTR. A standard data frame therefore beats an extended frame with the
same base id: its RTR (0) meets the extended frame's SRR (1), and IDE
decides against a standard remote frame too.

Only data frames are modelled (RTR is always 0).
"""

from __future__ import annotations

from collections.abc import Sequence

from jitterloop.protocol.frame import CanFrame

__all__ = ["arbitration_key", "arbitrate"]

# Key layout, most significant bit first: base id (11), RTR/SRR (1),
# IDE (1), id extension (18). A standard frame ends after IDE; the zeros
# below it never decide, since two frames of the same format never tie.
_EXTENDED_FLAGS = 0b11 << 18


def arbitration_key(frame: CanFrame) -> int:
    """The frame's arbitration bits as an integer: lower wins the bus.

    Parameters
    ----------
    frame : CanFrame
        The frame.

    Returns
    -------
    int
        A 31-bit key: ``base_id << 20 | (SRR, IDE) << 18 | id_extension``,
        with ``SRR = IDE = 0`` and no extension for standard frames.

    Examples
    --------
    >>> arbitration_key(CanFrame(0x108, b"")) < arbitration_key(CanFrame(0x110, b""))
    True
    >>> standard = CanFrame(0x123, b"")
    >>> extended = CanFrame(0x123 << 18, b"", is_extended=True)  # same base id
    >>> arbitration_key(standard) < arbitration_key(extended)
    True
    """
    if frame.is_extended:
        base = frame.arbitration_id >> 18
        return (base << 20) | _EXTENDED_FLAGS | (frame.arbitration_id & 0x3FFFF)
    return frame.arbitration_id << 20


def arbitrate(frames: Sequence[CanFrame]) -> int:
    """Index of the frame that wins arbitration among simultaneous starters.

    Parameters
    ----------
    frames : sequence of CanFrame
        The frames whose SOF falls in the same bit, one per node.

    Returns
    -------
    int
        Index in ``frames`` of the winner (lowest :func:`arbitration_key`).

    Raises
    ------
    ValueError
        If ``frames`` is empty, or two frames carry the same id and format:
        on a real bus both would win arbitration and collide in the data
        field, so two nodes must never send the same id.

    Examples
    --------
    >>> arbitrate([CanFrame(0x300, b""), CanFrame(0x080, b""), CanFrame(0x110, b"")])
    1
    """
    if not frames:
        raise ValueError("frames: expected at least one frame, got none")
    keys = [arbitration_key(frame) for frame in frames]
    seen: dict[int, int] = {}
    for index, key in enumerate(keys):
        if key in seen:
            frame = frames[index]
            kind = "extended" if frame.is_extended else "standard"
            raise ValueError(
                f"frames: expected distinct ids, got {kind} id 0x{frame.arbitration_id:X} "
                f"at indices {seen[key]} and {index}"
            )
        seen[key] = index
    return min(range(len(keys)), key=keys.__getitem__)
