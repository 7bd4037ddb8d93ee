"""The offboard supervisor: flies a formation of PX4 vehicles with the fixed-time consensus law.

Modules, one job each: :mod:`clock` (wall or vehicle time), :mod:`state` (telemetry cache in
the formation ENU frame), :mod:`links` (MAVLink endpoints, demultiplexed by system id; :mod:`serial_link` for serial devices),
:mod:`autopilot` (the PX4 adapter behind the autopilot seam), :mod:`controller` (one tick of
(10) → limits → (23) for every vehicle), :mod:`failsafe` (who stays in the formation),
:mod:`sequencer` (connect → … → land), :mod:`logs`, :mod:`status`, :mod:`flight` (the loop) and
:mod:`cli` (``ftf-offboard fly``). docs/supervisor.md describes the whole.
"""
