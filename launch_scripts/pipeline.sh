#!/usr/bin/env bash
# Starts the four ppt pipeline nodes (detections -> tracker -> forecaster -> recorder) as
# separate processes and stops them cleanly on Ctrl-C/SIGTERM: `ppt launch`, which starts them
# from the pipeline's one launch description (see `ppt launch --help`).
#
#   launch_scripts/pipeline.sh [--params FILE] [--bag BAG [--rate R]] [--dataset DIR]
#                              [--model DIR] [--record DIR] [--param NODE.NAME:=VALUE ...]
#
# --params defaults to the params.yaml beside this script. Discovery stays on this host unless
# ROS_AUTOMATIC_DISCOVERY_RANGE is set. For tests, run it under scripts/netns.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
PPT="${PPT:-ppt}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
case " $* " in
    *" --params "*) exec "$PPT" launch "$@" ;;
    *) exec "$PPT" launch --params "$here/params.yaml" "$@" ;;
esac
