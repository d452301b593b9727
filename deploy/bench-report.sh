#!/usr/bin/env bash
# Every benchmark of the workspace in one run, written to docs/performance.md with the machine
# and the command of each: the control step and the codec (criterion), link latency (raw UDP,
# Zenoh, QUIC), the impairment's hold error, the relay's delay error, the recorder's
# throughput, loop timing per waiting strategy, the evaluation matrix's throughput, and HTTP
# under load (web-load-bench.sh, when `wrk` is installed). Each bench compares against its own baseline in the same run; figures
# move with whatever else the machine does, so run it on an idle machine.
#
#   bash deploy/bench-report.sh [--quick]     (--quick: shorter runs, for a smoke check)
set -euo pipefail
cd "$(dirname "$0")/.."
quick=0
[ "${1:-}" = "--quick" ] && quick=1
out=docs/performance.md
log=$(mktemp -d)
trap 'rm -rf "$log"' EXIT
criterion_time() { [ $quick = 1 ] && echo "--warm-up-time 1 --measurement-time 2" || echo ""; }
run() { # name, command...
  local name=$1
  shift
  echo "== $name: $*" >&2
  printf '### %s\n\n`%s`\n\n```text\n' "$name" "$*" >>"$log/body.md"
  if "$@" >"$log/$name.txt" 2>&1; then
    # Everything the bench printed but cargo's build lines and criterion's progress and
    # statistics chatter: the custom benches' tables, criterion's `name  time: [low mid high]`
    # (a long name on a line of its own before it).
    tr '\r' '\n' <"$log/$name.txt" |
      grep -vE '^\s*(Compiling|Finished|Running|Benchmarking|Gnuplot|Found [0-9]+ outliers|[0-9]+ \([0-9.]+%\) (low|high) (mild|severe)|change:|No change|Change within|Performance has|warning:)' |
      grep -vE '^\s*$' | head -n 80 >>"$log/body.md" || true
  else
    echo "FAILED (exit $?): see the command's output" >>"$log/body.md"
    tail -n 20 "$log/$name.txt" >>"$log/body.md"
  fi
  printf '```\n\n' >>"$log/body.md"
}
: >"$log/body.md"
run control_step cargo bench --workspace --bench control_step -- $(criterion_time)
run codec cargo bench --workspace --bench codec -- $(criterion_time)
run link_latency cargo bench --workspace --bench link_latency
run impair_hold cargo bench --workspace --bench impair_hold
run relay_delay cargo bench --workspace --bench relay_delay
run recorder_throughput cargo bench --workspace --bench recorder_throughput
run loop_timing cargo bench --workspace --bench loop_timing -- --seconds "$([ $quick = 1 ] && echo 2 || echo 10)"
cargo build --release --quiet -p sim-cli --bin telehaptic-sim
run eval_small ./target/release/telehaptic-sim eval --matrix deploy/scenarios/matrix-small.toml --out "$log/eval-small"
if command -v wrk >/dev/null; then
  run web_load bash deploy/web-load-bench.sh "$([ $quick = 1 ] && echo 5 || echo 30)"
else
  printf '### web_load\n\nnot run: `wrk` is not installed (`apt-get install wrk`).\n\n' >>"$log/body.md"
fi
{
  echo "# Performance"
  echo
  echo "Written by \`bash deploy/bench-report.sh$([ $quick = 1 ] && echo ' --quick')\` on $(date -u +%Y-%m-%d) at commit $(git rev-parse --short HEAD)."
  echo
  echo "Machine: $(nproc) cores, $(sed -n 's/^model name\s*: //p' /proc/cpuinfo | head -n 1), $(awk '/MemTotal/ { printf "%.0f GiB", $2 / 1048576 }' /proc/meminfo), $(uname -sr); $(rustc --version)."
  echo
  cat "$log/body.md"
} >"$out"
echo "wrote $out" >&2
