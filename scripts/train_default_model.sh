#!/usr/bin/env bash
# Trains the forecaster shipped as `ppt run`'s and `ppt node forecaster`'s default model
# (models/forecaster_small) on pseudo-labels of simulated drives only, data the project may
# redistribute, and writes its held-out metrics beside it. Deterministic: the same binary gives
# the same files. Usage: scripts/train_default_model.sh [WORK_DIR] (default: a temporary one).
set -euo pipefail
cd "$(dirname "$0")/.."
PPT=${PPT:-target/release/ppt}
[ -x "$PPT" ] || cargo build --release --bin ppt
WORK=${1:-$(mktemp -d)}
OUT=models/forecaster_small
mkdir -p "$WORK"
data=()
# Pseudo-labels: the tracker over two simulated detectors (diverse sources), three scenarios.
for scenario in highway intersection urban; do
  for seed in 11 12; do
    for det in lidar_good lidar_medium; do
      name=$scenario-$seed-$det
      if [ ! -d "$WORK/$name/dataset" ]; then
        rm -rf "$WORK/$name.bag" "$WORK/$name"
        "$PPT" sim --scenario $scenario --seconds 60 --seed $seed --detectors $det \
          --default-detector $det --out "$WORK/$name.bag" > /dev/null
        "$PPT" run "$WORK/$name.bag" --out "$WORK/$name" --detector $det --model cv --shard-seconds 3600 > /dev/null
      fi
      data+=("$WORK/$name/dataset")
    done
  done
done
rm -rf "$OUT.new"
"$PPT" train --data "${data[@]}" --size small --epochs 20 --stride 2 --seed 0 --out "$OUT.new"
# Held out: a drive of another seed, tracked on lidar_good (scripts/check in the test suite
# regenerates it and compares).
rm -rf "$WORK/heldout.bag"
"$PPT" sim --scenario intersection --seconds 30 --seed 99 --detectors lidar_good \
  --default-detector lidar_good --out "$WORK/heldout.bag" > /dev/null
rm -rf "$WORK/heldout"
"$PPT" run "$WORK/heldout.bag" --out "$WORK/heldout" --detector lidar_good --model cv --shard-seconds 3600 > /dev/null
"$PPT" eval forecast --model "$OUT.new" --data "$WORK"/heldout/dataset --json "$OUT.new/metrics.json"
"$PPT" eval forecast --model cv --data "$WORK"/heldout/dataset --json "$OUT.new/metrics_cv.json"
rm -f "$OUT.new/curves.png"
rm -rf "$OUT" && mv "$OUT.new" "$OUT"
echo "wrote $OUT"
