"""The floor under the lockstep grid: one period's datagrams, and nothing else, between two processes.

In lockstep (``sim --lockstep`` with ``fly --clock vehicle``) each 20 ms period of vehicle time is
one serial round: every simulated vehicle sends its period's telemetry from its own socket (as
each PX4 instance has its own) to the supervisor's shared port, the supervisor reads all of them,
then sends one SET_ATTITUDE_TARGET to each vehicle's address, and the simulator reads those before
it steps the next period. This benchmark runs that round with payloads of the grid's sizes (a
telemetry datagram of the PX4 default streams ≈ 5 frames, 208 bytes; a setpoint frame, 51 bytes)
and no work on them at all: what the sockets alone cost, the floor under any real-time factor of
the grid on this machine however fast its Python becomes.

Two ways to drive the sockets, each in two processes on 127.0.0.1:

- ``raw``: blocking ``recvfrom`` on the supervisor's one socket; the simulator's side waits for
  its vehicles' sockets with ``select.epoll`` and reads each ready socket until it would block;
- ``asyncio``: both sides on the event loop ``ftf_offboard.aio`` uses (uvloop where installed),
  one ``DatagramProtocol`` per socket, as the simulator and ``fly`` receive.

It prints, per way and fleet size, the round's wall time (median and p90 over the rounds), the
real-time factor that round alone would allow at the 20 ms period, and each figure as a multiple
of a baseline measured in the same process (one pymavlink decode of one LOCAL_POSITION_NED frame).
Run: ``PYTHONPATH=. python3 benchmarks/lockstep_floor.py [--vehicles 10 100 400] [--rounds 1000]``.
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing
import os
import select
import socket
import statistics
import time
from multiprocessing.connection import Connection

from benchmarks.e2e_grid import baseline_decode_s
from ftf_offboard.aio import run as run_event_loop

PERIOD_S = 0.02
"""The lockstep period of the grid (50 Hz control), s."""
TELEMETRY_BYTES = 208
"""One vehicle's telemetry datagram of one period in the grid (PX4's default streams: ATTITUDE,
ATTITUDE_QUATERNION, GLOBAL_POSITION_INT, LOCAL_POSITION_NED and a share of the slower ones)."""
SETPOINT_BYTES = 51
"""One SET_ATTITUDE_TARGET frame (MAVLink 2, trailing zeros trimmed)."""
RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024


def _bound_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
    sock.bind(("127.0.0.1", 0))
    return sock


def _raw_supervisor(vehicles: int, rounds: int, pipe: Connection) -> None:
    """Read ``vehicles`` datagrams, answer each sender; ``rounds`` times."""
    sock = _bound_socket()
    pipe.send(sock.getsockname())
    setpoint = bytes(SETPOINT_BYTES)
    for _ in range(rounds):
        senders = [sock.recvfrom(2048)[1] for _ in range(vehicles)]
        for address in senders:
            sock.sendto(setpoint, address)
    pipe.close()


def _raw_simulator(vehicles: int, rounds: int, supervisor: tuple[str, int]) -> list[float]:
    """Send one telemetry datagram from each vehicle's socket, wait for every setpoint; the
    wall time of each round, s."""
    sockets = [_bound_socket() for _ in range(vehicles)]
    poller = select.epoll()
    for sock in sockets:
        sock.setblocking(False)
        poller.register(sock.fileno(), select.EPOLLIN)
    by_fd = {sock.fileno(): sock for sock in sockets}
    telemetry = bytes(TELEMETRY_BYTES)
    durations = []
    for _ in range(rounds):
        start = time.perf_counter()
        for sock in sockets:
            sock.sendto(telemetry, supervisor)
        waiting = vehicles
        while waiting:
            for fd, _ in poller.poll():
                sock = by_fd[fd]
                while True:
                    try:
                        sock.recv(2048)
                    except BlockingIOError:
                        break
                    waiting -= 1
        durations.append(time.perf_counter() - start)
    poller.close()
    for sock in sockets:
        sock.close()
    return durations


class _Counted(asyncio.DatagramProtocol):
    """Counts datagrams; sets ``done`` when ``expected`` have arrived since the last reset."""

    def __init__(self, shared: _Round) -> None:
        self.shared = shared
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.shared.arrived(addr)


class _Round:
    """One side's count of the current round's datagrams."""

    def __init__(self, expected: int) -> None:
        self.expected = expected
        self.senders: list[tuple[str, int]] = []
        self.done = asyncio.Event()

    def arrived(self, addr: tuple[str, int]) -> None:
        self.senders.append(addr)
        if len(self.senders) == self.expected:
            self.done.set()

    async def wait(self) -> list[tuple[str, int]]:
        await self.done.wait()
        senders, self.senders = self.senders, []
        self.done.clear()
        return senders


async def _open(shared: _Round) -> asyncio.DatagramTransport:
    loop = asyncio.get_running_loop()
    sock = _bound_socket()
    sock.setblocking(False)
    transport, _ = await loop.create_datagram_endpoint(lambda: _Counted(shared), sock=sock)
    return transport


def _asyncio_supervisor(vehicles: int, rounds: int, pipe: Connection) -> None:
    async def main() -> None:
        shared = _Round(vehicles)
        transport = await _open(shared)
        pipe.send(transport.get_extra_info("sockname"))
        setpoint = bytes(SETPOINT_BYTES)
        for _ in range(rounds):
            for address in await shared.wait():
                transport.sendto(setpoint, address)
        transport.close()

    run_event_loop(main())
    pipe.close()


def _asyncio_simulator(vehicles: int, rounds: int, supervisor: tuple[str, int]) -> list[float]:
    durations: list[float] = []

    async def main() -> None:
        shared = _Round(vehicles)
        transports = [await _open(shared) for _ in range(vehicles)]
        telemetry = bytes(TELEMETRY_BYTES)
        for _ in range(rounds):
            start = time.perf_counter()
            for transport in transports:
                transport.sendto(telemetry, supervisor)
            await shared.wait()
            durations.append(time.perf_counter() - start)
        for transport in transports:
            transport.close()

    run_event_loop(main())
    return durations


WAYS = {"raw": (_raw_supervisor, _raw_simulator), "asyncio": (_asyncio_supervisor, _asyncio_simulator)}


def measure(way: str, vehicles: int, rounds: int) -> list[float]:
    """Round durations (s) of ``way`` with ``vehicles`` vehicles, the supervisor in a child process."""
    supervisor_side, simulator_side = WAYS[way]
    parent, child = multiprocessing.Pipe()
    process = multiprocessing.get_context("spawn").Process(target=supervisor_side, args=(vehicles, rounds, child))
    process.start()
    try:
        address = parent.recv()
        return simulator_side(vehicles, rounds, address)
    finally:
        process.join(30)
        if process.is_alive():
            process.kill()
            process.join()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, nargs="+", default=[10, 100, 400])
    parser.add_argument("--rounds", type=int, default=1000)
    args = parser.parse_args()
    baseline = baseline_decode_s()
    print(f"baseline: one pymavlink decode of LOCAL_POSITION_NED = {baseline * 1e6:.2f} µs; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'way':>8} {'vehicles':>8} {'round p50 ms':>13} {'p90 ms':>8} {'per vehicle µs':>15} "
          f"{'(× baseline)':>13} {'real-time factor at most':>25}")
    for vehicles in args.vehicles:
        for way in WAYS:
            durations = measure(way, vehicles, args.rounds)[args.rounds // 10:]
            median = statistics.median(durations)
            p90 = statistics.quantiles(durations, n=10)[-1]
            print(f"{way:>8} {vehicles:>8} {median * 1e3:>13.2f} {p90 * 1e3:>8.2f} {median / vehicles * 1e6:>15.1f} "
                  f"{median / vehicles / baseline:>13.2f} {PERIOD_S / median:>25.1f}")
    print(f"(the round of {args.rounds} rounds without the first tenth; real-time factor = {PERIOD_S * 1e3:g} ms "
          "period / round p50)")


if __name__ == "__main__":
    main()
