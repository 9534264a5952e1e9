#!/usr/bin/env bash
# Did a change leave the results alone? Runs the same small set of commands with two salon
# binaries (before and after the change) and compares what they wrote, file by file.
#
#   tools/check/same_outputs.sh OLD_SALON NEW_SALON OUT_DIR
#
# The set: `salon demo --laps 1`, `salon drive` (30 s), `salon sim` (20 s) then `salon replay` of
# it, `salon replay` of the real Husky MCAP, and a small `salon bench nav` (seed 1, 2 laps, both
# rivals trained on 2 worlds × 60 s, cached under OUT_DIR/cache). Summaries differ in their
# wall-clock figures; maps.mcap files are compared layer by layer with
# tools/check/gridmap_layers.py (needs `pip install mcap mcap-ros2-support`).
set -uo pipefail
OLD=$1; NEW=$2; OUT=$3
HERE="$(cd "$(dirname "$0")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
run_set() {
  local salon=$1 out=$2
  rm -rf "$out"; mkdir -p "$out"
  cd "$REPO"
  "$salon" demo --laps 1 --out "$out/demo" > "$out/demo.log" 2>&1
  "$salon" drive --world offroad --seed 1 --duration 30 --out "$out/drive" > "$out/drive.log" 2>&1
  "$salon" sim --world offroad --seed 1 --duration 20 --out "$out/sim" > "$out/sim.log" 2>&1
  "$salon" replay --bag "$out/sim/recording.mcap" --profile profiles/atv.toml --out "$out/replay" --quiet > "$out/replay.log" 2>&1
  "$salon" replay --bag ../shared/data/real/rosbag2_mcap_converted/husky_outdoor_gps_test1 \
      --profile profiles/husky.toml --out "$out/husky" --quiet > "$out/husky.log" 2>&1
  "$salon" bench nav --seeds 1 --laps 2 --r-max 0.2 --offline-worlds 2 --offline-seconds 60 \
      --cache "$OUT/cache" --out "$out/nav" > "$out/nav.log" 2>&1
}
run_set "$OLD" "$OUT/old"
run_set "$NEW" "$OUT/new"
cd "$OUT/old"
status=0
for f in $(find . -type f ! -name '*.log' | sort); do
  if [ ! -f "$OUT/new/$f" ]; then echo "only before: $f"; status=1
  elif ! cmp -s "$f" "$OUT/new/$f"; then
    case "$f" in
      *maps.mcap) python3 "$HERE/gridmap_layers.py" "$f" "$OUT/new/$f" || status=1 ;;
      *summary.md) echo "differs: $f"; diff "$f" "$OUT/new/$f" | grep '^[<>]' ;;
      *) echo "DIFFERS: $f"; status=1 ;;
    esac
  fi
done
cd "$OUT/new"; for f in $(find . -type f ! -name '*.log' | sort); do [ -f "$OUT/old/$f" ] || echo "only after: $f"; done
exit $status
