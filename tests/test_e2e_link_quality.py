"""End to end through the impairment proxy against the lockstep simulator: a lossy fleet is
reported and still lands; a dead-ish link lands its vehicle by the link-quality policy while
the others fly on. Outcomes only, no wall-clock checks."""

from __future__ import annotations

from pathlib import Path

import pytest
from e2e_flights import finish, formation_converged, run_summary, start_flight, start_simulator, wait_for_rows, write_config

from ftf_offboard.impair import Impairment, ImpairmentProxy
from ftf_offboard.ports import free_udp_port_block


def _impaired_fleet(children, tmp_path: Path, duration_s: float, impairment: Impairment, links=None,
                    monitor: str | None = None):
    """Simulator → proxy (base..base+2) → supervisor (base+6..base+8); returns the proxy, the
    flight and its run directory."""
    base = free_udp_port_block(9)
    proxy = ImpairmentProxy(3, base, base + 6, to_supervisor=impairment, links=links, seed=11).start()
    try:
        start_simulator(children, base, base + 3)
        run_dir = tmp_path / "run"
        config = write_config(tmp_path, base, duration_s=duration_s, leader_altitude_m=2.0,
                              vehicle_ports=[base + 6, base + 7, base + 8])
        if monitor is not None:
            # Measured at 20 % loss: uav2 and uav3 pass 0.86 m apart while converging (1.39 m on a
            # clean link), which the minimum-separation check lands; like the convergence
            # monitor, it only warns here, so the outcome is the link-quality policy's.
            text = config.read_text().replace("[safety]\n", '[safety]\nseparation_action = "warn"\n', 1)
            # Nor does it wait for rest at the end (a lossy lockstep flight is slow on a loaded
            # machine: the settle once pushed it past the test's time limit).
            text = text.replace("[mission]\n", "[mission]\nsettle_s = 0.0\nrest_speed_mps = 5.0\n", 1)
            config.write_text(text + f'\n[safety.convergence]\naction = "{monitor}"\n')
        flight = start_flight(children, config, run_dir)
    except BaseException:
        proxy.close()
        raise
    return proxy, flight, run_dir


LOSSY_LOCKSTEP_WAIT_LIMIT_S = 480.0
"""Wall time a 20 %-loss lockstep flight may take: every telemetry datagram the proxy drops costs
the supervisor a wait for that sample (VehicleClock: 0.05 s after the other vehicles' samples
of the period arrived, 0.25 s when all three are lost) while the simulator waits for the next
setpoint, so this flight is slow by construction (146 s here with three other sessions' work on
2 cores; 170–200 s when every lost sample cost 0.25 s), whatever the machine's speed."""


@pytest.mark.timeout(600)
def test_twenty_percent_loss_is_reported_for_every_vehicle_and_the_flight_still_lands_everyone(children, tmp_path: Path) -> None:
    # At 20 % loss the paper's cascade can sit on the tilt limit (docs/supervisor.md, "Link
    # quality"), which the convergence monitor would land as a failure: here it only warns,
    # so the flight's outcome is the link-quality policy's.
    proxy, flight, run_dir = _impaired_fleet(children, tmp_path, 15.0, Impairment(loss=0.2), monitor="warn")
    try:
        code, stderr = finish(flight, LOSSY_LOCKSTEP_WAIT_LIMIT_S)
    finally:
        proxy.close()
    summary = run_summary(run_dir)
    for name, vehicle in summary["vehicles"].items():
        assert vehicle["role"] == "landed" and vehicle["reason"] == "disarmed", (name, vehicle, stderr[-2000:])
    quality = summary["link_quality"]["vehicles"]
    dropped = proxy.counters()
    for i, name in enumerate(("uav1", "uav2", "uav3")):
        assert any(f"link quality: {name}: link degraded" in event for event in summary["events"]), name
        assert quality[name]["warnings"] >= 1 and not quality[name]["landed_by_policy"]
        assert quality[name]["loss_fraction"] == pytest.approx(0.2, abs=0.03), quality[name]
        # The supervisor counts as lost only frames the proxy dropped, most of them (it does not
        # see those before the vehicle's first heartbeat or after its sockets closed).
        up = dropped[i]["to_supervisor"]
        assert 0.6 * up["dropped"] <= quality[name]["lost"] <= up["dropped"], (quality[name], up)
    assert code == 0, stderr[-2000:]


def test_a_dead_ish_link_lands_its_vehicle_by_the_link_quality_policy_and_the_others_fly_on(children, tmp_path: Path) -> None:
    proxy, flight, run_dir = _impaired_fleet(children, tmp_path, 20.0, Impairment())
    try:
        rows = wait_for_rows(run_dir, formation_converged, flight)
        degraded_at = float(rows[-1]["time_s"])
        proxy.set(Impairment(loss=0.9), links=[1])  # uav2, both directions
        code, stderr = finish(flight)
    finally:
        proxy.close()
    summary = run_summary(run_dir)
    uav2 = summary["vehicles"]["uav2"]
    assert uav2["role"] in ("landing", "landed", "lost"), uav2
    assert any("uav2 landing: link quality: link lost" in event for event in summary["events"]), summary["events"]
    assert summary["link_quality"]["vehicles"]["uav2"]["landed_by_policy"]
    assert summary["link_quality"]["vehicles"]["uav2"]["worst_window_loss_fraction"] >= 0.5
    landing_event = next(e for e in summary["events"] if "uav2: link lost" in e)
    assert float(landing_event.split(" s:")[0]) >= degraded_at
    for name in ("uav1", "uav3"):
        assert summary["vehicles"][name]["role"] == "landed" and summary["vehicles"][name]["reason"] == "disarmed"
        assert not summary["link_quality"]["vehicles"][name]["degraded"]
    assert summary["results"]["vehicles"]["uav1"]["flew_until_s"] > summary["results"]["vehicles"]["uav2"]["flew_until_s"]
    assert code == 1, stderr[-2000:]  # the policy took a vehicle out of the formation: not a clean flight
