"""Which autopilot the built-in vehicle impersonates: PX4 v1.16 (the default) or ArduCopter 4.7.

The personality chooses the commander (modes, arming), the navigator (what each mode flies), the
parameter table clients see, the default telemetry rates and the default inner loop; the
physics, the loops and the telemetry builders are shared. PX4's pieces are
:mod:`~ftf_offboard.sim.commander`, :mod:`~ftf_offboard.sim.navigator`,
:mod:`~ftf_offboard.sim.params`; ArduPilot's are in :mod:`~ftf_offboard.sim.ardupilot`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ftf_offboard.sim import ardupilot
from ftf_offboard.sim.commander import Commander
from ftf_offboard.sim.navigator import Navigator
from ftf_offboard.sim.params import ParameterTable, validate_overrides
from ftf_offboard.sim.streams import GCS_RATES_HZ, ONBOARD_RATES_HZ
from ftf_offboard.sim.telemetry import BATTERY_CELL_MV, BATTERY_CELLS

AUTOPILOT_PX4 = "px4"
AUTOPILOT_ARDUPILOT = "ardupilot"
AUTOPILOTS = (AUTOPILOT_PX4, AUTOPILOT_ARDUPILOT)
DEFAULT_INNER_LOOP = {AUTOPILOT_PX4: "px4", AUTOPILOT_ARDUPILOT: "ardupilot"}
"""Each personality's own inner loop, unless ``--inner-loop`` chooses another."""
BATTERY_VOLTAGE_V = BATTERY_CELL_MV * BATTERY_CELLS / 1000.0
"""The simulated battery's voltage, V (what SYS_STATUS reports)."""


def link_rates_hz(autopilot: str, ground_station: bool) -> Mapping[int, float]:
    """Default telemetry rates of a new link: PX4's onboard or GCS rates; ArduPilot's HEARTBEAT only."""
    if autopilot == AUTOPILOT_ARDUPILOT:
        return ardupilot.DEFAULT_RATES_HZ
    return GCS_RATES_HZ if ground_station else ONBOARD_RATES_HZ


def validate_parameter_overrides(autopilot: str, overrides: Mapping[str, float]) -> dict[str, float]:
    """Check overrides given by a person; ArduPilot's names are accepted by its personality
    (UsageError naming the first bad one)."""
    if autopilot != AUTOPILOT_ARDUPILOT:
        return validate_overrides(overrides)
    wire = {k: v for k, v in overrides.items() if k in ardupilot.WIRE_BY_NAME}
    internal = {k: v for k, v in overrides.items() if k not in wire}
    checked = validate_overrides(internal)
    checked.update(ardupilot.validate_wire_overrides(wire))
    return checked


def build_vehicles(autopilot: str, overrides: Mapping[str, float], system_ids: Sequence[int],
                   origins_enu: np.ndarray, velocity_of: Callable[[int], np.ndarray],
                   outer_period_s: float) -> tuple[list[ParameterTable], list[Any], list[Any], list[Any]]:
    """Per vehicle: the internal parameter table, the table clients see, the commander, the navigator."""
    n = len(system_ids)
    if autopilot != AUTOPILOT_ARDUPILOT:
        params = [ParameterTable(overrides, sid) for sid in system_ids]
        return (params, list(params), [Commander(p) for p in params],
                [Navigator(i, origins_enu[i], params[i]) for i in range(n)])
    wire_overrides = {k: v for k, v in overrides.items() if k in ardupilot.WIRE_BY_NAME}
    internal_overrides = {**ardupilot.INTERNAL_DEFAULTS,
                          **{k: v for k, v in overrides.items() if k not in wire_overrides}}
    params = [ParameterTable(internal_overrides, sid) for sid in system_ids]
    wire = [ardupilot.ArduPilotParameters(p, wire_overrides) for p in params]
    commanders = [ardupilot.ArduCopterCommander(w, p, BATTERY_VOLTAGE_V) for w, p in zip(wire, params)]
    navigators = [ardupilot.ArduCopterNavigator(i, origins_enu[i], params[i], wire[i],
                                                (lambda i=i: velocity_of(i)), outer_period_s)  # type: ignore[misc]
                  for i in range(n)]
    return params, list(wire), commanders, navigators
