"""Checks a running web-status against a running station pair, over HTTP only.

    python3 check_web_status.py BASE_URL TRIAL TIMEOUT_S

Waits until /readyz is 200 and both stations of TRIAL are alive, fresh and engaged, then
fetches every endpoint, parses /metrics with the Prometheus text parser of the official
`prometheus_client` package, and prints one JSON document of what it saw for the Rust test
to assert on. Exits non-zero if the service never became ready.
"""

import json
import sys
import time
import urllib.error
import urllib.request

from prometheus_client.parser import text_string_to_metric_families


def get(base, path):
    try:
        with urllib.request.urlopen(base + path, timeout=5) as r:
            return r.status, r.headers.get("Content-Type", ""), r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.headers.get("Content-Type", ""), e.read().decode()


def main():
    base, trial, timeout_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
    deadline = time.monotonic() + timeout_s
    ids = [f"{trial}.master", f"{trial}.slave"]
    stations = []
    while time.monotonic() < deadline:
        try:
            ready, _, _ = get(base, "/readyz")
            code, _, body = get(base, "/api/stations")
        except (urllib.error.URLError, ConnectionError):
            time.sleep(0.2)
            continue
        stations = json.loads(body) if code == 200 else []
        up = {
            s["id"]
            for s in stations
            if s["alive"] and not s["stale"] and (s["status"] or {}).get("state") == "engaged"
        }
        if ready == 200 and all(i in up for i in ids):
            break
        time.sleep(0.2)
    else:
        print(json.dumps({"error": "not ready", "stations": stations}))
        sys.exit(1)

    out = {"healthz": get(base, "/healthz")[0], "readyz": get(base, "/readyz")[0]}
    out["stations"] = json.loads(get(base, "/api/stations")[2])
    code, _, body = get(base, f"/api/stations/{ids[1]}")
    out["slave"] = {"code": code, "body": json.loads(body)}
    out["bad_id"] = get(base, "/api/stations/..%2Fetc.slave")[0]
    out["unknown_id"] = get(base, "/api/stations/nobody.master")[0]
    out["trials"] = json.loads(get(base, "/api/trials")[2])
    code, content_type, text = get(base, "/metrics")
    samples = {}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            labels = ",".join(f"{k}={v}" for k, v in sorted(s.labels.items()))
            samples[f"{s.name}{{{labels}}}"] = s.value
    out["metrics"] = {"code": code, "content_type": content_type, "samples": samples}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
