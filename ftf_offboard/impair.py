"""``ftf-offboard impair``: a seeded UDP impairment proxy between the supervisor and its vehicles.

Each *link* i is a pair of sockets on 127.0.0.1: the vehicle side listens on
``listen_base_port + i`` (point the vehicle's target port there: ``sim --target-base-port``),
the supervisor side sends from its own port to ``forward_base_port + i`` (the config's
``udpin`` port) and carries the supervisor's answers back to the vehicle's last address. Every
datagram, in both directions, passes through an :class:`Impairer`:

- **loss**: Gilbert-Elliott. A two-state Markov chain per direction, stepped once per datagram:
  GOOD → BAD with probability ``burst_enter``, BAD → GOOD with ``burst_exit``; a datagram is
  dropped with probability ``loss`` in GOOD and ``burst_loss`` in BAD. ``burst_enter = 0``
  (the default) is independent (Bernoulli) loss at ``loss``. The long-run loss fraction is
  π_B·burst_loss + (1 − π_B)·loss with π_B = enter / (enter + exit); a burst lasts 1 / exit
  datagrams on average (:func:`expected_loss`).
- **delay** ``delay_s`` plus **jitter**: uniform in [−jitter_s, +jitter_s], never below zero.
  Datagrams leave in the order of their due times, so jitter wider than the spacing reorders.
- **reordering**: with probability ``reorder`` a datagram is held ``reorder_s`` longer than its
  delay, so the ones after it overtake it.
- **duplication**: with probability ``duplicate`` a delivered datagram is sent twice.

Every random draw comes from one :class:`random.Random` per link and direction, seeded from
``seed``, so a run with the same seed and the same traffic drops the same datagrams. Delay is
wall-clock time: against ``sim --lockstep`` the simulation waits for a delayed setpoint, so a
delay costs wall time, not simulated time; fly without lockstep to see it as latency.
"""

from __future__ import annotations

import argparse
import heapq
import math
import random
import selectors
import signal
import socket
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from ftf_offboard.errors import UsageError
from ftf_offboard.ports import LOOPBACK

MAX_DELAY_S = 10.0
"""Longest delay, jitter or reorder hold accepted, s."""
_DATAGRAM_MAX = 65535


@dataclass(frozen=True)
class Impairment:
    """What one direction of a link does to its datagrams (see the module docstring)."""

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    reorder: float = 0.0
    reorder_s: float = 0.02
    duplicate: float = 0.0
    burst_enter: float = 0.0
    burst_exit: float = 1.0
    burst_loss: float = 1.0

    def __post_init__(self) -> None:
        for name in ("loss", "reorder", "duplicate", "burst_enter", "burst_loss"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise UsageError(f"impairment {name} = {value!r}: must be a number in [0, 1]")
        if not (isinstance(self.burst_exit, (int, float)) and 0.0 < self.burst_exit <= 1.0):
            raise UsageError(f"impairment burst_exit = {self.burst_exit!r}: must be a number in (0, 1]")
        for name in ("delay_s", "jitter_s", "reorder_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= MAX_DELAY_S):
                raise UsageError(f"impairment {name} = {value!r}: must be a number in [0, {MAX_DELAY_S:g}] s")

    @property
    def clean(self) -> bool:
        """True when nothing is changed: every datagram is forwarded at once."""
        return not (self.loss or self.delay_s or self.jitter_s or self.reorder or self.duplicate
                    or self.burst_enter)


def expected_loss(impairment: Impairment) -> float:
    """The long-run fraction of datagrams dropped (Gilbert-Elliott stationary distribution)."""
    i = impairment
    if i.burst_enter == 0.0:
        return i.loss
    bad = i.burst_enter / (i.burst_enter + i.burst_exit)
    return bad * i.burst_loss + (1.0 - bad) * i.loss


@dataclass
class Impairer:
    """The seeded decisions of one direction of one link; no sockets (unit-testable)."""

    impairment: Impairment
    rng: random.Random
    bad: bool = False
    """The Gilbert-Elliott state: True in a burst."""
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(
        ("received", "dropped", "duplicated", "reordered", "sent"), 0))

    def decide(self, now_s: float) -> list[float]:
        """When to send the datagram that arrived at ``now_s``: no time (dropped), one, or two
        (duplicated)."""
        i = self.impairment
        rng = self.rng
        self.counts["received"] += 1
        if i.burst_enter > 0.0:
            self.bad = (rng.random() >= i.burst_exit) if self.bad else (rng.random() < i.burst_enter)
        if rng.random() < (i.burst_loss if self.bad else i.loss):
            self.counts["dropped"] += 1
            return []
        copies = 2 if i.duplicate and rng.random() < i.duplicate else 1
        if copies == 2:
            self.counts["duplicated"] += 1
        times = []
        for _ in range(copies):
            delay = i.delay_s
            if i.jitter_s:
                delay = max(0.0, delay + rng.uniform(-i.jitter_s, i.jitter_s))
            if i.reorder and rng.random() < i.reorder:
                delay += i.reorder_s
                self.counts["reordered"] += 1
            times.append(now_s + delay)
        return times


def _seeded(seed: int, link: int, direction: int) -> random.Random:
    return random.Random(seed * 1_000_003 + link * 2 + direction)


class _Link:
    """One vehicle's pair of sockets and its two impairers."""

    def __init__(self, index: int, listen_port: int, forward_port: int, to_supervisor: Impairment,
                 to_vehicle: Impairment, seed: int, host: str) -> None:
        self.index = index
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.supervisor_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.vehicle_side.bind((host, listen_port))
        except OSError as error:
            self.close()
            raise UsageError(f"cannot bind UDP {host}:{listen_port}: {error.strerror or error}") from None
        self.supervisor_side.bind((host, 0))
        for sock in (self.vehicle_side, self.supervisor_side):
            sock.setblocking(False)
        self.supervisor = (host, forward_port)
        self.vehicle: tuple[str, int] | None = None
        self.up = Impairer(to_supervisor, _seeded(seed, index, 0))
        self.down = Impairer(to_vehicle, _seeded(seed, index, 1))

    def close(self) -> None:
        self.vehicle_side.close()
        self.supervisor_side.close()


class ImpairmentProxy:
    """The proxy for ``count`` links, run by one thread (:meth:`start` / :meth:`close`) or in
    the foreground (:meth:`serve`).

    ``to_supervisor`` and ``to_vehicle``: the impairment of each direction; ``links``: which
    link indices are impaired (None: all; the others forward untouched). :meth:`set` changes
    the impairment while it runs (a test starts clean and degrades one link in flight).
    """

    def __init__(self, count: int, listen_base_port: int, forward_base_port: int, *,
                 to_supervisor: Impairment = Impairment(), to_vehicle: Impairment | None = None,
                 links: Sequence[int] | None = None, seed: int = 0, host: str = LOOPBACK) -> None:
        if count < 1:
            raise UsageError(f"impair: count = {count}: must be at least 1")
        self.links: list[_Link] = []
        self._seed = seed
        self._lock = threading.Lock()
        self._heap: list[tuple[float, int, socket.socket, bytes, tuple[str, int]]] = []
        self._order = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._selector = selectors.DefaultSelector()
        try:
            for i in range(count):
                link = _Link(i, listen_base_port + i, forward_base_port + i, Impairment(), Impairment(), seed, host)
                self.links.append(link)
                self._selector.register(link.vehicle_side, selectors.EVENT_READ, (link, True))
                self._selector.register(link.supervisor_side, selectors.EVENT_READ, (link, False))
        except BaseException:
            self.close()
            raise
        self.set(to_supervisor, to_vehicle, links)

    def set(self, to_supervisor: Impairment, to_vehicle: Impairment | None = None,
            links: Sequence[int] | None = None) -> None:
        """Impair ``links`` (None: all) from now on; the others become clean."""
        to_vehicle = to_supervisor if to_vehicle is None else to_vehicle
        chosen = set(range(len(self.links)) if links is None else links)
        unknown = chosen - set(range(len(self.links)))
        if unknown:
            raise UsageError(f"impair: links {sorted(unknown)}: only 0..{len(self.links) - 1} exist")
        with self._lock:
            for link in self.links:
                impaired = link.index in chosen
                link.up.impairment = to_supervisor if impaired else Impairment()
                link.down.impairment = to_vehicle if impaired else Impairment()

    def set_link(self, index: int, to_supervisor: Impairment, to_vehicle: Impairment | None = None) -> None:
        """Impair link ``index`` from now on (``to_vehicle`` None: as ``to_supervisor``); every
        other link keeps what it has (:meth:`set` makes the links it is not given clean)."""
        if not 0 <= index < len(self.links):
            raise UsageError(f"impair: link {index}: only 0..{len(self.links) - 1} exist")
        with self._lock:
            link = self.links[index]
            link.up.impairment = to_supervisor
            link.down.impairment = to_supervisor if to_vehicle is None else to_vehicle

    def counters(self) -> list[dict[str, dict[str, int]]]:
        """Per link, per direction: received, dropped, duplicated, reordered, sent."""
        with self._lock:
            return [{"to_supervisor": dict(link.up.counts), "to_vehicle": dict(link.down.counts)}
                    for link in self.links]

    def start(self) -> ImpairmentProxy:
        """Run in a daemon thread until :meth:`close`."""
        self._thread = threading.Thread(target=self.serve, name="impairment-proxy", daemon=True)
        self._thread.start()
        return self

    def serve(self) -> None:
        """Forward until :meth:`close` (or :meth:`stop`) is called."""
        while not self._stop.is_set():
            now = time.monotonic()
            timeout = 0.05
            if self._heap:
                timeout = min(timeout, max(0.0, self._heap[0][0] - now))
            for key, _ in self._selector.select(timeout):
                link, from_vehicle = key.data
                self._receive(link, from_vehicle)
            self._send_due(time.monotonic())

    def _receive(self, link: _Link, from_vehicle: bool) -> None:
        sock = link.vehicle_side if from_vehicle else link.supervisor_side
        while True:
            try:
                data, address = sock.recvfrom(_DATAGRAM_MAX)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # e.g. ECONNREFUSED from an earlier send: nothing to forward
            now = time.monotonic()
            if from_vehicle:
                link.vehicle = address
                out, destination, impairer = link.supervisor_side, link.supervisor, link.up
            elif link.vehicle is None:
                continue
            else:
                out, destination, impairer = link.vehicle_side, link.vehicle, link.down
            with self._lock:
                if impairer.impairment.clean:
                    impairer.counts["received"] += 1
                    times = [now]
                else:
                    times = impairer.decide(now)
                impairer.counts["sent"] += len(times)
            for due in times:
                self._order += 1
                heapq.heappush(self._heap, (due, self._order, out, data, destination))
            self._send_due(time.monotonic())

    def _send_due(self, now: float) -> None:
        while self._heap and self._heap[0][0] <= now:
            _, _, sock, data, destination = heapq.heappop(self._heap)
            try:
                sock.sendto(data, destination)
            except OSError:
                pass  # nobody listens there (yet): UDP would lose it too

    def stop(self) -> None:
        """Ask :meth:`serve` to return."""
        self._stop.set()

    def close(self) -> None:
        """Stop forwarding and close every socket."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)
        for link in self.links:
            link.close()
        self._selector.close()


# -- the command ---------------------------------------------------------------------------------


def _fraction(text: str) -> float:
    value = _number(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a fraction in [0, 1] (0.2 is 20 %)")
    return value


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def _milliseconds(text: str) -> float:
    value = _number(text)
    if not 0.0 <= value <= MAX_DELAY_S * 1000.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not in [0, {MAX_DELAY_S * 1000:g}] ms")
    return value / 1000.0


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"{value} is not a port in 1..65535")
    return value


def _link_list(text: str) -> list[int]:
    try:
        links = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of link indices") from None
    if not links or min(links) < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: link indices start at 0")
    return links


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare ``ftf-offboard impair``'s arguments."""
    parser.add_argument("--count", type=int, default=1, help="number of links (vehicles), default 1")
    parser.add_argument("--listen-base-port", type=_port, required=True,
                        help="vehicle i sends to this + i (the simulator's --target-base-port)")
    parser.add_argument("--forward-base-port", type=_port, required=True,
                        help="forwarded to 127.0.0.1:this + i (the supervisor's udpin port)")
    parser.add_argument("--loss", type=_fraction, default=0.0, help="drop probability (outside bursts), 0..1")
    parser.add_argument("--delay-ms", type=_milliseconds, default=0.0, help="one-way delay, ms")
    parser.add_argument("--jitter-ms", type=_milliseconds, default=0.0, help="uniform ± jitter on the delay, ms")
    parser.add_argument("--reorder", type=_fraction, default=0.0, help="probability a datagram is held back")
    parser.add_argument("--reorder-ms", type=_milliseconds, default=0.02, dest="reorder_ms",
                        help="how long it is held, ms (default 20)")
    parser.add_argument("--duplicate", type=_fraction, default=0.0, help="probability a datagram is sent twice")
    parser.add_argument("--burst-enter", type=_fraction, default=0.0,
                        help="Gilbert-Elliott: per-datagram probability of entering a burst (0: no bursts)")
    parser.add_argument("--burst-exit", type=_fraction, default=1.0,
                        help="Gilbert-Elliott: probability of leaving it (mean burst 1/this datagrams)")
    parser.add_argument("--burst-loss", type=_fraction, default=1.0, help="drop probability inside a burst")
    parser.add_argument("--direction", choices=("both", "to-supervisor", "to-vehicle"), default="both",
                        help="which direction is impaired (default both)")
    parser.add_argument("--links", type=_link_list, default=None,
                        help="comma-separated link indices to impair (default all; the others are clean)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def run(args: argparse.Namespace) -> int:
    """Forward until SIGINT or SIGTERM; print ``ready: ...`` once bound and counters at the end."""
    if args.count < 1:
        raise UsageError(f"--count {args.count}: must be at least 1")
    if args.burst_exit == 0.0:
        raise UsageError("--burst-exit 0: a burst would never end; give a probability in (0, 1]")
    impairment = Impairment(loss=args.loss, delay_s=args.delay_ms, jitter_s=args.jitter_ms, reorder=args.reorder,
                            reorder_s=args.reorder_ms,
                            duplicate=args.duplicate, burst_enter=args.burst_enter, burst_exit=args.burst_exit,
                            burst_loss=args.burst_loss)
    clean = Impairment()
    up = impairment if args.direction in ("both", "to-supervisor") else clean
    down = impairment if args.direction in ("both", "to-vehicle") else clean
    for port in (args.listen_base_port, args.forward_base_port):
        if port + args.count - 1 > 65535:
            raise UsageError(f"port {port} + {args.count} links goes beyond 65535")
    proxy = ImpairmentProxy(args.count, args.listen_base_port, args.forward_base_port, to_supervisor=up,
                            to_vehicle=down, links=args.links, seed=args.seed)

    def on_signal(signum: int, frame: object) -> None:
        proxy.stop()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    print(f"ready: {args.count} links 127.0.0.1:{args.listen_base_port}.. -> 127.0.0.1:{args.forward_base_port}..",
          flush=True)
    try:
        proxy.serve()
    finally:
        counters = proxy.counters()
        proxy.close()
    for i, link in enumerate(counters):
        print(f"link {i}: " + "; ".join(f"{direction} " + " ".join(f"{k} {v}" for k, v in counts.items())
                                        for direction, counts in link.items()), file=sys.stderr)
    return 0


__all__ = ["Impairer", "Impairment", "ImpairmentProxy", "expected_loss"]
