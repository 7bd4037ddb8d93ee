"""The parameters an autopilot needs checked before a flight: read, set where the adapter says,
verified by reading back, and the values reported.

Per vehicle and parameter (the adapter's ``parameters``): PARAM_REQUEST_READ every
:data:`RETRY_S` until a PARAM_VALUE answers; if :meth:`Autopilot.parameter_target` wants another
value, PARAM_SET (with the type the vehicle reported) and read back until the vehicle reports
that value. A parameter that does not read back as wanted after :data:`SET_ATTEMPTS` sets fails
the connect phase, naming the vehicle, the parameter and the values: for ArduPilot that is
GUID_OPTIONS bit 3, without which ``thrust`` would be taken as a climb rate. A parameter that
never answers is reported by the connect timeout. :meth:`Autopilot.parameter_check`'s warnings
(ArduPilot: MOT_THST_HOVER against the config's hover_thrust) become events.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from ftf_offboard.supervisor.autopilot import Autopilot
from ftf_offboard.supervisor.links import Links
from ftf_offboard.supervisor.state import FleetState

RETRY_S = 1.0
"""A read or set is repeated this often until answered, seconds."""
SET_ATTEMPTS = 5
"""Sets of one parameter before the vehicle is declared unable to take it."""
_VALUE_TOLERANCE = 1e-6


@dataclass
class _Parameter:
    name: str
    value: float | None = None
    wanted: float | None = None
    sets: int = 0
    last_sent_s: float = -math.inf
    done: bool = False
    checked: bool = False


@dataclass
class _Vehicle:
    parameters: list[_Parameter] = field(default_factory=list)
    failure: str = ""


class ParameterSetup:
    """Run by the connect phase once per tick for every reachable vehicle."""

    def __init__(self, autopilots: Sequence[Autopilot], hover_thrusts: Sequence[float], names: Sequence[str]) -> None:
        self._autopilots = list(autopilots)
        self._hover = list(hover_thrusts)
        self._names = list(names)
        self._vehicles = [_Vehicle([_Parameter(name) for name in a.parameters]) for a in autopilots]

    def step(self, now_s: float, state: FleetState, links: Links) -> None:
        """Send what is due and take in what the vehicles answered."""
        for i, vehicle in enumerate(self._vehicles):
            if vehicle.failure:
                continue
            reachable = links.is_reachable(i)
            answers = state.events[i].parameters
            for parameter in vehicle.parameters:
                if parameter.done:
                    continue
                answer = answers.get(parameter.name)
                if answer is not None:
                    self._take(i, parameter, answer, state, links, now_s)
                    if parameter.done or vehicle.failure:
                        continue
                if reachable and now_s - parameter.last_sent_s >= RETRY_S:
                    parameter.last_sent_s = now_s
                    links.request_parameter(i, parameter.name)

    def _take(self, i: int, parameter: _Parameter, answer: tuple[float, int], state: FleetState, links: Links,
              now_s: float) -> None:
        value, param_type = answer
        parameter.value = value
        autopilot = self._autopilots[i]
        if not parameter.checked:
            parameter.checked = True
            warning = autopilot.parameter_check(parameter.name, value, self._hover[i])
            if warning:
                state.events[i].notes.append(warning)
        wanted = autopilot.parameter_target(parameter.name, value)
        if wanted is None or abs(value - wanted) <= _VALUE_TOLERANCE:
            if parameter.sets:
                state.events[i].notes.append(f"{parameter.name} set to {value:g} and read back")
            parameter.done = True
            return
        if parameter.wanted is None:
            parameter.wanted = wanted
        if parameter.sets >= SET_ATTEMPTS:
            self._vehicles[i].failure = (f"{self._names[i]}: {parameter.name} is {value:g} after {parameter.sets} "
                                         f"sets to {parameter.wanted:g}")
            return
        if now_s - parameter.last_sent_s >= RETRY_S:
            parameter.sets += 1
            parameter.last_sent_s = now_s
            del state.events[i].parameters[parameter.name]   # only a fresh PARAM_VALUE proves the set
            links.set_parameter(i, parameter.name, wanted, param_type)

    def ready(self) -> list[bool]:
        """Per vehicle: every parameter read, and set where needed."""
        return [all(p.done for p in v.parameters) for v in self._vehicles]

    def failure(self) -> str:
        """Every vehicle's parameter that could not be set ("" when none)."""
        return "; ".join(v.failure for v in self._vehicles if v.failure)

    def missing(self, vehicle: int) -> str:
        """What is still awaited from ``vehicle`` ("" when nothing)."""
        pending = [p for p in self._vehicles[vehicle].parameters if not p.done]
        if not pending:
            return ""
        return ", ".join(f"{p.name} {'not read' if p.value is None else f'not yet {p.wanted:g} (is {p.value:g})'}"
                         for p in pending)

    def values(self) -> list[dict[str, float | None]]:
        """Per vehicle, the parameters as last read (for run.json)."""
        return [{p.name: p.value for p in v.parameters} for v in self._vehicles]
