#!/usr/bin/env bash
# Tracking quality on simulated drives, scored against the ground truth the ego's sensor could
# see (ppt eval tracking's default on `ppt sim` bags, /ground_truth/visibility):
#
#   for each detector profile x seed x scenario:
#     ppt sim --detectors P --default-detector P   (P's detections on /detections)
#     ppt track BAG --out TRACKS --detector P  [$TRACK_ARGS]
#     ppt eval tracking --gt BAG --tracks TRACKS
#
# and one table row per run plus a mean per (profile, scenario): car MOTA, car IDS as % of the
# visible car GT tracks, and tracker identities per visible ground-truth agent (all classes).
#
# Environment (all optional):
#   PPT        ppt binary (default target/debug/ppt, else target/release/ppt)
#   OUT        work folder (default out/sim_tracking_table; bags and tracks are kept there)
#   PROFILES   detector profiles (default: every profiles/detectors/*.toml)
#   SEEDS      seeds (default "1 2 3")
#   SCENARIOS  scenarios (default "highway intersection urban")
#   SIM_SECONDS simulated seconds per drive (default 30)
#   AGENTS     agents per world (default: each scenario's own)
#   TRACK_ARGS extra arguments of `ppt track` (e.g. "--config configs/tracker/x.toml")
#   JOBS       runs in parallel (default 2)
set -euo pipefail
cd "$(dirname "$0")/.."

PPT=${PPT:-}
if [[ -z $PPT ]]; then
    if [[ -x target/debug/ppt ]]; then PPT=target/debug/ppt; else PPT=target/release/ppt; fi
fi
OUT=${OUT:-out/sim_tracking_table}
PROFILES=${PROFILES:-$(ls profiles/detectors/*.toml | xargs -n1 basename | sed 's/\.toml$//' | tr '\n' ' ')}
SEEDS=${SEEDS:-1 2 3}
SCENARIOS=${SCENARIOS:-highway intersection urban}
SECONDS_=${SIM_SECONDS:-30}
AGENTS=${AGENTS:-}
TRACK_ARGS=${TRACK_ARGS:-}
JOBS=${JOBS:-2}
mkdir -p "$OUT"

one() {
    set -e
    local p=$1 seed=$2 sc=$3
    local name="${p}_${sc}_s${seed}"
    local bag="$OUT/$name/sim" tracks="$OUT/$name/tracks"
    rm -rf "$OUT/$name"
    mkdir -p "$OUT/$name"
    local agents=()
    [[ -n $AGENTS ]] && agents=(--agents "$AGENTS")
    "$PPT" sim --scenario "$sc" --seed "$seed" --seconds "$SECONDS_" "${agents[@]}" \
        --detectors "$p" --default-detector "$p" --out "$bag" >"$OUT/$name/sim.log"
    # shellcheck disable=SC2086
    "$PPT" track "$bag" --out "$tracks" --detector "$p" $TRACK_ARGS >"$OUT/$name/track.log"
    "$PPT" eval tracking --gt "$bag" --tracks "$tracks" --json "$OUT/$name/eval.json" \
        >"$OUT/$name/eval.txt"
}
export -f one
export PPT OUT SECONDS_ AGENTS TRACK_ARGS

for p in $PROFILES; do for seed in $SEEDS; do for sc in $SCENARIOS; do
    echo "$p $seed $sc"
done; done; done | xargs -P "$JOBS" -L 1 bash -c 'one "$@" || echo "FAILED: $*" >&2' _

python3 - "$OUT" $PROFILES -- $SEEDS -- $SCENARIOS <<'EOF'
import json, re, sys
from collections import defaultdict
out, rest = sys.argv[1], sys.argv[2:]
i = rest.index('--'); profiles = rest[:i]; rest = rest[i + 1:]
i = rest.index('--'); seeds = rest[:i]; scenarios = rest[i + 1:]
ident = re.compile(r'(\w+) (\d+) tracks / (\d+) GT')
rows, agg = [], defaultdict(list)
print(f"{'profile':<16}{'scenario':<13}{'seed':>5}{'car MOTA':>10}{'car IDS':>9}{'IDS %GT':>9}"
      f"{'car GT':>8}{'tracks/GT':>11}{'all GT':>8}")
for p in profiles:
    for sc in scenarios:
        for seed in seeds:
            d = f"{out}/{p}_{sc}_s{seed}"
            try:
                v = json.load(open(f"{d}/eval.json"))
                text = open(f"{d}/eval.txt").read()
            except OSError:
                print(f"{p:<16}{sc:<13}{seed:>5}   (missing)")
                continue
            c = v['car']['clear']
            mota = 1 - (c['fn_'] + c['fp'] + c['id_switches']) / c['num_gt'] if c['num_gt'] else float('nan')
            counts = {m[0]: (int(m[1]), int(m[2])) for m in ident.findall(text)}
            car_gt = counts.get('car', (0, 0))[1]
            ids_pct = 100 * c['id_switches'] / car_gt if car_gt else float('nan')
            t_all, g_all = counts.get('all', (0, 0))
            per = t_all / g_all if g_all else float('nan')
            print(f"{p:<16}{sc:<13}{seed:>5}{mota:>10.3f}{c['id_switches']:>9}{ids_pct:>8.1f}%"
                  f"{car_gt:>8}{per:>11.2f}{g_all:>8}")
            agg[(p, sc)].append((mota, ids_pct, per))
            agg[(p, 'all')].append((mota, ids_pct, per))
print()
print(f"{'mean over seeds':<29}{'car MOTA':>10}{'IDS %GT':>9}{'tracks/GT':>11}")
for p in profiles:
    for sc in scenarios + ['all']:
        r = agg.get((p, sc))
        if not r:
            continue
        m = [sum(x[k] for x in r) / len(r) for k in range(3)]
        print(f"{p:<16}{sc:<13}{m[0]:>10.3f}{m[1]:>8.1f}%{m[2]:>11.2f}")
EOF
