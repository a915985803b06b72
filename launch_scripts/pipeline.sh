#!/usr/bin/env bash
# Starts the four ppt pipeline nodes (detections -> tracker -> forecaster -> recorder) as
# separate processes and stops them cleanly on Ctrl-C/SIGTERM (SIGTERM to each node, which logs
# its final diagnostics and finishes its outputs: the recorder commits its open shard; then
# waits for them).
#
#   launch_scripts/pipeline.sh [--params FILE] [--bag BAG [--rate R]] [--dataset DIR]
#                              [--model DIR] [--record DIR]
#
# --dataset: the recorder's shard folder (default: the params file's). --model: forecaster
# model folder (default: constant velocity). --record: also `ppt node echo` /tracks and
# /predictions into a bag. With --bag, `ppt play BAG --clock` feeds the pipeline and the script
# ends when playback has finished and the last frames went through. Discovery stays on this
# host unless ROS_AUTOMATIC_DISCOVERY_RANGE is set. For tests, run it under scripts/netns.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
PPT="${PPT:-ppt}"
params="$here/params.yaml"
bag=""
rate=1
record=""
dataset=""
model=""
while [ "$#" -gt 0 ]; do
    case "$1" in
        --params) params="$2"; shift 2 ;;
        --bag) bag="$2"; shift 2 ;;
        --rate) rate="$2"; shift 2 ;;
        --record) record="$2"; shift 2 ;;
        --dataset) dataset="$2"; shift 2 ;;
        --model) model="$2"; shift 2 ;;
        -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
        *) echo "unknown argument $1" >&2; exit 2 ;;
    esac
done
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"

pids=()
stop() {
    trap - INT TERM
    for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
    for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
}
trap 'stop; exit 130' INT
trap 'stop; exit 143' TERM

# Downstream first, so every node's subscribers exist when it starts publishing.
echo_pid=""
if [ -n "$record" ]; then
    "$PPT" node echo --ros-args --params-file "$params" -p output:="$record" \
        -p 'topics:=[/tracks, /predictions]' \
        -p 'types:=[autoware_perception_msgs/msg/TrackedObjects, autoware_perception_msgs/msg/PredictedObjects]' \
        ${bag:+-p idle_timeout_s:=3.0} &
    echo_pid=$!
    pids+=("$echo_pid")
fi
"$PPT" node recorder --ros-args --params-file "$params" ${dataset:+-p output:="$dataset"} &
pids+=("$!")
"$PPT" node forecaster --ros-args --params-file "$params" ${model:+-p model:="$model"} &
pids+=("$!")
"$PPT" node tracker --ros-args --params-file "$params" &
pids+=("$!")
"$PPT" node detections --ros-args --params-file "$params" &
pids+=("$!")

if [ -n "$bag" ]; then
    "$PPT" play "$bag" --clock --rate "$rate" --topics /tf,/detections \
        --wait-subscribers 1 --start-delay 2 &
    player=$!
    wait "$player"
    if [ -n "$echo_pid" ]; then
        wait "$echo_pid" || true
    else
        sleep 2 # let the last frames through the pipeline
    fi
    stop
else
    wait
fi
