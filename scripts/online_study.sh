#!/usr/bin/env bash
# What the online loop buys (issue #18): a forecaster trained on highway drives meets urban
# drives, one 30 s drive after another. With the loop, each drive is forecast by the registry's
# live version, its pseudo-labels (10 s parts) join the dataset and the trainer runs one round
# (`ppt models watch`: finetune on the new parts and replayed ones, gate on the newest part);
# without, the highway model forecasts every drive. Each drive's end-to-end minADE6/minFDE6
# against its ground truth (as `ppt run` prints it) goes to a CSV, over 3 seeds.
# Usage: scripts/online_study.sh [WORK_DIR] [DRIVES] (default: a temporary folder, 6 drives).
set -euo pipefail
cd "$(dirname "$0")/.."
PPT=${PPT:-target/release/ppt}
[ -x "$PPT" ] || cargo build --release --bin ppt
WORK=${1:-$(mktemp -d)}
DRIVES=${2:-6}
mkdir -p "$WORK"
quiet() { "$@" > /dev/null 2>&1; }
# The starting model: pseudo-labels of two highway drives, nothing urban.
if [ ! -f "$WORK/init/model.safetensors" ]; then
  data=()
  for seed in 21 22; do
    quiet "$PPT" sim --scenario highway --seconds 60 --seed $seed --detectors lidar_good \
      --default-detector lidar_good --out "$WORK/hw$seed.bag"
    quiet "$PPT" run "$WORK/hw$seed.bag" --out "$WORK/hw$seed" --detector lidar_good --model cv
    data+=("$WORK/hw$seed/dataset")
  done
  quiet "$PPT" train --data "${data[@]}" --epochs 10 --stride 2 --seed 0 --out "$WORK/init"
fi
# The end-to-end minADE6 and minFDE6 of all classes from `ppt run`'s report.
score() { awk '$1 == "all" && NF == 9 { print $6 "," $8 }'; }
csv="$WORK/online.csv"
echo "seed,drive,loop_min_ade,loop_min_fde,static_min_ade,static_min_fde,live_version" > "$csv"
for seed in 1 2 3; do
  reg="$WORK/s$seed/models"; ds="$WORK/s$seed/dataset"
  rm -rf "$WORK/s$seed"; mkdir -p "$ds"
  quiet "$PPT" models init "$reg" --model "$WORK/init"
  for k in $(seq 1 "$DRIVES"); do
    bag="$WORK/s$seed/drive$k.bag"
    quiet "$PPT" sim --scenario urban --seconds 30 --seed $((1000 * seed + k)) \
      --detectors lidar_good --default-detector lidar_good --out "$bag"
    live=$(cat "$reg/current")
    loop=$("$PPT" run "$bag" --out "$WORK/s$seed/loop$k" --model "$reg" --detector lidar_good \
      --shard-seconds 10 2>/dev/null | score)
    static=$("$PPT" run "$bag" --out "$WORK/s$seed/static$k" --model "$WORK/init" \
      --detector lidar_good 2>/dev/null | score)
    echo "$seed,$k,$loop,$static,$live" >> "$csv"
    # The drive's parts join the live dataset; the trainer runs one round on them.
    cp -r "$WORK/s$seed/loop$k/dataset/." "$ds/"
    quiet "$PPT" models watch --rounds 1 -p dataset:="$ds" -p models:="$reg" -p every_parts:=3 \
      -p epochs:=3 -p poll_s:=0.1 -p nice:=0 -p idle_class:=false
  done
done
cat "$csv"
awk -F, 'NR > 1 { la[$2] += $3; sa[$2] += $5; lf[$2] += $4; sf[$2] += $6; n[$2]++ }
  END { print "drive  minADE6 loop  static   minFDE6 loop  static";
        for (k = 1; k in n; k++) printf "%5d  %12.3f  %6.3f  %12.3f  %6.3f\n", k, la[k]/n[k], sa[k]/n[k], lf[k]/n[k], sf[k]/n[k] }' "$csv"
