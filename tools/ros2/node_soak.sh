#!/usr/bin/env bash
# A `salon node` soak on loopback: the node, the recording played PASSES times by
# `salon replay --publish --loop`, and the node's resident memory sampled every 10 s.
#
#   tools/ros2/node_soak.sh SALON PROFILE RECORDING PASSES OUT [DOMAIN]
#
# OUT gets node/ (maps.mcap, summary.md), node.err (the rate lines, one a minute), play.out and
# rss.csv (t_s, rss_mb); then `python3 tools/ros2/memory_curve.py OUT/rss.csv --png ...`.
# Needs a salon built with --features ros2 and `sysctl -w net.core.rmem_max=16777216`.
set -euo pipefail
salon=$1; profile=$2; recording=$3; passes=$4; out=$5; domain=${6:-151}
mkdir -p "$out"
rm -rf "$out/node"
"$salon" node --profile "$profile" --domain "$domain" --until-idle 15 --report-every 60 --out "$out/node" \
  > "$out/node.out" 2> "$out/node.err" &
node=$!
sleep 3
echo "t_s,rss_mb" > "$out/rss.csv"
(
  start=$(date +%s)
  while kill -0 "$node" 2> /dev/null; do
    kb=$(awk '/VmRSS/ {print $2}' "/proc/$node/status" 2> /dev/null || true)
    [ -n "$kb" ] && echo "$(( $(date +%s) - start )),$(( kb / 1024 ))" >> "$out/rss.csv"
    sleep 10
  done
) &
"$salon" replay --publish --bag "$recording" --domain "$domain" --loop "$passes" > "$out/play.out" 2> "$out/play.err"
wait "$node"
