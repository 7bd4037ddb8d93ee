"""MQTT at the edge: telemetry out, commands in, and the distributed consensus agent.

Topic layout (``prefix`` defaults to ``ftf``, ``fleet`` names one formation)::

    {prefix}/{fleet}/vehicles/{name}/state   vehicle state, JSON (VehicleStatePayload)
    {prefix}/{fleet}/status                  supervisor phase and formation error, JSON
    {prefix}/{fleet}/commands                commands in, JSON (CommandPayload)
    {prefix}/{fleet}/agents/{name}/ready     a distributed agent's takeoff settled, JSON (ReadyPayload)
    {prefix}/{fleet}/agents/{name}/clock     an agent's hold/resume proposal, JSON (ClockChangePayload)
    {prefix}/{fleet}/agents/{name}/end       an agent's vote on the mission's end, JSON (EndPayload)

In distributed mode each vehicle's agent publishes its own state on its state topic and
subscribes to its neighbours' state topics only: law (10) needs nothing else.
"""

from ftf_offboard.bus.payloads import (
    COMMANDS,
    CommandPayload,
    PayloadError,
    VehicleStatePayload,
    decode_command,
    decode_state,
    encode_state,
)
from ftf_offboard.bus.topics import Topics

__all__ = [
    "COMMANDS",
    "CommandPayload",
    "PayloadError",
    "Topics",
    "VehicleStatePayload",
    "decode_command",
    "decode_state",
    "encode_state",
]
