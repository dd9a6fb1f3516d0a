"""Command pacing for a small receive buffer: a window of unacknowledged bytes, latest wins.

Pure logic, no I/O: the session asks :meth:`CommandPacer.submit` whether a command may go
on the line now, tells it what it sent (:meth:`sent`) and which host frame the board
acknowledged (:meth:`acked`, from every SAMPLE's ``ack_seq``).

* At most ``window_bytes`` unacknowledged bytes are in flight (the UNO's 64-byte buffer
  must never overflow: bytes dropped there are frames lost).
* A command that does not fit waits; a newer one replaces it (a duty is a state, not an
  event: only the latest matters), counted in ``coalesced``.
* The board processes frames in order, so an acknowledgement covers every older frame.
  A frame still unacknowledged ``ack_timeout_s`` after it was sent, when a newer sample
  has come, was lost on the way in (garbage merged with it): it frees its room, counted
  in ``unacked``; without samples at all, ``expire_s`` frees it.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from hardware import protocol as P


@dataclass(frozen=True, slots=True)
class InFlight:
    seq: int
    size: int  # bytes on the line
    sent_s: float


@dataclass(frozen=True, slots=True)
class Command:
    type: int
    payload: bytes

    @property
    def size(self) -> int:
        return P.encoded_size(len(self.payload))


class CommandPacer:
    def __init__(self, window_bytes: int, ack_timeout_s: float = 0.03, expire_s: float = 0.5) -> None:
        if window_bytes < P.encoded_size(0):
            raise ValueError(f"a window of {window_bytes} bytes cannot hold any frame")
        self.window_bytes = window_bytes
        self.ack_timeout_s = ack_timeout_s  # > a sample period + a command's time on the wire
        self.expire_s = expire_s
        self.inflight: deque[InFlight] = deque()
        self.waiting: Command | None = None
        self.sent_count = 0
        self.coalesced = 0
        self.unacked = 0

    @property
    def inflight_bytes(self) -> int:
        return sum(c.size for c in self.inflight)

    def reset(self) -> None:
        """A new session: nothing in flight, nothing waiting (counters are kept)."""
        self.inflight.clear()
        self.waiting = None

    def submit(self, command: Command, now: float) -> Command | None:
        """Queue ``command`` (replacing a waiting one); the command to send now, if it fits."""
        if self.waiting is not None:
            self.coalesced += 1
        self.waiting = command
        self._drop_older_than(now, self.expire_s)
        return self.ready()

    def ready(self) -> Command | None:
        """The waiting command, taken off the queue, if it fits the window now."""
        c = self.waiting
        if c is None or self.inflight_bytes + c.size > self.window_bytes:
            return None
        self.waiting = None
        return c

    def sent(self, seq: int, size: int, now: float) -> None:
        self.inflight.append(InFlight(seq, size, now))
        self.sent_count += 1

    def acked(self, ack_seq: int, now: float) -> Command | None:
        """The board processed every host frame up to ``ack_seq``; the waiting command, if it fits now."""
        while self.inflight and P.seq_delta(ack_seq, self.inflight[0].seq) >= 0:
            self.inflight.popleft()
        # Older commands a fresh sample does not acknowledge were lost on the way in: free
        # their room now, or one lost command would stall every later one (and the watchdog trips).
        self._drop_older_than(now, self.ack_timeout_s)
        return self.ready()

    def _drop_older_than(self, now: float, age_s: float) -> None:
        while self.inflight and now - self.inflight[0].sent_s > age_s:
            self.inflight.popleft()
            self.unacked += 1
