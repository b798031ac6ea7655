"""Keeps the learner's port available to the real actor whatever other peers do.

gRPC's sync server runs every call on one thread pool; a stream that holds a thread and never sends holds it
for good, so a handful of silent (or half-open) streams used to starve the pool until even `Ready` timed out.
`StreamGuard` bounds the streams (in all and per peer address, per method) below the pool's size, so threads
are always left for unary calls and for refusals, and a reaper thread cancels streams that send nothing for
`idle_s` or take longer than `message_s` for one episode. `RateLimitedLog` keeps refusals from flooding the
log: a flood of bad calls is a few lines and a count, not thousands of lines.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

RESERVED_THREADS = 4  # pool threads no stream may take: Ready, refusals, the unauthenticated


class RateLimitedLog:
    """At most `burst` warnings per `kind` per `window_s`; the rest are counted and the count is logged with
    the next line that gets through."""

    def __init__(self, logger: logging.Logger, window_s: float = 10.0, burst: int = 3):
        self._logger, self._window_s, self._burst = logger, window_s, burst
        self._lock = threading.Lock()
        self._windows: dict[str, tuple[float, int, int]] = {}  # kind -> (window start, logged, suppressed)
        self.total: Counter[str] = Counter()

    def warning(self, kind: str, msg: str, *args: object) -> None:
        now = time.monotonic()
        with self._lock:
            self.total[kind] += 1
            start, logged, suppressed = self._windows.get(kind, (now, 0, 0))
            if now - start >= self._window_s:
                start, logged = now, 0
            if logged >= self._burst:
                self._windows[kind] = (start, logged, suppressed + 1)
                return
            self._windows[kind] = (start, logged + 1, 0)
        if suppressed:
            msg += f" ({suppressed} more like it not logged in the last {self._window_s:g} s)"
        self._logger.warning(msg, *args)


def peer_host(peer: str) -> str:
    """The address part of a gRPC peer string (`ipv4:10.0.0.5:53122` -> `ipv4:10.0.0.5`)."""
    return peer.rsplit(":", 1)[0] if peer.count(":") >= 2 else peer


@dataclass
class Stream:
    """One admitted stream: when it last received something, and when its current message began."""

    context: object
    method: str
    host: str
    receiving: bool  # the peer sends (SendTransitions): idle and message deadlines apply
    last: float = field(default_factory=time.monotonic)
    message_start: float | None = None
    dropped: str = ""  # why the reaper cancelled it
    busy: bool = False  # the learner is handling a whole message (checking it, waiting for queue room)

    def received(self, begins: bool, ends: bool) -> None:
        now = time.monotonic()
        self.last = now
        if begins or self.message_start is None:
            self.message_start = now
        if ends:
            self.message_start = None


class StreamGuard:
    """Admits a stream only below `max_streams` in all and `max_per_peer` per peer address and method; cancels
    receiving streams idle past `idle_s` or with one message open past `message_s`."""

    def __init__(self, log: RateLimitedLog, max_streams: int = 8, max_per_peer: int = 2, idle_s: float = 30.0,
                 message_s: float = 120.0):
        self.max_streams, self.max_per_peer = max_streams, max_per_peer
        self.idle_s, self.message_s = idle_s, message_s
        self._log = log
        self._lock = threading.Lock()
        self._by_id: dict[int, Stream] = {}
        self.dropped = 0
        self._stop = threading.Event()
        self._reaper = threading.Thread(target=self._reap, name="reboot-learner-reaper", daemon=True)
        self._reaper.start()

    @property
    def pool_size(self) -> int:
        """Threads the server needs so that streams never take the reserved ones."""
        return self.max_streams + RESERVED_THREADS

    def admit(self, context, method: str, receiving: bool) -> Stream | None:
        """A slot for this stream, or None (refused, logged) when the peer or the server is at its bound.
        Only `receiving` streams (the peer sends) have idle and message deadlines."""
        host = peer_host(context.peer())
        evicted = None
        with self._lock:
            mine = [s for s in self._by_id.values() if s.host == host and s.method == method]
            if not receiving and mine and len(mine) >= self.max_per_peer:
                # A stream the learner sends on (the weights) never goes idle by what it receives, so a peer
                # that stops reading would hold its slots for good: the newest stream from that address takes
                # the oldest one's slot, and an actor that reconnects always gets its weights again.
                evicted = min(mine, key=lambda s: s.last)
                self._by_id.pop(id(evicted))
                evicted.dropped = "replaced by a newer stream from the same address"
                mine.remove(evicted)
            if len(self._by_id) >= self.max_streams or len(mine) >= self.max_per_peer:
                full = "the server" if len(self._by_id) >= self.max_streams else host
                self._log.warning(
                    "refused",
                    "refused a %s stream from %s: %s is at its bound (%d per peer, %d in all)",
                    method,
                    host,
                    full,
                    self.max_per_peer,
                    self.max_streams,
                )
                return None
            stream = Stream(context, method, host, receiving)
            self._by_id[id(stream)] = stream
        if evicted is not None:
            self.dropped += 1
            self._log.warning("dropped", "dropped a %s stream from %s: %s", method, host, evicted.dropped)
            evicted.context.cancel()
        return stream

    def release(self, stream: Stream) -> None:
        with self._lock:
            self._by_id.pop(id(stream), None)

    def active(self, method: str | None = None) -> int:
        with self._lock:
            return sum(1 for s in self._by_id.values() if method is None or s.method == method)

    def _reap(self) -> None:
        tick = max(min(self.idle_s, self.message_s) / 4, 0.05)
        while not self._stop.wait(tick):
            now = time.monotonic()
            with self._lock:
                late = [s for s in self._by_id.values() if s.receiving and not s.busy and not s.dropped and (
                    now - s.last > self.idle_s
                    or (s.message_start is not None and now - s.message_start > self.message_s))]
                for s in late:
                    s.dropped = (f"nothing received for {self.idle_s:g} s" if now - s.last > self.idle_s
                                 else f"one message took over {self.message_s:g} s")
            for s in late:
                self.dropped += 1
                self._log.warning("dropped", "dropped a %s stream from %s: %s", s.method, s.host, s.dropped)
                s.context.cancel()

    def close(self) -> None:
        self._stop.set()
