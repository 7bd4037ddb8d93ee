"""``ftf-offboard agent CONFIG.toml --vehicle NAME [--vehicle NAME …]``: fly one vehicle, or a
shard of vehicles, of the formation as a distributed agent.

Every vehicle is flown by exactly one agent process, all reading the same config, which must
have an ``[mqtt]`` table. An agent connects to its own vehicles only (the ``url`` of each
``--vehicle``), runs the supervisor's sequence for them (connect → stream → OFFBOARD → arm →
takeoff → formation → land), and in the formation flies their rows of law (10): the shard's
own vehicles from its own telemetry, their neighbours in other shards from the bus
(:mod:`ftf_offboard.supervisor.agent_law`). Logs, exit codes and Ctrl-C behave as ``fly``'s
(docs/supervisor.md), in the agent's own run directory.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from ftf_offboard import aio
from ftf_offboard.bus.agent_link import AgentLink
from ftf_offboard.bus.shard import ShardSpec
from ftf_offboard.config import FlightConfig, load_config
from ftf_offboard.errors import UsageError
from ftf_offboard.laws import Graph
from ftf_offboard.preflight import check_connections_available
from ftf_offboard.supervisor.agent_law import AgentLaw
from ftf_offboard.supervisor.cli import add_run_arguments, new_run_dir, report
from ftf_offboard.supervisor.flight import Flight, FlightResult


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare ``agent``'s arguments."""
    parser.add_argument("config", metavar="CONFIG.toml", help="the formation's config, with an [mqtt] table")
    parser.add_argument("--vehicle", metavar="NAME", required=True, action="append",
                        help="a vehicle this agent flies; repeat it to fly a shard of vehicles in one process")
    add_run_arguments(parser, "wall: real vehicles (default; the agents' computers need synchronised "
                              "clocks); vehicle: the built-in simulator's time")


def shard_indices(config: FlightConfig, names: list[str]) -> tuple[int, ...]:
    """The formation indices of vehicles ``names``, ascending; UsageError naming a vehicle the
    config has none of, or one given twice."""
    for k, name in enumerate(names):
        if name not in config.names:
            raise UsageError(f"{config.source}: no vehicle {name!r}; vehicles: {', '.join(config.names)}")
        if name in names[:k]:
            raise UsageError(f"{config.source}: vehicle {name!r} given twice (--vehicle)")
    return tuple(sorted(config.names.index(name) for name in names))


def shard_spec(config: FlightConfig, indices: tuple[int, ...]) -> ShardSpec:
    """The shard's rows of law (10): the configured graph (a_ij, b_i), every Δ_k."""
    return ShardSpec(tuple(config.names), indices, config.graph, np.asarray(config.offsets, dtype=float),
                     config.gains, config.scheme)


def shard_config(config: FlightConfig, indices: tuple[int, ...]) -> FlightConfig:
    """The config a :class:`Flight` of the shard's vehicles alone runs on.

    The sequence, logs and failsafes see those vehicles, each pinned, without edges and at zero
    offsets (so the supervisor's regrouping never lands one for being cut off, and its plan's
    leader is p_d itself: who neighbours whom and every Δ_i are the :class:`ShardSpec`'s
    business), without slot assignment (every agent flies the configured slots), and no
    ``[mqtt]`` (the agent's link is its own).
    """
    count = len(indices)
    alone = Graph(np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), np.zeros(0), np.ones(count))
    return dataclasses.replace(config, vehicles=tuple(config.vehicles[i] for i in indices), graph=alone,
                               offsets=np.zeros((count, 3)), assign_slots=False, mqtt=None)


async def fly_agent(config: FlightConfig, indices: tuple[int, ...], run_dir: Path, clock: str,
                    show_status: bool) -> FlightResult:
    """Fly the vehicles ``indices`` of ``config`` as one agent on the config's MQTT bus."""
    assert config.mqtt is not None
    spec = shard_spec(config, indices)
    timeout = config.failsafe.telemetry_timeout_s
    async with AgentLink(config.mqtt.broker, config.mqtt.topics, spec, stale_after_s=timeout) as link:
        law = AgentLaw(link, spec, timeout, config.failsafe.on_disconnect)
        flight = Flight(shard_config(config, indices), run_dir, clock, sys.stderr, show_status, law=law)
        return await flight.run()


def run(args: argparse.Namespace) -> int:
    """Validate, fly this agent's vehicles, print the report; return the exit code."""
    config = load_config(args.config, probe_ports=False)
    if config.mqtt is None:
        raise UsageError(f"{config.source}: the agent needs an [mqtt] table (docs/mqtt.md)")
    indices = shard_indices(config, args.vehicle)
    check_connections_available(shard_config(config, indices))
    run_dir = args.out if args.out is not None else new_run_dir(config.log_dir, prefix="+".join(args.vehicle) + "-")
    result = aio.run(fly_agent(config, indices, run_dir, args.clock, not args.quiet))
    print(report(result))
    return result.exit_code
