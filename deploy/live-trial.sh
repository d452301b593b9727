#!/usr/bin/env bash
# A complete live trial on this machine: builds the stations, starts the slave and the master
# as separate processes talking over Zenoh in peer mode on loopback (slave listens on
# tcp/127.0.0.1:7447, master on 7448 and connects to it; no router), runs the scenario with its
# injected network profile on each receiving side, and prints both stations' summaries.
#
#   bash deploy/live-trial.sh [SCENARIO] [extra station options, e.g. --compensation cdob]
#
# SCENARIO defaults to deploy/scenarios/forceps-soft.toml (50 ms one way, ±5 ms, 1 % loss).
set -euo pipefail
cd "$(dirname "$0")/.."
scenario="${1:-deploy/scenarios/forceps-soft.toml}"
shift || true
echo "building the stations (release) ..." >&2
cargo build --release --quiet -p slave-station -p master-station
seconds=$(sed -n 's/^seconds *= *\([0-9.]*\).*/\1/p' "$scenario" | head -n 1)
seconds="${seconds:-10}"
trial="live-$(date +%Y%m%d-%H%M%S)"
slave_out=$(mktemp)
cleanup() { [ -n "${slave_pid:-}" ] && kill "$slave_pid" 2>/dev/null || true; rm -f "$slave_out"; }
trap cleanup EXIT
echo "trial $trial: $scenario, ${seconds} s; the slave starts first" >&2
# The slave runs one second longer so that it outlives the master's trial.
./target/release/slave-station --scenario "$scenario" --trial "$trial" \
  --seconds "$(awk -v s="$seconds" 'BEGIN { print s + 1 }')" "$@" >"$slave_out" 2>&1 &
slave_pid=$!
sleep 0.5
./target/release/master-station --scenario "$scenario" --trial "$trial" --seconds "$seconds" "$@"
wait "$slave_pid"
slave_pid=
cat "$slave_out"
