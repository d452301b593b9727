#!/usr/bin/env bash
# HTTP load against web-status while a live 10 kHz trial runs, against the same trial without
# load: does serving /api/stations at >= 1000 requests/s disturb the control loops?
#
#   bash deploy/web-load-bench.sh [SECONDS_OF_LOAD]    (default 30; needs `wrk`, Debian's)
#
# Runs two trials back to back, each a release slave and master over Zenoh on loopback (the
# default endpoints) with web-status watching: the first idle, the second with `wrk` (1 thread,
# 2 connections paced at 1 ms, deploy/web-load-bench.lua) on /api/stations for the load time.
# Prints the HTTP throughput and latency percentiles, both stations' loop lateness p99 in both
# trials, and whether the targets hold: >= 1000 req/s, HTTP p99 <= 10 ms, station p99 within
# 10 % (or 10 us, whichever is larger) of the idle trial's.
set -euo pipefail
cd "$(dirname "$0")/.."
load_s="${1:-30}"
command -v wrk >/dev/null || { echo "wrk is not installed (apt-get install wrk)" >&2; exit 1; }
echo "building the stations and web-status (release) ..." >&2
cargo build --release --quiet -p station -p web-status \
  --bin slave-station --bin master-station --bin web-status
bin=target/release
work=$(mktemp -d)
port=18080
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; rm -rf "$work"; }
trap cleanup EXIT
"$bin/web-status" --listen "127.0.0.1:$port" 2>"$work/web.log" &
pids+=($!)
seconds=$((load_s + 10))

trial() { # label, with-load(0/1)
  local label=$1 load=$2 name="bench-$1-$(date +%H%M%S)"
  "$bin/slave-station" --trial "$name" --seconds $((seconds + 1)) --no-record --json >"$work/$label-slave.json" 2>"$work/$label-slave.log" &
  local slave=$!
  "$bin/master-station" --trial "$name" --seconds "$seconds" --no-record --json >"$work/$label-master.json" 2>"$work/$label-master.log" &
  local master=$!
  sleep 5
  if [ "$load" = 1 ]; then
    echo "[$label] wrk on /api/stations for ${load_s} s ..." >&2
    wrk -t1 -c2 -d"${load_s}s" --latency -s deploy/web-load-bench.lua "http://127.0.0.1:$port/api/stations" >"$work/wrk.txt"
  else
    echo "[$label] idle for ${load_s} s ..." >&2
    sleep "$load_s"
  fi
  wait "$master" "$slave"
}
trial idle 0
trial load 1

python3 - "$work" <<'PY'
import json, re, sys
work = sys.argv[1]
def p99(label, role):
    return json.load(open(f"{work}/{label}-{role}.json"))["timing"]["lateness_p99_us"]
def ms(text):
    value, unit = re.match(r"([\d.]+)(us|ms|s)", text).groups()
    return float(value) * {"us": 1e-3, "ms": 1.0, "s": 1e3}[unit]
wrk = open(f"{work}/wrk.txt").read()
rps = float(re.search(r"Requests/sec:\s+([\d.]+)", wrk).group(1))
lat = {q: ms(v) for q, v in re.findall(r"^\s+(50|75|90|99)%\s+(\S+)", wrk, re.M)}
errors = re.search(r"Non-2xx or 3xx responses: (\d+)", wrk)
print(f"HTTP  /api/stations: {rps:.0f} req/s, latency p50 {lat['50']:.2f} ms, p90 {lat['90']:.2f} ms, "
      f"p99 {lat['99']:.2f} ms, non-2xx {errors.group(1) if errors else 0}")
ok = rps >= 1000 and lat["99"] <= 10 and not errors
for role in ("master", "slave"):
    idle, load = p99("idle", role), p99("load", role)
    allowed = max(0.10 * idle, 10.0)
    holds = load <= idle + allowed
    ok &= holds
    print(f"{role:6s} loop lateness p99: idle {idle:.1f} us, under load {load:.1f} us "
          f"(allowed up to {idle + allowed:.1f} us) {'ok' if holds else 'EXCEEDED'}")
print("targets (>= 1000 req/s, HTTP p99 <= 10 ms, loop p99 within 10 % / 10 us):", "met" if ok else "NOT met")
PY
