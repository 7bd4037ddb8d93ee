"""Shared test helpers: free ports on 127.0.0.1, child processes that are always stopped, and a
real MQTT broker.

Tests never use PX4's fixed ports 14540–14550: every socket a test opens lives on a block of
ports found free here, so two runs on one machine cannot cross.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence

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


@pytest.fixture
def udp_ports() -> "type[free_udp_port_block]":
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
        child = subprocess.Popen(  # noqa: S603 - the tests' own commands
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
def mosquitto_broker(tmp_path: "os.PathLike[str]", children: ChildProcesses) -> tuple[str, int]:
    """A real mosquitto broker on a free port of 127.0.0.1, stopped after the test."""
    host, port, _ = start_mosquitto(children, os.fspath(tmp_path))
    return host, port
