#!/usr/bin/env bash
# Tears down what up.sh made: the relay, the namespaces (and so their veths and qdiscs), the
# state directory. Safe to run any number of times, and after a failed or half-done up.sh.
set -u
. "$(dirname "$0")/lib.sh"
if [ -f "$TH_STATE/relay.pid" ]; then
    pid=$(cat "$TH_STATE/relay.pid")
    kill -INT "$pid" 2>/dev/null && for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$pid" 2>/dev/null
fi
for ns in "$TH_MASTER_NS" "$TH_WAN_NS" "$TH_SLAVE_NS"; do
    # Anything still running inside (a station, a router) goes with its namespace.
    for pid in $(ip netns pids "$ns" 2>/dev/null); do kill -KILL "$pid" 2>/dev/null; done
    ip netns del "$ns" 2>/dev/null
done
rm -rf "$TH_STATE"
exit 0
