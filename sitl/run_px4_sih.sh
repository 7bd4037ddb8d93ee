#!/usr/bin/env bash
# Fly the formation on N PX4 SITL instances (SIH quadx, headless), homes SPACING m apart East,
# with PX4 v1.16 or newer (built with `make px4_sitl sihsim_quadx`, or just `make px4_sitl`).
#
#   PX4_DIR=~/PX4-Autopilot sitl/run_px4_sih.sh [N] [config] [SPACING]
#
# N defaults to 3, config to sitl/px4_sitl_3.toml (its vehicles must match N), SPACING to 3.
# Instance i runs as `PX4_SIM_MODEL=sihsim_quadx build/px4_sitl_default/bin/px4 -i i` in its own
# working directory, MAV_SYS_ID i+1, sending its offboard link to 127.0.0.1:14540+i. Only the
# processes this script started are stopped when it exits (never `pkill px4`).
# PX4_SIM_SPEED_FACTOR=K (PX4's own variable, passed on to every instance) runs SIH K times real
# time and flies on the vehicles' clock (`--clock vehicle`): 0.5 where the cores are few.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
count="${1:-3}"
config="${2:-$here/px4_sitl_3.toml}"
spacing="${3:-3}"
px4_dir="${PX4_DIR:?set PX4_DIR to your PX4-Autopilot checkout}"
build="$px4_dir/build/px4_sitl_default"
[ -x "$build/bin/px4" ] || { echo "run_px4_sih.sh: $build/bin/px4 missing: run 'make px4_sitl' in $px4_dir" >&2; exit 2; }

speed="${PX4_SIM_SPEED_FACTOR:-1}"
awk -v k="$speed" 'BEGIN { exit !(k ~ /^[0-9]*\.?[0-9]+$/ && k > 0) }' \
  || { echo "run_px4_sih.sh: PX4_SIM_SPEED_FACTOR must be a positive number, got '$speed'" >&2; exit 2; }
ftf-offboard check "$config" >/dev/null
work="$(mktemp -d -t ftf-px4.XXXXXX)"
pids=()
stop() { for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done; wait || true; }
trap stop EXIT
for ((i = 0; i < count; i++)); do
  mkdir -p "$work/i$i"
  lon=$(python3 -c "import math; print('%.9f' % (8.545594 + $i * $spacing / (111320 * math.cos(math.radians(47.397742)))))")
  (cd "$work/i$i" && exec env PX4_SIM_MODEL=sihsim_quadx PX4_HOME_LAT=47.397742 PX4_HOME_LON="$lon" \
      "$build/bin/px4" -i "$i" -d "$build/etc" >out.log 2>&1 </dev/null) &
  pids+=("$!")
done
echo "run_px4_sih.sh: $count instances booting, logs in $work/i*/out.log" >&2
if [ "$speed" = 1 ]; then
  sleep 10                          # boot, EKF origin and GPS fix
  ftf-offboard fly "$config"
else                                # PX4 (SIH) K times real time: fly on the vehicles' clock
  sleep "$(awk -v k="$speed" 'BEGIN { print 10 / k }')"
  ftf-offboard fly "$config" --clock vehicle
fi
