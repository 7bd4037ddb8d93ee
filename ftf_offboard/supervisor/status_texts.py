"""A vehicle's STATUSTEXT lines, reassembled and rate-limited before they become events.

STATUSTEXT carries at most 50 characters; a longer line is sent as chunks sharing a non-zero
``id`` with ``chunk_seq`` 0, 1, 2…, the last one shorter than 50 characters (MAVLink's
definition; the built-in vehicle and PX4 chunk this way). :class:`StatusTexts` joins them; a
missing chunk shows as ``…`` in its place, and a line still incomplete when
:data:`MAX_PENDING_LINES` others are pending, or longer than :data:`MAX_CHUNKS`, is let out as it is.

A vehicle (or anyone forging its system id before its link is fixed) sending thousands of
STATUSTEXT a second must not flood the console, the event log in ``run.json``, or the tick that
prints them: each vehicle has a token bucket of :data:`BURST_LINES` lines refilled at
:data:`LINES_PER_S`; lines beyond it are counted (``suppressed``) and dropped, and the first
suppression of the flight is said once, as a note.
"""

from __future__ import annotations

from dataclasses import dataclass, field

STATUSTEXT_CHARS = 50
"""Characters in one STATUSTEXT's text field."""
BURST_LINES = 20
"""Lines a vehicle may send at once before the rate limit applies."""
LINES_PER_S = 5.0
"""Lines per second a vehicle may send for as long as it likes (PX4 sends a few per event)."""
MAX_PENDING_LINES = 4
"""Chunked lines being assembled at once per vehicle; beyond it the oldest is let out incomplete."""
MAX_CHUNKS = 20
"""Chunks in one line (1000 characters); beyond it the line is let out as it is."""
GAP = "…"


@dataclass
class _Pending:
    chunks: list[str] = field(default_factory=list)
    next_seq: int = 0


@dataclass
class StatusTexts:
    """One vehicle's STATUSTEXT inbox: feed every message to :meth:`receive`, which returns the
    whole lines to show (none while a chunked line is incomplete or the rate limit holds)."""

    tokens: float = float(BURST_LINES)
    last_s: float | None = None
    suppressed: int = 0
    """Lines dropped by the rate limit."""
    announced: bool = False
    """The first suppression has been said."""
    _pending: dict[int, _Pending] = field(default_factory=dict)

    def receive(self, text: str, text_id: int, chunk_seq: int, now_s: float) -> list[str]:
        """The lines that ``text`` (one STATUSTEXT's text, NULs stripped) completes, received at
        ``now_s`` (seconds on any monotonic clock)."""
        lines = [text] if text_id == 0 else self._assemble(text, text_id, chunk_seq)
        return [line for line in lines if self._admit(now_s)]

    def _assemble(self, text: str, text_id: int, chunk_seq: int) -> list[str]:
        done: list[str] = []
        pending = self._pending.get(text_id)
        if pending is None:
            if len(self._pending) >= MAX_PENDING_LINES:
                oldest = next(iter(self._pending))
                done.append("".join(self._pending.pop(oldest).chunks) + GAP)
            pending = self._pending[text_id] = _Pending()
        if chunk_seq != pending.next_seq:
            pending.chunks.append(GAP)
        pending.chunks.append(text)
        pending.next_seq = chunk_seq + 1
        if len(text) < STATUSTEXT_CHARS or len(pending.chunks) >= MAX_CHUNKS:
            done.append("".join(self._pending.pop(text_id).chunks))
        return done

    def _admit(self, now_s: float) -> bool:
        if self.last_s is not None:
            self.tokens = min(float(BURST_LINES), self.tokens + max(0.0, now_s - self.last_s) * LINES_PER_S)
        self.last_s = now_s
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        self.suppressed += 1
        return False

    def take_announcement(self) -> str | None:
        """Once per flight, after the first suppressed line: the note that says so."""
        if self.suppressed == 0 or self.announced:
            return None
        self.announced = True
        return (f"STATUSTEXT flood: more than {BURST_LINES} lines at once or {LINES_PER_S:g} a second; "
                "further lines are dropped and counted (status_texts_suppressed in run.json)")
