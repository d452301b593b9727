#!/usr/bin/env bash
# A complete live trial on this machine: builds the stations, then for each scenario starts the
# slave and the master as separate processes talking over Zenoh in peer mode on loopback (the
# slave listens on tcp/127.0.0.1:7447, the master on 7448 and connects to it; no router), with
# the scenario's network profile injected on each receiving side, both recording every period
# to MCAP, and prints both stations' summaries and the trial's tracking metrics computed from
# the two recordings.
#
#   bash deploy/live-trial.sh [SCENARIO.toml ...] [station options, e.g. --compensation none]
#
# Default: the EHTS forceps grasping the soft object, then the hard one
# (deploy/scenarios/forceps-soft.toml, forceps-hard.toml: 50 ms one way, ±5 ms, 1 % loss, 10 s
# each) with CDOB delay compensation. Recordings go to recordings/<trial>/.
set -euo pipefail
cd "$(dirname "$0")/.."
scenarios=()
options=()
for a in "$@"; do
  case "$a" in
    *.toml) scenarios+=("$a") ;;
    *) options+=("$a") ;;
  esac
done
[ ${#scenarios[@]} -gt 0 ] || scenarios=(deploy/scenarios/forceps-soft.toml deploy/scenarios/forceps-hard.toml)
case " ${options[*]-} " in
  *" --compensation "*) ;;
  *) options+=(--compensation cdob) ;;
esac
echo "building the stations and telehaptic-sim (release) ..." >&2
cargo build --release --quiet -p station -p sim-cli --bin telehaptic-sim \
  --bin slave-station --bin master-station
slave_out=$(mktemp)
cleanup() { [ -n "${slave_pid:-}" ] && kill "$slave_pid" 2>/dev/null || true; rm -f "$slave_out"; }
trap cleanup EXIT
for scenario in "${scenarios[@]}"; do
  seconds=$(sed -n 's/^seconds *= *\([0-9.]*\).*/\1/p' "$scenario" | head -n 1)
  seconds="${seconds:-10}"
  trial="live-$(basename "$scenario" .toml)-$(date +%Y%m%d-%H%M%S)"
  dir="recordings/$trial"
  echo >&2
  echo "=== trial $trial: $scenario, ${seconds} s, ${options[*]}; the slave starts first" >&2
  # The slave runs one second longer so that it outlives the master's trial.
  ./target/release/slave-station --scenario "$scenario" --trial "$trial" --record-dir "$dir" \
    --seconds "$(awk -v s="$seconds" 'BEGIN { print s + 1 }')" "${options[@]}" >"$slave_out" 2>&1 &
  slave_pid=$!
  sleep 0.5
  ./target/release/master-station --scenario "$scenario" --trial "$trial" --record-dir "$dir" \
    --seconds "$seconds" "${options[@]}"
  wait "$slave_pid"
  slave_pid=
  # The slave's summary (its log lines are in the recording's events too).
  sed -n '/^slave station/,$p' "$slave_out"
  ./target/release/telehaptic-sim live-metrics \
    --master "$(ls "$dir"/*-master-*.mcap)" --slave "$(ls "$dir"/*-slave-*.mcap)"
  echo "virtual-time twin of this scenario (telehaptic-sim run --scenario $scenario):"
  for method in none cdob; do
    ./target/release/telehaptic-sim run --scenario "$scenario" --compensation "$method" \
      | sed -n "s/^  position RMS error, aligned */  $method: aligned RMS error /p"
  done
  echo "recordings: $dir (telehaptic-record info|export --csv FILE)"
done
