"""``ftf-offboard agent CONFIG.toml --vehicle NAME``: fly one vehicle of the formation as a
distributed agent.

Every vehicle gets its own agent process, all reading the same config, which must have an
``[mqtt]`` table. An agent connects to its own vehicle only (the ``url`` of ``--vehicle``), runs
the supervisor's sequence for it (connect → stream → OFFBOARD → arm → takeoff → formation →
land), and in the formation flies row i of law (10) from the neighbours it hears on the bus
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
from ftf_offboard.bus.agent import AgentSpec
from ftf_offboard.bus.agent_link import AgentLink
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
    parser.add_argument("--vehicle", metavar="NAME", required=True, help="the vehicle this agent flies")
    add_run_arguments(parser, "wall: real vehicles (default; the agents' computers need synchronised "
                              "clocks); vehicle: the built-in simulator's time")


def vehicle_index(config: FlightConfig, name: str) -> int:
    """The formation index of vehicle ``name``; UsageError when the config has none."""
    if name not in config.names:
        raise UsageError(f"{config.source}: no vehicle {name!r}; vehicles: {', '.join(config.names)}")
    return config.names.index(name)


def agent_spec(config: FlightConfig, index: int) -> AgentSpec:
    """Vehicle ``index``'s row of law (10): its neighbours' a_ij, its b_i, every Δ_k."""
    graph = config.graph
    weights: dict[str, float] = {}
    for i, j, weight in zip(graph.edges_i.tolist(), graph.edges_j.tolist(), graph.weights.tolist()):
        if index in (i, j):
            weights[config.names[j if i == index else i]] = weight
    offsets = {name: config.offsets[k] for k, name in enumerate(config.names)}
    return AgentSpec(config.names[index], weights, float(graph.pins[index]), offsets, config.gains, config.scheme)


def one_vehicle_config(config: FlightConfig, index: int) -> FlightConfig:
    """The config a :class:`Flight` of vehicle ``index`` alone runs on.

    The sequence, logs and failsafes see one vehicle, pinned and without edges (so the
    supervisor's regrouping never lands it for being cut off: who it neighbours is the
    :class:`AgentSpec`'s business), and no ``[mqtt]`` (the agent's link is its own).
    """
    alone = Graph(np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), np.zeros(0), np.ones(1))
    return dataclasses.replace(config, vehicles=(config.vehicles[index],), graph=alone,
                               offsets=config.offsets[index:index + 1], mqtt=None)


async def fly_agent(config: FlightConfig, index: int, run_dir: Path, clock: str, show_status: bool) -> FlightResult:
    """Fly vehicle ``index`` of ``config`` as an agent on the config's MQTT bus."""
    assert config.mqtt is not None
    spec = agent_spec(config, index)
    timeout = config.failsafe.telemetry_timeout_s
    async with AgentLink(config.mqtt.broker, config.mqtt.topics, spec, stale_after_s=timeout) as link:
        law = AgentLaw(link, spec, config.names, timeout)
        flight = Flight(one_vehicle_config(config, index), run_dir, clock, sys.stderr, show_status, law=law)
        return await flight.run()


def run(args: argparse.Namespace) -> int:
    """Validate, fly this agent's vehicle, print the report; return the exit code."""
    config = load_config(args.config, probe_ports=False)
    if config.mqtt is None:
        raise UsageError(f"{config.source}: the agent needs an [mqtt] table (docs/mqtt.md)")
    index = vehicle_index(config, args.vehicle)
    check_connections_available(one_vehicle_config(config, index))
    run_dir = args.out if args.out is not None else new_run_dir(config.log_dir, prefix=f"{args.vehicle}-")
    result = aio.run(fly_agent(config, index, run_dir, args.clock, not args.quiet))
    print(report(result))
    return result.exit_code
