#!/usr/bin/env bash
# Starts the ppt pipeline nodes (detections -> tracker -> echo recorder) as separate
# processes and stops them cleanly on Ctrl-C/SIGTERM (SIGTERM to each node, which logs its
# final diagnostics and closes its outputs, then waits for them).
#
#   launch_scripts/pipeline.sh [--params FILE] [--bag BAG [--rate R]] [--record DIR]
#
# With --bag, `ppt play BAG --clock` feeds the pipeline and the script ends when playback has
# finished and the recorder went idle. Discovery stays on this host unless
# ROS_AUTOMATIC_DISCOVERY_RANGE is set. For tests, run it under scripts/netns.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
PPT="${PPT:-ppt}"
params="$here/params.yaml"
bag=""
rate=1
record=""
while [ "$#" -gt 0 ]; do
    case "$1" in
        --params) params="$2"; shift 2 ;;
        --bag) bag="$2"; shift 2 ;;
        --rate) rate="$2"; shift 2 ;;
        --record) record="$2"; shift 2 ;;
        -h|--help) sed -n '2,11p' "$0"; exit 0 ;;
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

if [ -n "$record" ]; then
    "$PPT" node echo --ros-args --params-file "$params" -p output:="$record" \
        ${bag:+-p idle_timeout_s:=3.0} &
    recorder=$!
    pids+=("$recorder")
fi
"$PPT" node tracker --ros-args --params-file "$params" &
pids+=("$!")
"$PPT" node detections --ros-args --params-file "$params" &
pids+=("$!")

if [ -n "$bag" ]; then
    "$PPT" play "$bag" --clock --rate "$rate" --topics /tf,/detections \
        --wait-subscribers 1 --start-delay 2 &
    player=$!
    wait "$player"
    if [ -n "$record" ]; then wait "$recorder" || true; fi
    stop
else
    wait
fi
