"""Shared test helpers: free ports on 127.0.0.1, child processes that are always stopped, and a
real MQTT broker.

Tests never use PX4's fixed ports 14540–14550: every socket a test opens lives on a block of
ports found free here, so two runs on one machine cannot cross.
"""

from __future__ import annotations

import fcntl
import os
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Callable, Generator, Iterator, Sequence
from pathlib import Path

import pytest

from ftf_offboard.ports import LOOPBACK, free_tcp_port, free_udp_port_block

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


@pytest.fixture(scope="session", autouse=True)
def compiled_sim_kernel() -> None:
    """Compile the simulator's physics kernel and position loop once before any test (numba
    caches them on disk; a fleet compiles or loads both when it is built): on a fresh checkout
    the first compile takes seconds, which would otherwise land inside the first test that
    starts a simulator (and its start-up timeouts); later processes load them."""
    import numpy as np

    from ftf_offboard.sim.clock import SimClock
    from ftf_offboard.sim.fleet import Fleet

    Fleet(np.zeros((1, 3)), [1], {}, SimClock(1000, 1.0))


REAL_AUTOPILOT_MARKERS = ("real_px4", "real_ardupilot")
"""Markers of the tests that fly the real autopilots of ../shared: their instance numbers and
ports are fixed, so they run one at a time, in one pytest-xdist worker."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Put every real-autopilot test into one xdist group (``--dist loadgroup`` runs a group in
    one worker, in order); the other tests spread over the workers."""
    for item in items:
        if any(item.get_closest_marker(marker) for marker in REAL_AUTOPILOT_MARKERS):
            item.add_marker(pytest.mark.xdist_group("real_autopilots"))


def _is_real_autopilot_test(item: pytest.Item | None) -> bool:
    return item is not None and any(item.get_closest_marker(marker) for marker in REAL_AUTOPILOT_MARKERS)


class MachineShare:
    """The machine shared between this run's pytest-xdist workers: a real-autopilot test has it
    to itself, every other test shares it with the other workers' ordinary tests.

    Real PX4 and ArduPilot SITL run in real time with their own inner loops on this machine's
    CPUs: when the other worker's CPU-bound tests starve them (2 cores, 3 SITL instances,
    3 agents), it is the autopilot's own attitude and estimator loops that miss their deadlines,
    which no offboard controller can make up for (measured: SIGSTOPping PX4 40 ms in 80 left a
    formation of agents 0.8 m off; SIGSTOPping only the agents, 0.2 m). So a real-autopilot
    test waits for the other worker's current test to end, and the other worker waits for the
    real-autopilot tests to end. Two flock(2) files in the system's temporary directory, named
    by the run's id, so two runs on one machine do not wait for each other: a *gate* the
    exclusive holder keeps (so waiting ordinary tests cannot overtake it) and a *room* held
    shared by ordinary tests and exclusively by real-autopilot ones.
    """

    def __init__(self, run_id: str) -> None:
        directory = Path(tempfile.gettempdir())
        self._gate = open(directory / f"ftf-offboard-tests-{run_id}.gate", "a+")  # noqa: SIM115 - held for the run
        self._room = open(directory / f"ftf-offboard-tests-{run_id}.room", "a+")  # noqa: SIM115 - held for the run
        self.exclusive = False

    def enter(self, exclusive: bool) -> None:
        """Wait for the machine: alone (``exclusive``) or shared with ordinary tests."""
        if exclusive:
            fcntl.flock(self._gate, fcntl.LOCK_EX)
            fcntl.flock(self._room, fcntl.LOCK_EX)
        else:
            fcntl.flock(self._gate, fcntl.LOCK_EX)
            fcntl.flock(self._gate, fcntl.LOCK_UN)
            fcntl.flock(self._room, fcntl.LOCK_SH)
        self.exclusive = exclusive

    def leave(self) -> None:
        """Let the other workers in."""
        fcntl.flock(self._room, fcntl.LOCK_UN)
        if self.exclusive:
            fcntl.flock(self._gate, fcntl.LOCK_UN)
        self.exclusive = False


_MACHINE_SHARE: MachineShare | None = None


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Generator[None, None, None]:
    """Around each test (outside pytest-timeout's timer, so waiting is not the test's time):
    take the machine (:class:`MachineShare`), alone for a real-autopilot test, and keep it alone
    while the next test in this worker is one too. Only under pytest-xdist (its workers carry
    the run's id); a run in one process has nobody to share with."""
    global _MACHINE_SHARE
    run_id = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if run_id is None:
        yield
        return
    if _MACHINE_SHARE is None:
        _MACHINE_SHARE = MachineShare(run_id)
    exclusive = _is_real_autopilot_test(item)
    if not (exclusive and _MACHINE_SHARE.exclusive):
        _MACHINE_SHARE.enter(exclusive)
    try:
        yield
    finally:
        if not (exclusive and _is_real_autopilot_test(nextitem)):
            _MACHINE_SHARE.leave()


@pytest.fixture
def udp_ports() -> type[free_udp_port_block]:
    """:func:`ftf_offboard.ports.free_udp_port_block`, as a fixture."""
    return free_udp_port_block  # type: ignore[return-value]


class ChildProcesses:
    """Starts child processes for one test and stops every one of them afterwards."""

    def __init__(self) -> None:
        self._children: list[subprocess.Popen[str]] = []

    def start(self, argv: Sequence[str], **kwargs: object) -> subprocess.Popen[str]:
        """Start ``argv`` in its own process group, text-mode pipes for stdout and stderr."""
        kwargs.setdefault("stdout", subprocess.PIPE)
        kwargs.setdefault("stderr", subprocess.PIPE)
        child = subprocess.Popen(
            list(argv), text=True, start_new_session=True, **kwargs  # type: ignore[arg-type]
        )
        self._children.append(child)
        return child

    def ftf_offboard(self, *args: str, **kwargs: object) -> subprocess.Popen[str]:
        """Start ``python -m ftf_offboard.cli ARGS``: the installed command, this interpreter."""
        return self.start([sys.executable, "-m", "ftf_offboard.cli", *args], **kwargs)

    def stop_all(self) -> None:
        """SIGTERM each child's process group, then SIGKILL whatever is still alive after 5 s."""
        for child in self._children:
            if child.poll() is None:
                try:
                    os.killpg(child.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for child in self._children:
            try:
                child.wait(timeout=5)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(child.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                child.wait()


@pytest.fixture
def children() -> Iterator[ChildProcesses]:
    """Child processes that are stopped when the test ends, whatever its outcome."""
    group = ChildProcesses()
    try:
        yield group
    finally:
        group.stop_all()


def start_mosquitto(children: ChildProcesses, directory: str, listener_options: str = "",
                    anonymous: bool = True) -> tuple[str, int, subprocess.Popen[str]]:
    """Start a real mosquitto broker on a free port of 127.0.0.1 through ``children`` (which
    stops it), logging into ``directory``; returns once it listens. It sends each message at
    once (``set_tcp_nodelay``), as docker/mosquitto/mosquitto.conf does.

    ``listener_options``: more lines of mosquitto.conf for the listener (``password_file``,
    ``certfile``…); ``anonymous=False`` refuses clients without credentials.
    """
    return start_mosquitto_with_config(
        children, directory,
        lambda port: f"per_listener_settings false\nlistener {port} {LOOPBACK}\n{listener_options}\n"
                     f"allow_anonymous {'true' if anonymous else 'false'}\npersistence false\nset_tcp_nodelay true\n")


def start_mosquitto_with_config(children: ChildProcesses, directory: str,
                                config_for_port: Callable[[int], str]) -> tuple[str, int, subprocess.Popen[str]]:
    """Start a real mosquitto with the mosquitto.conf ``config_for_port(PORT)`` (PORT: a free TCP
    port of 127.0.0.1 it must listen on) through ``children``, logging into ``directory``;
    returns once it listens.

    Fails (never skips) when mosquitto is missing: CI installs Debian's ``mosquitto``.
    """
    import shutil
    import time

    binary = shutil.which("mosquitto") or ("/usr/sbin/mosquitto" if os.path.exists("/usr/sbin/mosquitto") else None)
    if binary is None:
        pytest.fail("mosquitto is not installed: apt-get install mosquitto (CI's .ci/run does)")
    port = free_tcp_port()
    config = os.path.join(directory, "mosquitto.conf")
    with open(config, "w", encoding="utf-8") as f:
        # As root, mosquitto drops to user "mosquitto", who cannot read files in the test's
        # private temporary directory (password file, certificates): stay the test's user.
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            f.write("user root\n")
        f.write(config_for_port(port))
    log_path = os.path.join(directory, "mosquitto.log")
    with open(log_path, "w", encoding="utf-8") as log_file:
        broker = children.start([binary, "-c", config], stdout=log_file, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        if broker.poll() is not None:
            pytest.fail(f"mosquitto exited with code {broker.returncode}; see {log_path}")
        try:
            with socket.create_connection((LOOPBACK, port), timeout=0.2):
                return LOOPBACK, port, broker
        except OSError:
            time.sleep(0.05)
    pytest.fail(f"mosquitto did not listen on {LOOPBACK}:{port}")


@pytest.fixture
def mosquitto_broker(tmp_path: os.PathLike[str], children: ChildProcesses) -> tuple[str, int]:
    """A real mosquitto broker on a free port of 127.0.0.1, stopped after the test."""
    host, port, _ = start_mosquitto(children, os.fspath(tmp_path))
    return host, port
