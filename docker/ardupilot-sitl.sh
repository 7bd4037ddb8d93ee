#!/bin/sh
# ardupilot-sitl.sh N SPACING_M: N ArduCopter SITL instances, as ../shared/ardupilot-sitl starts
# them: instance i has MAV_SYSID i+1, listens on TCP 5760+10i (and 5762+10i), home i*SPACING m
# East of 47.397742, 8.545594, 488 m; each in /sitl/i<k> (its eeprom.bin and log). Runs until
# stopped; SITL exits with its parent, this shell. UNTESTED here (no Docker on the build machine).
set -eu
n="${1:-3}"; spacing="${2:-3}"
i=0
while [ "$i" -lt "$n" ]; do
  mkdir -p "/sitl/i$i"
  lon=$(awk -v i="$i" -v s="$spacing" 'BEGIN { printf "%.9f", 8.545594 + i * s / (111320 * cos(47.397742 * atan2(0, -1) / 180)) }')
  (cd "/sitl/i$i" && exec arducopter --model quad --speedup 1 --defaults /etc/ardupilot/copter.parm -I"$i" \
      --home "47.397742,$lon,488,0" --sysid $((i + 1)) --serial2 none:2 >arducopter.log 2>&1) &
  i=$((i + 1))
done
trap 'kill $(jobs -p) 2>/dev/null; exit 0' INT TERM
wait
