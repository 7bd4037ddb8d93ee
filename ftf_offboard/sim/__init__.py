"""The built-in vehicle: simulated PX4-like quadrotors on MAVLink/UDP (``ftf-offboard sim``).

See docs/sim.md. :class:`Swarm` hosts N vehicles in one asyncio process, built from
:class:`SwarmOptions`.
"""

from ftf_offboard.sim.swarm import Swarm, SwarmOptions

__all__ = ["Swarm", "SwarmOptions"]
