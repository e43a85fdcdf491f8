"""DCCL-style bit-packed, authenticated frames for the acoustic modem link.

``encode(msg, key)`` makes a frame of a fixed size per message type (at most
``MAX_FRAME_BYTES``); ``decode(data, key)`` returns the message or raises ``FrameError``.
Senders and receivers use the key of a frame's window of sim time (``FrameKeys``).
The field specs a sender needs (``POSITION``, ``INTENSITY``, ...) clamp a value into
their range, so no sender restates the ranges.
"""

from protocol.acoustic.codec import MAX_FRAME_BYTES, SIZES, VERSION, decode, encode
from protocol.acoustic.fields import FrameError, Reason, quantisation_error
from protocol.acoustic.keys import WINDOW_S, FrameKeys, window_key
from protocol.acoustic.messages import (
    COST,
    FITNESS,
    INTENSITY,
    ITERATION,
    LOCKS,
    POSITION,
    SCHEMAS,
    SEQ,
    SOURCE,
    TARGET_NUMBER,
    TRIALS,
    Award,
    Bid,
    Locked,
    Message,
    Notice,
    Share,
    Stage,
    Status,
    StatusFlag,
    StatusShare,
    TargetRef,
)

__all__ = [
    "COST",
    "FITNESS",
    "INTENSITY",
    "ITERATION",
    "LOCKS",
    "MAX_FRAME_BYTES",
    "POSITION",
    "SCHEMAS",
    "SEQ",
    "SIZES",
    "SOURCE",
    "TARGET_NUMBER",
    "TRIALS",
    "VERSION",
    "WINDOW_S",
    "Award",
    "Bid",
    "FrameError",
    "FrameKeys",
    "Locked",
    "Message",
    "Notice",
    "Reason",
    "Share",
    "Stage",
    "Status",
    "StatusFlag",
    "StatusShare",
    "TargetRef",
    "decode",
    "encode",
    "quantisation_error",
    "window_key",
]
