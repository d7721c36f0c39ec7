#!/usr/bin/env bash
# Safe-mode study: robot 2's controller paused 1.5 s at rest (t=5) and mid-move (t=1.5).
set -u
B=${B:-./target/release/cotransport}
out=${OUT:-runs/study}/safe
mkdir -p $out
for mode in ${MODES:-hold-squeeze hold-command hold damping zero}; do
  sed "s/^\[trajectory\]/[safety]\nmode = \"$mode\"\n\n[trajectory]/" scenarios/paper-trapezoid.toml > $out/sc-$mode.toml
  for case in ${CASES:-rest:5 move:1.5}; do
    name=${case%%:*}; at=${case##*:}
    rm -rf $out/$mode-$name
    $B run $out/sc-$mode.toml --fault stall:robot=2,at=$at,for=${FOR:-1.5} --out $out/$mode-$name --quiet > $out/$mode-$name.log 2>&1
    echo "$mode $name exit $?"
  done
done
