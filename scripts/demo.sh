#!/usr/bin/env bash
# The main job: a WatchPose collection session on the simulator.
#   1. object calibration, scripted on the simulator (reference points triangulated in the MCS);
#   2. a guided operator collects around the pump following the live view's hint
#      (nested-ArUco Nestmarker, shells 0.5/1/2 m, lambda 0.2, rho 0.5), see configs/demo.toml;
#   3. the coverage picture of the virtual balls.
# Output: runs/demo-DATE/ (or the folder given as $1): (dataset/, object_calibration.json, coverage.png, coverage.json, summary.json)
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
out="${1:-runs/demo-$(date +%Y%m%d-%H%M%S)}"
frames="${DEMO_FRAMES:-3000}"
mkdir -p "$out"
wp=.venv/bin/watchpose
echo "== 1/3 object calibration on the simulator"
$wp --log-level warning calibrate-object --from-sim pump-plinth --tracker aruco \
  --output "$out/object_calibration.json"
echo "== 2/3 collection: guided operator, $frames frames"
$wp collect --config configs/demo.toml --out "$out/dataset" --max-frames "$frames" \
  --set collect.object_calibration="$out/object_calibration.json" \
  --summary-json "$out/summary.json"
echo "== 3/3 coverage picture"
$wp coverage "$out/dataset" --out "$out/coverage.png" --json "$out/coverage.json"
echo "dataset: $out/dataset   coverage picture: $out/coverage.png"
