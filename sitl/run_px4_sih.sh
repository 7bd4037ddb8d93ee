#!/usr/bin/env bash
# Fly the formation on N PX4 SITL instances (SIH quadx, headless) on PX4's default ports.
# Usage: PX4_DIR=~/PX4-Autopilot sitl/run_px4_sih.sh [N] [config]
#   N defaults to 3 and config to sitl/px4_sitl_3.toml (its vehicles must match N).
# Needs a PX4 tree with `make px4_sitl_sih` built. Note: sitl_multiple_run.sh first kills every
# running `px4` process on this machine.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
count="${1:-3}"
config="${2:-$here/px4_sitl_3.toml}"
px4_dir="${PX4_DIR:?set PX4_DIR to your PX4-Autopilot checkout}"

ftf-offboard check "$config" >/dev/null
(cd "$px4_dir" && ./Tools/simulation/sitl_multiple_run.sh "$count" sihsim_quadx px4_sitl_sih)
trap 'pkill -x px4 || true' EXIT   # PX4's own script leaves the instances running in background
sleep 10                            # boot, EKF origin and GPS fix
ftf-offboard fly "$config"
