"""Running asyncio programs: on uvloop's event loop where it is installed.

DESIGN.md measured CPython 3.11's own datagram transport at about 50 k datagrams/s (one
``recvfrom(256 KiB)`` per datagram) and uvloop's at 400 k/s or more, with sleeps 0.2 ms late at
the median instead of 1.3 ms. Every long-running command (``sim``, ``fly``, ``demo``) runs
through :func:`run`; the code itself uses only the standard asyncio API, so it behaves the same
on either loop.

An exception that escapes a callback of the loop (not a task's: those are the program's own
errors) is logged in one line, with no traceback, and the loop goes on, as asyncio's default
handler does with a traceback: on uvloop, a broker dying under paho-mqtt once left aiomqtt's
write callback registering a socket already closed (``KeyError`` from ``_add_writer``), and the
flight, which went on and landed, printed a traceback.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")
log = logging.getLogger(__name__)


def log_loop_exception(loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
    """The loop's exception handler: one warning line naming what failed, no traceback."""
    exception = context.get("exception")
    what = context.get("message") or "unhandled error"
    if exception is None:
        log.warning("event loop: %s; going on", what)
    else:
        log.warning("event loop: %s (%s: %s); going on", what, type(exception).__name__, exception)


def event_loop_name() -> str:
    """``uvloop`` or ``asyncio``: the loop :func:`run` will use."""
    try:
        import uvloop  # noqa: F401, PLC0415
    except ImportError:
        return "asyncio"
    return "uvloop"


def run(main: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run(main)``, on uvloop's event loop when uvloop is installed, with
    :func:`log_loop_exception` as the loop's exception handler."""
    try:
        import uvloop  # noqa: PLC0415
    except ImportError:
        factory = None
    else:
        factory = uvloop.new_event_loop
    with asyncio.Runner(loop_factory=factory) as runner:
        runner.get_loop().set_exception_handler(log_loop_exception)
        return runner.run(main)
