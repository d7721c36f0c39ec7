#!/usr/bin/env bash
# Captures the live monitor's screen for the README: starts the paper's trapezoid through real
# processes, attaches `cotransport monitor` to it in a private tmux server (120×36), and writes
# the screen 3 s into the run to docs/monitor-capture.txt and the screen after the run's end to
# docs/monitor-capture-ended.txt. Usage: scripts/monitor-capture.sh [extra `run` options]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
exe=target/release/cotransport
domain="cap-$$"
socket="cotransport-capture-$$"
out=$(mktemp -d)
cleanup() {
    tmux -L "$socket" kill-server 2>/dev/null || true
    [ -n "${run_pid:-}" ] && kill "$run_pid" 2>/dev/null || true
    rm -rf "$out"
}
trap cleanup EXIT
"$exe" run --domain "$domain" --out "$out/run" --quiet "$@" >/dev/null &
run_pid=$!
for _ in $(seq 200); do [ -e "$out/run/run.json" ] && break; sleep 0.05; done
tmux -L "$socket" new-session -d -s mon -x 120 -y 36 "exec $exe monitor $domain --interval-ms 200"
sleep 3
mkdir -p docs
tmux -L "$socket" capture-pane -p -t mon > docs/monitor-capture.txt
wait "$run_pid"
run_pid=
sleep 1
tmux -L "$socket" capture-pane -p -t mon > docs/monitor-capture-ended.txt
tmux -L "$socket" send-keys -t mon q
echo "wrote docs/monitor-capture.txt and docs/monitor-capture-ended.txt"
