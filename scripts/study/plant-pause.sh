#!/usr/bin/env bash
# Pause the plant process 80 ms at ~2 s into the run (mid-move), with each overrun policy.
B=${B:-./target/release/cotransport}
out=${OUT:-runs/study}/plantpause; mkdir -p $out
for pol in ${POLS:-delay catch-up}; do
  rm -rf $out/$pol
  $B run $EXTRA --overrun $pol --out $out/$pol --quiet --domain pp-$pol > $out/$pol.log 2>&1 &
  L=$!
  while [ ! -f $out/$pol/processes/epoch ]; do sleep 0.05; done
  sleep 2.3   # epoch is written before 200 ms of warm-up
  P=$(pgrep -f "cotransport plant .*--domain pp-$pol")
  kill -STOP $P; sleep ${PAUSE:-0.08}; kill -CONT $P
  wait $L; echo "$pol exit $?"
done
