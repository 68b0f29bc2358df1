"""jitterloop's wire: CAN frames, their bus timing, and the loop messages.

Pure and I/O-free (apart from reading its own DBC file); importable without
Zenoh. Modules, from the wire up:

- :mod:`jitterloop.protocol.frame`: :class:`CanFrame`, the classic CAN data frame.
- :mod:`jitterloop.protocol.crc`: CAN CRC-15.
- :mod:`jitterloop.protocol.stuffing`: frame bit sequences and bit stuffing.
- :mod:`jitterloop.protocol.bit_timing`: bit rates, frame and error-frame bus time.
- :mod:`jitterloop.protocol.arbitration`: who wins the bus.
- :mod:`jitterloop.protocol.codec`: the loop messages of ``jitterloop.dbc``.
- :mod:`jitterloop.protocol.keys`: Zenoh key expressions (:class:`LoopKeys`).
- :mod:`jitterloop.protocol.recording`: names the recording writer and readers share.
"""

from jitterloop.protocol.frame import MAX_DATA_LENGTH, MAX_EXTENDED_ID, MAX_STANDARD_ID, CanFrame, FrameError
from jitterloop.protocol.crc import CRC15_BITS, CRC15_POLYNOMIAL, crc15, crc15_int
from jitterloop.protocol.stuffing import (
    STUFF_RUN,
    count_stuff_bits,
    frame_bits,
    frame_stuff_bits,
    stuffed_bits,
    unstuffed_length,
)
from jitterloop.protocol.bit_timing import (
    ACK_BITS,
    CRC_DELIMITER_BITS,
    EOF_BITS,
    ERROR_DELIMITER_BITS,
    ERROR_ECHO_MAX_BITS,
    ERROR_FLAG_BITS,
    ERROR_FRAME_BITS,
    INTERFRAME_BITS,
    SUSPEND_TRANSMISSION_BITS,
    TAIL_BITS,
    VALID_BITRATES,
    BitTiming,
    InvalidBitrateError,
    error_frame_bits,
    error_recovery_duration,
    frame_bit_length,
    frame_duration,
    worst_case_bits,
)
from jitterloop.protocol.arbitration import arbitrate, arbitration_key
from jitterloop.protocol.codec import (
    ACTUATION_IDS,
    BACKGROUND_IDS,
    COUNTER_MODULO,
    DBC_RESOURCE,
    MAC_SIGNAL,
    LOOPS,
    SAMPLE_IDS,
    SIGNAL_MAX,
    SIGNAL_MIN,
    SIGNAL_SCALE,
    Actuation,
    BackgroundMessage,
    BadFrameError,
    Codec,
    FrameLengthError,
    NonFiniteError,
    Sample,
    SignalRangeError,
    SignalSetError,
    UnknownIdError,
    load_database,
    quantize,
)
from jitterloop.protocol.keys import DEFAULT_PREFIX, KeyExprError, LoopKeys, validate_chunk, validate_prefix
from jitterloop.protocol.recording import (
    LOG_LEVELS,
    LOG_SCHEMA_NAME,
    LOG_TOPIC,
    METADATA_NAME,
    METADATA_TYPES_NAME,
    PARAMETER_COLOURS,
    SERIES,
    RECORDING_FORMAT,
    RECORDING_FORMATS,
    decode_metadata,
    encode_metadata,
    topic_for,
)

__all__ = [
    # frame
    "CanFrame",
    "FrameError",
    "MAX_STANDARD_ID",
    "MAX_EXTENDED_ID",
    "MAX_DATA_LENGTH",
    # crc
    "crc15",
    "crc15_int",
    "CRC15_POLYNOMIAL",
    "CRC15_BITS",
    # stuffing
    "frame_bits",
    "unstuffed_length",
    "count_stuff_bits",
    "stuffed_bits",
    "frame_stuff_bits",
    "STUFF_RUN",
    # bit timing
    "BitTiming",
    "InvalidBitrateError",
    "VALID_BITRATES",
    "frame_bit_length",
    "frame_duration",
    "worst_case_bits",
    "error_frame_bits",
    "error_recovery_duration",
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
    # arbitration
    "arbitration_key",
    "arbitrate",
    # codec
    "Codec",
    "Sample",
    "Actuation",
    "BackgroundMessage",
    "quantize",
    "load_database",
    "BadFrameError",
    "FrameLengthError",
    "UnknownIdError",
    "SignalRangeError",
    "NonFiniteError",
    "SignalSetError",
    "LOOPS",
    "SAMPLE_IDS",
    "ACTUATION_IDS",
    "BACKGROUND_IDS",
    "SIGNAL_SCALE",
    "SIGNAL_MIN",
    "SIGNAL_MAX",
    "COUNTER_MODULO",
    "DBC_RESOURCE",
    "MAC_SIGNAL",
    # keys
    "LoopKeys",
    "KeyExprError",
    "DEFAULT_PREFIX",
    "validate_prefix",
    "validate_chunk",
    # recording
    "METADATA_NAME",
    "METADATA_TYPES_NAME",
    "RECORDING_FORMAT",
    "RECORDING_FORMATS",
    "LOG_TOPIC",
    "LOG_SCHEMA_NAME",
    "LOG_LEVELS",
    "encode_metadata",
    "decode_metadata",
    "topic_for",
    "SERIES",
    "PARAMETER_COLOURS",
]
