#!/usr/bin/env bash
# Live confirmation of evaluation cells: each chosen cell of a matrix runs as a live
# two-process trial on this machine (the slave and the master as separate processes over Zenoh
# in peer mode on loopback, the cell's network profile injected by each station on its
# receiving side), its tracking metrics are computed from the two recordings the way the
# virtual-time cells compute theirs (`telehaptic-sim live-metrics`), and a table of live beside
# virtual figures is appended to DIR/report.md (and DIR/live.csv).
#
#   bash deploy/live-confirm.sh [--relay] MATRIX.toml DIR TASK/PROFILE/METHOD/SEED ...
#
# DIR is a directory `telehaptic-sim eval --matrix MATRIX.toml --out DIR` wrote. Default cells:
# the soft grasp at 10 and 100 ms one way with none and cdob. Cells with a deadband run in
# virtual time only (the stations send every period) and are refused.
#
# --relay (root): each cell runs with the stations in the network namespaces of deploy/netem/
# and telehaptic-relay between them applying the cell's profile (written by `telehaptic-sim
# cell-scenario --relay-profile`); the stations inject nothing themselves, keep the cell's
# safety limits, and reach each other over TCP and the sealed UDP sample path through the relay.
set -euo pipefail
cd "$(dirname "$0")/.."
relay=0
if [ "${1:-}" = --relay ]; then relay=1; shift; fi
[ $# -ge 2 ] || { sed -n '2,19p' "$0" >&2; exit 2; }
matrix=$1
out=$2
shift 2
cells=("$@")
[ ${#cells[@]} -gt 0 ] || cells=(forceps-soft/C10/none/1 forceps-soft/C10/cdob/1 forceps-soft/C100/none/1 forceps-soft/C100/cdob/1)
[ -f "$out/cells.csv" ] || { echo "no $out/cells.csv: run telehaptic-sim eval --matrix $matrix --out $out first" >&2; exit 1; }
echo "building the stations and telehaptic-sim (release) ..." >&2
cargo build --release --quiet -p station -p sim-cli -p relay \
  --bin telehaptic-sim --bin slave-station --bin master-station --bin telehaptic-relay
work=$(mktemp -d)
export TH_PREFIX=thc
cleanup() {
  [ -n "${slave_pid:-}" ] && kill "$slave_pid" 2>/dev/null || true
  [ "$relay" = 1 ] && bash deploy/netem/down.sh >/dev/null 2>&1 || true
  rm -rf "$work"
}
trap cleanup EXIT
master_run=() slave_run=() master_cfg=() slave_cfg=()
if [ "$relay" = 1 ]; then
  # The addresses of deploy/netem/lib.sh; plaintext beyond loopback is declared isolated, as
  # these namespaces are. The relay as tests/tests/lossy_wan.rs runs it (its header says why).
  for role in master slave; do
    if [ $role = master ]; then
      zenoh='listen = ["tcp/10.77.1.2:7448"]\nconnect = ["tcp/10.77.1.1:7447"]'
    else
      zenoh='listen = ["tcp/10.77.2.2:7447"]'
    fi
    printf '[recording]\ndir = "%s"\n\n[operator]\nkey_file = "%s"\n\n[zenoh]\n%b\ninsecure_plaintext = true\n' \
      "$work/$role-recordings" "$work/operator.key" "$zenoh" >"$work/$role.toml"
  done
  master_run=(ip netns exec "$TH_PREFIX-master") slave_run=(ip netns exec "$TH_PREFIX-slave")
  master_cfg=(--config "$work/master.toml") slave_cfg=(--config "$work/slave.toml")
fi
live_csv="$out/live.csv"
echo "cell,position_rms_error_aligned_m,motion_amplitude_m,force_rms_error_n,force_rms_aligned_n,force_rms_normalised,peak_operator_force_n,master_missed_percent,slave_missed_percent" >"$live_csv"
n=0
for cell in "${cells[@]}"; do
  n=$((n + 1))
  scenario="$work/cell-$n.toml"
  if [ "$relay" = 1 ]; then
    ./target/release/telehaptic-sim cell-scenario --matrix "$matrix" --cell "$cell" \
      --relay-profile "$work/cell-$n-profile.toml" >"$scenario"
    bash deploy/netem/up.sh --profile "$work/cell-$n-profile.toml" --ports 7447 --mode relay \
      --relay "$PWD/target/release/telehaptic-relay" --relay-fifo 45 --relay-spin-us 0 \
      --relay-user root >&2
  else
    ./target/release/telehaptic-sim cell-scenario --matrix "$matrix" --cell "$cell" >"$scenario"
  fi
  seconds=$(sed -n 's/^seconds *= *\([0-9.]*\).*/\1/p' "$scenario" | head -n 1)
  trial="confirm-$n-$(date +%Y%m%d-%H%M%S)"
  dir="$work/$trial"
  echo "[$n/${#cells[@]}] $cell: live, ${seconds} s" >&2
  "${slave_run[@]}" ./target/release/slave-station "${slave_cfg[@]}" --scenario "$scenario" --trial "$trial" --record-dir "$dir" \
    --seconds "$(awk -v s="$seconds" 'BEGIN { print s + 1 }')" >"$work/slave.log" 2>&1 &
  slave_pid=$!
  sleep 0.5
  "${master_run[@]}" ./target/release/master-station "${master_cfg[@]}" --scenario "$scenario" --trial "$trial" --record-dir "$dir" \
    --seconds "$seconds" >"$work/master.log" 2>&1
  wait "$slave_pid"
  slave_pid=
  [ "$relay" = 1 ] && bash deploy/netem/down.sh >&2
  ./target/release/telehaptic-sim live-metrics --json \
    --master "$(ls "$dir"/*-master-*.mcap)" --slave "$(ls "$dir"/*-slave-*.mcap)" >"$work/metrics.json"
  # Each station's exit summary says what share of its deadlines it missed: on a loaded or
  # virtualised machine that, not the method, is what separates live from virtual figures.
  missed() { sed -n 's/^  deadlines .*missed (\([0-9.]*\) %)$/\1/p' "$1" | tail -n 1; }
  master_missed=$(missed "$work/master.log")
  slave_missed=$(missed "$work/slave.log")
  [ -n "$master_missed" ] && [ -n "$slave_missed" ] || { echo "no deadline summary in a station's log:" >&2; tail "$work"/*.log >&2; exit 1; }
  python3 - "$cell" "$work/metrics.json" "$master_missed" "$slave_missed" >>"$live_csv" <<'PY'
import json, sys
m = json.load(open(sys.argv[2]))
print(",".join([sys.argv[1]] + [str(m[k]) for k in (
    "aligned_rms_m", "amplitude_m", "force_rms_n", "force_rms_aligned_n",
    "force_rms_normalised", "peak_operator_force_n")] + sys.argv[3:5]))
PY
done
python3 - "$out" "$relay" <<'PY'
import csv, sys
out = sys.argv[1]
cells = {f"{r['task']}/{r['profile']}/{r['method']}/{r['seed']}": r
         for r in csv.DictReader(open(f"{out}/cells.csv"))}
relay = sys.argv[2] == "1"
where = ("in network namespaces through telehaptic-relay (`deploy/live-confirm.sh --relay`; the "
         "relay applying the cell's profile)") if relay else (
         "on loopback (`deploy/live-confirm.sh`; the profile injected by each station on its "
         "receiving side)")
rows = ["", "## Live confirmation", "",
        f"The same cells as live two-process trials {where}; metrics from the two "
        "recordings, after 1 s engaged. The last column is the share of 10 kHz deadlines each "
        "live loop missed: the virtual trial misses none, so where it is large the live figure "
        "measures the machine as much as the method.", "",
        "| cell | aligned position error: virtual / live | normalised force error: virtual / live | deadlines missed: master / slave |",
        "|---|---|---|---|"]
for r in csv.DictReader(open(f"{out}/live.csv")):
    v = cells.get(r["cell"])
    pct = lambda e, a: 100 * float(e) / max(float(a), 1e-12)
    live = f"{pct(r['position_rms_error_aligned_m'], r['motion_amplitude_m']):.1f} %"
    virt = f"{pct(v['position_rms_error_aligned_m'], v['motion_amplitude_m']):.1f} %" if v else "–"
    fv = f"{float(v['force_rms_error_normalised']):.2f}" if v else "–"
    rows.append(f"| {r['cell']} | {virt} / {live} | {fv} / {float(r['force_rms_normalised']):.2f} "
                f"| {float(r['master_missed_percent']):.1f} % / {float(r['slave_missed_percent']):.1f} % |")
with open(f"{out}/report.md", "a") as f:
    f.write("\n".join(rows) + "\n")
print("\n".join(rows))
PY
