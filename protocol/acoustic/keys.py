"""Frame keys bound to the mission and to a window of sim time.

A frame's tag is made with a key derived from the mission key, the mission's epoch and
the window of ``WINDOW_S`` sim seconds in which the frame was made:

    HMAC-SHA256(mission key, "asr-swarm frame key" | epoch (8 bytes) | window (8 bytes))

The epoch is a random number the sim draws when it starts and announces on every tick
(``Clock.epoch``). A receiver tries the key of its own window, then the one before it.
So a frame is accepted for at least one window after it was made and refused as
``auth`` after two. The brain drops duplicates for two windows (``DEDUP_S``), so a
replay is refused at any age. A frame made for another mission, even one that used the
same key, is refused too. Before, a NOTICE replayed at 71 s drew a new BID, and a LOCKED
frame from another mission kept a robot cruising past its target. No bit of the frame
layout changes: the window and the epoch are never sent.
"""

from __future__ import annotations

import hmac
import math
from dataclasses import dataclass, field

from protocol.acoustic.codec import decode, encode
from protocol.acoustic.fields import FrameError, Reason
from protocol.acoustic.messages import Message

WINDOW_S = 30.0  # longer than a frame waits in a TDMA queue and on the water
_LABEL = b"asr-swarm frame key"


def window_key(key: bytes, epoch: int, window: int) -> bytes:
    """The 32-byte key for frames made in ``window`` of the mission ``epoch``."""
    info = _LABEL + epoch.to_bytes(8, "big") + window.to_bytes(8, "big", signed=True)
    return hmac.digest(key, info, "sha256")


@dataclass
class FrameKeys:
    """The mission key and epoch, and the window keys derived from them (cached)."""

    key: bytes
    epoch: int = 0
    _cache: dict[tuple[int, int], bytes] = field(default_factory=dict, repr=False)

    def at(self, t: float) -> bytes:
        """The key for a frame made at sim time ``t``."""
        return self._window(math.floor(t / WINDOW_S))

    def _window(self, window: int) -> bytes:
        k = (self.epoch, window)
        if k not in self._cache:
            if len(self._cache) > 8:  # a few windows and epochs are ever in use
                self._cache.clear()
            self._cache[k] = window_key(self.key, self.epoch, window)
        return self._cache[k]

    def encode(self, msg: Message, t: float) -> bytes:
        """``msg`` as a frame made at sim time ``t``."""
        return encode(msg, self.at(t))

    def decode(self, data: bytes | bytearray | memoryview, t: float) -> Message:
        """The message in a frame received at sim time ``t``: made in this window or the
        one before; ``FrameError`` as ``protocol.acoustic.decode`` raises it."""
        window = math.floor(t / WINDOW_S)
        try:
            return decode(data, self._window(window))
        except FrameError as exc:
            if exc.reason is not Reason.AUTH:
                raise
        return decode(data, self._window(window - 1))
