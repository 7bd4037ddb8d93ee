"""Running asyncio programs: on uvloop's event loop where it is installed.

DESIGN.md measured CPython 3.11's own datagram transport at about 50 k datagrams/s (one
``recvfrom(256 KiB)`` per datagram) and uvloop's at 400 k/s or more, with sleeps 0.2 ms late at
the median instead of 1.3 ms. Every long-running command (``sim``, ``fly``, ``demo``) runs
through :func:`run`; the code itself uses only the standard asyncio API, so it behaves the same
on either loop.
"""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")


def event_loop_name() -> str:
    """``uvloop`` or ``asyncio``: the loop :func:`run` will use."""
    try:
        import uvloop  # noqa: F401, PLC0415
    except ImportError:
        return "asyncio"
    return "uvloop"


def run(main: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run(main)``, on uvloop's event loop when uvloop is installed."""
    try:
        import uvloop  # noqa: PLC0415
    except ImportError:
        return asyncio.run(main)
    with asyncio.Runner(loop_factory=uvloop.new_event_loop) as runner:
        return runner.run(main)
