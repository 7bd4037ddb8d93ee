"""The impairment proxy: the statistics of its seeded decisions (no sockets), then real UDP
through it on 127.0.0.1, in-process and as ``ftf-offboard impair``."""

from __future__ import annotations

import random
import socket
import subprocess
import sys
import threading
import time

import pytest

from ftf_offboard.errors import UsageError
from ftf_offboard.impair import Impairer, Impairment, ImpairmentProxy, expected_loss
from ftf_offboard.ports import free_udp_port_block

N = 20000


def _decisions(impairment: Impairment, seed: int = 1, n: int = N) -> list[list[float]]:
    impairer = Impairer(impairment, random.Random(seed))
    return [impairer.decide(float(k)) for k in range(n)]


@pytest.mark.parametrize("loss", [0.0, 0.05, 0.2, 0.4, 0.9])
def test_independent_loss_fraction_is_within_four_sigma_of_the_setting(loss: float) -> None:
    dropped = sum(1 for times in _decisions(Impairment(loss=loss)) if not times)
    sigma = (loss * (1 - loss) / N) ** 0.5
    assert abs(dropped / N - loss) <= 4 * sigma + 1e-12


def test_independent_losses_do_not_cluster_but_gilbert_elliott_bursts_do() -> None:
    def mean_run(decisions: list[list[float]]) -> float:
        runs, current = [], 0
        for times in decisions:
            if not times:
                current += 1
            elif current:
                runs.append(current)
                current = 0
        return sum(runs) / len(runs)

    bernoulli = Impairment(loss=0.2)
    bursts = Impairment(burst_enter=0.025, burst_exit=0.1, burst_loss=1.0)
    assert expected_loss(bursts) == pytest.approx(0.2)
    burst_decisions = _decisions(bursts, n=100000)
    # Same long-run loss, but runs of 1/(1-0.2) = 1.25 datagrams vs 1/exit = 10.
    assert mean_run(_decisions(bernoulli, n=100000)) == pytest.approx(1.25, rel=0.05)
    assert mean_run(burst_decisions) == pytest.approx(10.0, rel=0.15)
    assert sum(1 for t in burst_decisions if not t) / 100000 == pytest.approx(0.2, abs=0.03)


def test_delay_jitter_reorder_and_duplication_follow_their_settings() -> None:
    impairment = Impairment(delay_s=0.05, jitter_s=0.01, reorder=0.1, reorder_s=0.5, duplicate=0.05)
    decisions = _decisions(impairment)
    assert all(times for times in decisions)  # no loss configured
    duplicated = sum(1 for times in decisions if len(times) == 2)
    assert duplicated / N == pytest.approx(0.05, abs=4 * (0.05 * 0.95 / N) ** 0.5)
    delays = [t - k for k, times in enumerate(decisions) for t in times]
    held = [d for d in delays if d > 0.1]
    assert len(held) / len(delays) == pytest.approx(0.1, abs=0.01)
    plain = [d for d in delays if d <= 0.1]
    assert min(plain) >= 0.04 - 1e-9 and max(plain) <= 0.06 + 1e-9
    assert sum(plain) / len(plain) == pytest.approx(0.05, abs=0.0005)
    assert min(held) >= 0.54 - 1e-9


def test_the_same_seed_makes_the_same_decisions_and_another_seed_others() -> None:
    impairment = Impairment(loss=0.3, jitter_s=0.01, delay_s=0.02, duplicate=0.1)
    assert _decisions(impairment, seed=5, n=500) == _decisions(impairment, seed=5, n=500)
    assert _decisions(impairment, seed=5, n=500) != _decisions(impairment, seed=6, n=500)


@pytest.mark.parametrize("field, value", [("loss", 1.5), ("loss", float("nan")), ("delay_s", -0.1),
                                          ("burst_exit", 0.0), ("jitter_s", 1e9)])
def test_out_of_range_settings_are_refused_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(UsageError, match=field):
        Impairment(**{field: value})


def _echo_round_trip(proxy_port: int, count: int, gap_s: float = 0.0) -> tuple[list[int], socket.socket]:
    """Send ``count`` numbered datagrams to the proxy's vehicle side; return what the echoing
    supervisor answered, in arrival order (read while sending: a socket buffer holds only a few
    hundred datagrams)."""
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(0.5)
    answers: list[int] = []

    def read() -> None:
        while True:
            try:
                data, _ = vehicle.recvfrom(64)
            except (socket.timeout, OSError):
                return
            answers.append(int.from_bytes(data, "big"))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    for k in range(count):
        vehicle.sendto(k.to_bytes(4, "big"), ("127.0.0.1", proxy_port))
        if gap_s:
            time.sleep(gap_s)
    reader.join(30.0)
    return answers, vehicle


class _Echo:
    """The "supervisor": echoes every datagram to its sender, from its own bound port."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.received: list[int] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, address = self.sock.recvfrom(64)
            except (socket.timeout, OSError):
                continue
            self.received.append(int.from_bytes(data, "big"))
            self.sock.sendto(data, address)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.sock.close()


def test_a_clean_proxy_carries_every_datagram_both_ways_in_order() -> None:
    base = free_udp_port_block(4)
    echo = _Echo(base + 2)
    proxy = ImpairmentProxy(2, base, base + 2).start()
    try:
        answers, vehicle = _echo_round_trip(base, 300, gap_s=0.0005)
        vehicle.close()
    finally:
        proxy.close()
        echo.close()
    assert answers == list(range(300))
    assert proxy.counters()[0]["to_supervisor"]["received"] == 300


def test_loss_over_real_udp_matches_the_seeded_decisions_in_both_directions() -> None:
    base = free_udp_port_block(2)
    echo = _Echo(base + 1)
    proxy = ImpairmentProxy(1, base, base + 1, to_supervisor=Impairment(loss=0.2), seed=3).start()
    try:
        answers, vehicle = _echo_round_trip(base, 2000, gap_s=0.0002)
        vehicle.close()
    finally:
        proxy.close()
        echo.close()
    counts = proxy.counters()[0]
    up, down = counts["to_supervisor"], counts["to_vehicle"]
    assert up["received"] == 2000 and len(echo.received) == up["sent"] == 2000 - up["dropped"]
    assert down["received"] == len(echo.received) and len(answers) == down["sent"]
    # The same seed's decisions, replayed without sockets, drop the same datagrams upstream.
    replay = Impairer(Impairment(loss=0.2), random.Random(3 * 1_000_003))
    expected_up = [k for k in range(2000) if replay.decide(0.0)]
    assert echo.received == expected_up
    round_trip = len(answers) / 2000
    assert round_trip == pytest.approx(0.8 * 0.8, abs=4 * (0.64 * 0.36 / 2000) ** 0.5)


def test_delay_and_reordering_over_real_udp_reorder_but_lose_nothing() -> None:
    base = free_udp_port_block(2)
    echo = _Echo(base + 1)
    proxy = ImpairmentProxy(1, base, base + 1, to_supervisor=Impairment(delay_s=0.01, reorder=0.2, reorder_s=0.05),
                            to_vehicle=Impairment(duplicate=0.5), seed=1).start()
    try:
        answers, vehicle = _echo_round_trip(base, 200, gap_s=0.001)
        vehicle.close()
    finally:
        proxy.close()
        echo.close()
    assert sorted(echo.received) == list(range(200)) and echo.received != list(range(200))
    assert set(answers) == set(range(200)) and len(answers) > 200  # duplicates on the way back
    assert proxy.counters()[0]["to_vehicle"]["duplicated"] == len(answers) - 200


def test_only_the_chosen_links_are_impaired() -> None:
    base = free_udp_port_block(4)
    echoes = [_Echo(base + 2), _Echo(base + 3)]
    proxy = ImpairmentProxy(2, base, base + 2, to_supervisor=Impairment(loss=1.0), links=[1]).start()
    try:
        clean, v0 = _echo_round_trip(base, 50, gap_s=0.0005)
        dead, v1 = _echo_round_trip(base + 1, 50)
        v0.close()
        v1.close()
    finally:
        proxy.close()
        for echo in echoes:
            echo.close()
    assert clean == list(range(50)) and dead == []


def test_one_link_changed_alone_leaves_the_others_as_they_were() -> None:
    """``set_link`` cleans link 0 of a proxy whose every link is dead; link 1 stays dead (where
    ``set`` would have cleaned every link it was not given)."""
    base = free_udp_port_block(4)
    echoes = [_Echo(base + 2), _Echo(base + 3)]
    proxy = ImpairmentProxy(2, base, base + 2, to_supervisor=Impairment(loss=1.0)).start()
    try:
        proxy.set_link(0, Impairment())
        clean, v0 = _echo_round_trip(base, 50, gap_s=0.0005)
        dead, v1 = _echo_round_trip(base + 1, 50)
        v0.close()
        v1.close()
        with pytest.raises(UsageError, match="link 2: only 0..1 exist"):
            proxy.set_link(2, Impairment())
    finally:
        proxy.close()
        for echo in echoes:
            echo.close()
    assert clean == list(range(50)) and dead == []


def test_the_impair_command_relays_until_terminated_and_reports_its_counters(children) -> None:
    base = free_udp_port_block(2)
    echo = _Echo(base + 1)
    try:
        child = children.ftf_offboard("impair", "--listen-base-port", str(base), "--forward-base-port",
                                      str(base + 1), "--loss", "0.5", "--seed", "2")
        assert child.stdout.readline().startswith("ready:")
        answers, vehicle = _echo_round_trip(base, 400, gap_s=0.0005)
        vehicle.close()
        child.terminate()
        _, stderr = child.communicate(timeout=10)
    finally:
        echo.close()
    assert child.returncode == 0
    assert 0 < len(answers) < 400 and "link 0: to_supervisor received 400" in stderr


@pytest.mark.parametrize("argv, field", [(["--loss", "2"], "--loss"), (["--delay-ms", "nan"], "--delay-ms"),
                                         (["--links", "x"], "--links"), (["--count", "0"], "--count")])
def test_bad_impair_arguments_are_one_line_errors_with_exit_2(argv: list[str], field: str) -> None:
    base = free_udp_port_block(2)
    result = subprocess.run([sys.executable, "-m", "ftf_offboard.cli", "impair", "--listen-base-port", str(base),
                             "--forward-base-port", str(base + 1), *argv], capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert field in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr
