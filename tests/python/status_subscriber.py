"""Subscribes to every Telehaptic station's status over Zenoh and prints the first ones.

Usage: python3 status_subscriber.py <zenoh endpoint, e.g. tcp/127.0.0.1:7447> [timeout_s] [count]

Prints one JSON line {"key": ..., "status": ...} per status, up to `count` (default 1), and
exits 0 once it has printed any and then has `count` or runs out of time; exits 1 if none came.
This is what any researcher's notebook does with eclipse-zenoh: no Telehaptic code needed.
"""
import json
import sys
import time

import zenoh


def main() -> int:
    endpoint = sys.argv[1]
    timeout_s = float(sys.argv[2]) if len(sys.argv) > 2 else 20.0
    count = int(sys.argv[3]) if len(sys.argv) > 3 else 1
    printed = 0
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber("telehaptic/**/status")
        print("subscribed", file=sys.stderr, flush=True)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            sample = sub.try_recv()
            if sample is None:
                time.sleep(0.01)
                continue
            status = json.loads(sample.payload.to_string())
            print(json.dumps({"key": str(sample.key_expr), "status": status}), flush=True)
            printed += 1
            if printed == count:
                return 0
    if printed:
        return 0
    print("no status received", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
