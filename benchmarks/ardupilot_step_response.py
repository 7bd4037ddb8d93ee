"""Inner-loop step responses of one real ArduPilot Copter SITL vehicle in GUIDED_NOGPS.

    PYTHONPATH=. python3 benchmarks/ardupilot_step_response.py [--first K] [--builtin-only]

Starts one ArduCopter SITL instance (``../shared/ardupilot-sitl``, instance K: TCP 5760+10·K,
``GUID_OPTIONS=8`` so ``thrust`` is thrust), flies ``benchmarks/step_response.py``'s sequence
with its pymavlink client (roll, pitch and yaw steps from a hover, then a thrust step) over
TCP, lands, stops the instance; flies the same client against the built-in vehicle's ArduPilot
personality (``ftf-offboard sim --autopilot ardupilot --lockstep``, TCP); prints, for each, the
figures and the dead time + first-order lag that
fits the roll and pitch crossing times (t10 = d + 0.105 T, t63 = d + T, t90 = d + 2.303 T, least
squares): the numbers a ``[control.inner_loop]`` preset for ArduPilot takes.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from pymavlink import mavutil

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks import step_response
from benchmarks.inner_loop import running_simulator
from benchmarks.step_response import InnerLoopFigures, StepClient, StepFigures
from ftf_offboard.ports import free_tcp_port, free_udp_port_block

REPO_ROOT = Path(__file__).resolve().parent.parent
ARDUPILOT_SITL = REPO_ROOT.parent / "shared" / "ardupilot-sitl" / "ardupilot-sitl"
GUIDED_NOGPS, LAND = 20, 9
HOVER_GUESS = 0.37
"""ArduPilot SITL's hover thrust with GUID_OPTIONS=8 (measured); the altitude PID starts from it."""


class ArduPilotStepClient(StepClient):
    """The step client over TCP to ArduPilot: streams asked for, GUIDED_NOGPS, LAND by mode."""

    def __init__(self, port: int, timeout_s: float = 120.0) -> None:
        self._connect(f"tcp:127.0.0.1:{port}", f"TCP {port}", timeout_s, HOVER_GUESS)
        for message_id in (30, 32):
            self._command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 20000)

    def wait_for_position(self) -> None:
        """ArduPilot sends LOCAL_POSITION_NED once its EKF uses GPS (≈ 41 s after connecting)."""
        message = self.link.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=self.timeout_s)
        if message is None:
            raise TimeoutError("no LOCAL_POSITION_NED")

    def takeoff(self, yaw: float) -> None:
        """GUIDED_NOGPS, arm, climb to the hover height."""
        self.fly(1.0, 0.0, 0.0, yaw, 0.0)
        for _ in range(20):
            self._command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED_NOGPS)
            self._command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self.fly(0.5, 0.0, 0.0, yaw, 0.0)
            heartbeat = self.link.messages.get("HEARTBEAT")
            if heartbeat is not None and heartbeat.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                break
        else:
            raise RuntimeError("the vehicle did not arm in GUIDED_NOGPS")
        self.fly(step_response.SETTLE_S * 2, 0.0, 0.0, yaw, None)

    def land(self, timeout_s: float = 60.0) -> None:
        """Mode LAND, then wait until ArduPilot disarms."""
        self._command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, LAND)
        start = self.now_s
        while self.now_s - start < timeout_s:
            self._receive()
            heartbeat = self.link.messages.get("HEARTBEAT")
            if heartbeat is not None and not heartbeat.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                return


def lag_fit(figures: StepFigures) -> tuple[float, float]:
    """(dead time, first-order lag) fitting the 10/63/90 % crossing times, s."""
    a = np.array([[1.0, 0.105], [1.0, 1.0], [1.0, 2.303]])
    b = np.array([figures.t10_s, figures.t63_s, figures.t90_s])
    delay, lag = np.linalg.lstsq(a, b, rcond=None)[0]
    return float(delay), float(lag)


def fly_sequence(client: ArduPilotStepClient) -> InnerLoopFigures:
    """Wait for the EKF, take off in GUIDED_NOGPS, the roll, pitch, yaw and thrust steps, LAND."""
    try:
        client.wait_for_position()
        return step_response.step_sequence(client)
    finally:
        client.close()


def measure_real(first: int) -> InnerLoopFigures:
    """Start real SITL instance ``first`` (GUID_OPTIONS=8), fly the sequence, stop it."""
    started = subprocess.run([str(ARDUPILOT_SITL), "start", "1", "--first", str(first), "--param", "GUID_OPTIONS=8"],
                             capture_output=True, text=True, timeout=120, check=True)
    directory = started.stdout.strip().splitlines()[-1]
    try:
        return fly_sequence(ArduPilotStepClient(5760 + 10 * first))
    finally:
        subprocess.run([str(ARDUPILOT_SITL), "stop", directory], capture_output=True, timeout=60, check=False)


def measure_builtin(inner_loop: str = "ardupilot") -> InnerLoopFigures:
    """``ftf-offboard sim --autopilot ardupilot --lockstep --inner-loop INNER_LOOP`` on a free TCP
    port (GUID_OPTIONS=8), the same client and sequence, stopped afterwards."""
    udp, tcp = free_udp_port_block(2), free_tcp_port()
    with running_simulator("--autopilot", "ardupilot", "--tcp-base-port", str(tcp), "--target-base-port", str(udp),
                           "--bind-base-port", str(udp + 1), "--inner-loop", inner_loop, "--param", "GUID_OPTIONS=8"):
        return fly_sequence(ArduPilotStepClient(tcp))


def summary(figures: InnerLoopFigures) -> dict[str, object]:
    """The figures and the dead time + lag fits of roll and pitch."""
    fits = [lag_fit(figures.roll), lag_fit(figures.pitch)]
    return {"figures": figures.as_dict(), "roll_fit_delay_lag_s": fits[0], "pitch_fit_delay_lag_s": fits[1],
            "fit_mean_delay_lag_s": [float(np.mean([f[0] for f in fits])), float(np.mean([f[1] for f in fits]))]}


def table(columns: dict[str, InnerLoopFigures]) -> str:
    """10/63/90 % times and overshoot per axis, climb and hover, one column per vehicle."""
    names = list(columns)
    lines = ["| | " + " | ".join(names) + " |", "| --- |" + " --- |" * len(names)]
    for axis in ("roll", "pitch", "yaw"):
        cells = [getattr(columns[n], axis) for n in names]
        lines.append(f"| {axis} 10/63/90 % s, overshoot | " + " | ".join(
            f"{c.t10_s:.3f} / {c.t63_s:.3f} / {c.t90_s:.3f}, {100 * c.overshoot:.1f} %" for c in cells) + " |")
    lines.append("| climb at the thrust step, m | " + " | ".join(f"{columns[n].climb_m:.2f}" for n in names) + " |")
    lines.append("| hover thrust | " + " | ".join(f"{columns[n].hover_thrust:.3f}" for n in names) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--first", type=int, default=40, help="SITL instance number (TCP 5760+10·K)")
    parser.add_argument("--builtin-only", action="store_true", help="only the built-in ArduPilot personality")
    args = parser.parse_args()
    columns = {"built-in ardupilot": measure_builtin()}
    if not args.builtin_only and ARDUPILOT_SITL.exists():
        columns["real ArduCopter 4.7 SITL"] = measure_real(args.first)
    for name, figures in columns.items():
        print(name, json.dumps(summary(figures), indent=2))
    print(table(columns))
