"""The MQTT topic names of one fleet, in one place."""

from __future__ import annotations

from dataclasses import dataclass

_FORBIDDEN_IN_LEVEL = set("/+#\0")


def _check_level(kind: str, value: str) -> str:
    if not value or _FORBIDDEN_IN_LEVEL & set(value):
        raise ValueError(f"MQTT {kind} {value!r}: must be non-empty without '/', '+', '#'")
    return value


@dataclass(frozen=True)
class Topics:
    """Topic names under ``{prefix}/{fleet}``."""

    fleet: str
    prefix: str = "ftf"

    def __post_init__(self) -> None:
        _check_level("fleet name", self.fleet)
        _check_level("topic prefix", self.prefix)

    @property
    def root(self) -> str:
        """``{prefix}/{fleet}``."""
        return f"{self.prefix}/{self.fleet}"

    def state(self, vehicle: str) -> str:
        """Where vehicle ``vehicle`` (or its agent) publishes its state."""
        return f"{self.root}/vehicles/{_check_level('vehicle name', vehicle)}/state"

    @property
    def all_states(self) -> str:
        """Wildcard subscription for every vehicle's state."""
        return f"{self.root}/vehicles/+/state"

    @property
    def status(self) -> str:
        """Where the supervisor publishes its phase and formation error."""
        return f"{self.root}/status"

    @property
    def commands(self) -> str:
        """Where operators publish commands for the supervisor."""
        return f"{self.root}/commands"

    def ready(self, agent: str) -> str:
        """Where a distributed agent announces that its vehicle's takeoff has settled."""
        return f"{self.root}/agents/{_check_level('agent name', agent)}/ready"

    @property
    def all_ready(self) -> str:
        """Wildcard subscription for every agent's ready announcement."""
        return f"{self.root}/agents/+/ready"

    def clock_change(self, agent: str) -> str:
        """Where a distributed agent proposes when an operator's hold or resume takes effect."""
        return f"{self.root}/agents/{_check_level('agent name', agent)}/clock"

    @property
    def all_clock_changes(self) -> str:
        """Wildcard subscription for every agent's hold/resume proposal."""
        return f"{self.root}/agents/+/clock"

    def end(self, vehicle: str) -> str:
        """Where a distributed agent votes on the mission's end for one of its vehicles."""
        return f"{self.root}/agents/{_check_level('vehicle name', vehicle)}/end"

    @property
    def all_ends(self) -> str:
        """Wildcard subscription for every vehicle's end-of-mission vote."""
        return f"{self.root}/agents/+/end"

    def agent_of_ready_topic(self, topic: str) -> str | None:
        """The agent name in a ready topic of this fleet, or None for any other topic."""
        return self._agent_of(topic, "/ready")

    def agent_of_clock_topic(self, topic: str) -> str | None:
        """The agent name in a hold/resume proposal topic of this fleet, or None for any other topic."""
        return self._agent_of(topic, "/clock")

    def vehicle_of_end_topic(self, topic: str) -> str | None:
        """The vehicle name in an end-of-mission vote topic of this fleet, or None for any other topic."""
        return self._agent_of(topic, "/end")

    def _agent_of(self, topic: str, tail: str) -> str | None:
        head = f"{self.root}/agents/"
        if topic.startswith(head) and topic.endswith(tail):
            name = topic[len(head) : -len(tail)]
            return name if name and "/" not in name else None
        return None

    def vehicle_of_state_topic(self, topic: str) -> str | None:
        """The vehicle name in a state topic of this fleet, or None for any other topic."""
        head, tail = f"{self.root}/vehicles/", "/state"
        if topic.startswith(head) and topic.endswith(tail):
            name = topic[len(head) : -len(tail)]
            return name if name and "/" not in name else None
        return None
