#!/usr/bin/env bash
# Recordings queries against a live 10 kHz trial: does an authenticated client hammering the
# recordings routes disturb the control loops? (issue 22: queries isolated from samples)
#
#   bash deploy/recordings-load-bench.sh [SECONDS_OF_LOAD] [default|open]
#
# (default 30 s; needs `wrk`). `default` runs web-status with its default limits, as deployed
# (per-client and all-clients rates, two downloads at a time); `open` lifts web-status's rate
# limits so that the load reaches the stations, whose own bounds (a queue, a query rate, a
# disk byte rate) are then what is measured.
#
# A short first trial leaves a finished recording in the slave's directory. Then three trials
# back to back, each a release slave and master over Zenoh on loopback (the default
# endpoints) with web-status watching and the stations serving their recordings:
#   idle      nothing but web-status's own subscriptions;
#   download  `wrk -t1 -c64` with the token on /api/recordings/<id>/download;
#   info      `wrk -t1 -c64` with the token on /api/recordings/<id>.
# Prints wrk's achieved rates, each station's loop lateness p99 and missed-deadline share in
# every trial, the safety transitions each station recorded, and whether the targets hold:
# no watchdog (or stale-data) hold at either station under load, and p99 and missed share
# within 10 % (or 10 us / 0.1 percentage points, whichever is larger) of the idle trial's.
set -euo pipefail
cd "$(dirname "$0")/.."
load_s="${1:-30}"
limits="${2:-default}"
command -v wrk >/dev/null || { echo "wrk is not installed (apt-get install wrk)" >&2; exit 1; }
python3 -c 'import mcap' 2>/dev/null || { echo "python3 -m pip install mcap" >&2; exit 1; }
echo "building the stations and web-status (release) ..." >&2
cargo build --release --quiet -p station -p web-status \
  --bin slave-station --bin master-station --bin web-status
bin=target/release
work=$(mktemp -d)
port=18081
token="recordings-load-bench-token-0123"
export TELEHAPTIC_OPERATOR_KEY="$work/operator.key"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; rm -rf "$work"; }
trap cleanup EXIT
mkdir -p "$work/slave-rec" "$work/master-rec"
echo "listen = \"127.0.0.1:$port\"" >"$work/web.toml"
case "$limits" in
  default) ;;
  open) printf '[limits]\nstatus_per_s = 100000.0\nheavy_per_s = 100000.0\nrecordings_per_s = 100000.0\nrecordings_total_per_s = 100000.0\n' >>"$work/web.toml" ;;
  *) echo "limits: default or open, not $limits" >&2; exit 1 ;;
esac
echo "web-status limits: $limits" >&2
TELEHAPTIC_WEB_TOKEN="$token" "$bin/web-status" --config "$work/web.toml" 2>"$work/web.log" &
pids+=($!)
seconds=$((load_s + 10))

run_pair() { # label, seconds
  local label=$1 secs=$2 name="rbench-$1-$(date +%H%M%S)"
  "$bin/slave-station" --trial "$name" --seconds $((secs + 1)) --record-dir "$work/slave-rec" --json >"$work/$label-slave.json" 2>"$work/$label-slave.log" &
  slave_pid=$!
  "$bin/master-station" --trial "$name" --seconds "$secs" --record-dir "$work/master-rec" --json >"$work/$label-master.json" 2>"$work/$label-master.log" &
  master_pid=$!
  trial_name=$name
}

echo "[pre] a 4 s trial to leave a recording ..." >&2
run_pair pre 4
wait "$master_pid" "$slave_pid"
pre_file=$(ls -t "$work"/slave-rec/*.mcap | head -1)
pre_stem=$(basename "$pre_file" .mcap)
echo "[pre] $pre_stem: $(stat -c %s "$pre_file") bytes" >&2
cat >"$work/auth.lua" <<EOF
wrk.headers["Authorization"] = "Bearer $token"
EOF

trial() { # label, route ("" for idle; ID stands for the recording's id)
  local label=$1 route=$2
  run_pair "$label" "$seconds"
  sleep 5
  # The running slave serves its directory, the first trial's recording in it.
  route=${route//ID/$trial_name.slave.$pre_stem}
  if [ -n "$route" ]; then
    local code
    code=$(curl -s -o /dev/null -w '%{http_code}' -H "Authorization: Bearer $token" "http://127.0.0.1:$port$route")
    [ "$code" = 200 ] || { echo "[$label] $route answers $code, not 200" >&2; exit 1; }
    echo "[$label] wrk -c64 on $route for ${load_s} s ..." >&2
    wrk -t1 -c64 -d"${load_s}s" --latency -s "$work/auth.lua" "http://127.0.0.1:$port$route" >"$work/$label-wrk.txt" || true
  else
    echo "[$label] idle for ${load_s} s ..." >&2
    sleep "$load_s"
  fi
  wait "$master_pid" "$slave_pid" || true
  for role in slave master; do
    ls -t "$work/$role-rec/$trial_name-$role-"*.mcap | head -1 >"$work/$label-$role.file"
  done
}
trial idle ""
trial download "/api/recordings/ID/download"
trial info "/api/recordings/ID"

python3 - "$work" "$(stat -c %s "$pre_file")" "$load_s" <<'PY'
import json, re, sys
from mcap.reader import make_reader
work, file_bytes, load_s = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
def summary(label, role):
    return json.load(open(f"{work}/{label}-{role}.json"))
def holds(label, role):
    """The reasons of every hold before the trial's end (a last transition into a hold is
    the peer finishing first, which every run has)."""
    path = open(f"{work}/{label}-{role}.file").read().strip()
    with open(path, "rb") as f:
        events = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/events"])]
    if events and events[-1].get("to") == "safe_hold":
        events = events[:-1]
    return [e.get("reason") for e in events if e.get("to") == "safe_hold"]
def wrk(label):
    text = open(f"{work}/{label}-wrk.txt").read()
    rps = float(re.search(r"Requests/sec:\s+([\d.]+)", text).group(1))
    total = int(re.search(r"(\d+) requests in", text).group(1))
    errors = re.search(r"Non-2xx or 3xx responses: (\d+)", text)
    p99 = re.search(r"^\s+99%\s+(\S+)", text, re.M).group(1)
    return rps, total, int(errors.group(1)) if errors else 0, p99
ok = True
for label in ("download", "info"):
    rps, total, errors, p99 = wrk(label)
    served = total - errors
    extra = f", {served * file_bytes / 1e6 / load_s:.1f} MB/s of recording served" if label == "download" else ""
    print(f"HTTP {label:8s}: {rps:.1f} req/s answered ({total} in all), {served / load_s:.1f}/s served 2xx "
          f"({errors} refused: 429 rate, 503 busy), latency p99 {p99}{extra}")
for role in ("master", "slave"):
    idle = summary("idle", role)["timing"]
    for label in ("idle", "download", "info"):
        s = summary(label, role)
        t = s["timing"]
        h = holds(label, role)
        line = (f"{role:6s} {label:8s}: lateness p99 {t['lateness_p99_us']:.1f} us, missed {100 * t['missed_fraction']:.3f} %, "
                f"overruns {t['overruns']}, holds {h or 'none'}, engaged periods {s['engaged_periods']}")
        if label != "idle":
            p99_ok = t["lateness_p99_us"] <= idle["lateness_p99_us"] + max(0.1 * idle["lateness_p99_us"], 10.0)
            miss_ok = t["missed_fraction"] <= idle["missed_fraction"] + max(0.1 * idle["missed_fraction"], 0.001)
            holds_ok = not h
            line += (f"  p99 {'ok' if p99_ok else 'EXCEEDED'}, missed {'ok' if miss_ok else 'EXCEEDED'}, "
                     f"holds {'ok' if holds_ok else 'HELD'}")
            ok &= p99_ok and miss_ok and holds_ok
        print(line)
print("targets (no hold under load before the trial's end; p99 and missed share within 10 % / 10 us / 0.1 pp of idle):",
      "met" if ok else "NOT met")
PY
