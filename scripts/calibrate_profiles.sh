#!/usr/bin/env bash
# Refits the score calibration of every shipped detector profile (profiles/detectors/*.toml):
# the simulated detectors on three simulated drives (seed 100, kept apart from the seeds 1-3 the
# tracking table of scripts/sim_tracking_table.sh measures on), PointRCNN on the labelled KITTI
# train sequences. Usage: scripts/calibrate_profiles.sh [KITTI_DATA] (default ../shared/data/kitti).
set -euo pipefail
cd "$(dirname "$0")/.."
PPT=${PPT:-target/debug/ppt}
KITTI=${1:-../shared/data/kitti}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
bags=()
for scenario in highway intersection urban; do
    "$PPT" sim --scenario "$scenario" --seed 100 --seconds 30 --out "$work/sim_seed100_$scenario" >/dev/null
    bags+=("sim_seed100_$scenario")
done
list=$(IFS=,; echo "${bags[*]}")
root=$PWD
for profile in lidar_good lidar_medium camera_poor radar_noisy; do
    (cd "$work" && "$root/$PPT" calibrate --gt "$list" --detections-topic "/detections/$profile" \
        --out "$root/profiles/detectors/$profile.toml")
done
if [ -d "$KITTI/labels" ]; then
    "$PPT" calibrate --kitti "$KITTI" --out profiles/detectors/pointrcnn_kitti.toml
else
    echo "no KITTI labels at $KITTI: pointrcnn_kitti.toml left as it is" >&2
fi
