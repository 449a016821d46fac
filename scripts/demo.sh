#!/usr/bin/env bash
# The main job: a collection session on the simulator (guided operator, nested ArUco
# Nestmarker), writing a dataset and its coverage picture to runs/demo/.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
out="${1:-runs/demo}"
.venv/bin/watchpose collect --camera sim --scene pump-room --trajectory guided \
  --tracker aruco --sink dataset --out "$out" --max-frames "${DEMO_FRAMES:-600}"
.venv/bin/watchpose coverage "$out" --png "$out/coverage.png"
echo "dataset: $out   coverage picture: $out/coverage.png"
