#!/usr/bin/env bash
# Outage study (issue 11): robot 2's controller paused 0.3/1.5/5 s or killed and restarted after 2 s, at rest (t=4.5) and mid-move (t=1.5).
B=${B:-./target/release/cotransport}
out=${OUT:-runs/study}/outage; mkdir -p $out
for case in "pause0.3:stall:robot=2,at=AT,for=0.3" "pause1.5:stall:robot=2,at=AT,for=1.5" "pause5:stall:robot=2,at=AT,for=5" "kill2:kill:robot=2,at=AT --restart-backoff 2"; do
  name=${case%%:*}; spec=${case#*:}
  for w in rest:4.5 move:1.5; do
    wn=${w%%:*}; at=${w##*:}
    s=${spec//AT/$at}
    rm -rf $out/$name-$wn
    $B run --fault $s --out $out/$name-$wn --quiet $EXTRA > $out/$name-$wn.log 2>&1; echo "$name $wn exit $?"
  done
done
