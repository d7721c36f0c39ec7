#!/bin/bash
# Round trip per placement of the controllers (docs/DESIGN.md, "Real time"), one run each: plant on core 1.
# Usage: scripts/study/placement.sh (from the repository, after cargo build --release).
exe=${EXE:-target/release/cotransport}
for n in 3 8 16 32 64; do
 for cc in "1" "0,1" "0"; do
  $exe run --robots $n --duration 6 --controller-cores $cc --out /tmp/pl-$n-$cc --quiet
  python3 - $n $cc <<'PY'
import json,sys
n,cc=sys.argv[1],sys.argv[2]
s=json.load(open(f'/tmp/pl-{n}-{cc}/summary.json'));t=s['timing']
p=json.load(open(f'/tmp/pl-{n}-{cc}/processes/plant.json'))['plant']
print(f"n={n:>3} cores={cc:>4} rt p50 {t['round_trip_us']['p50']:7.1f} p99 {t['round_trip_us']['p99']:7.1f} p99.9 {t['round_trip_us']['p999']:7.1f} plant p50 {t['plant_compute_us']['p50']:6.1f} late {s['late_commands']} rtf {t.get('real_time_factor')}")
PY
 done
done
