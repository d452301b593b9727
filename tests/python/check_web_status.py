"""Checks a running web-status against a running station pair, over HTTP only.

    python3 check_web_status.py BASE_URL TRIAL TIMEOUT_S TOKEN RECORDING_ID DOWNLOAD_TO

Waits until /readyz is 200 and both stations of TRIAL are alive, fresh and engaged, then
fetches every endpoint, parses /metrics with the Prometheus text parser of the official
`prometheus_client` package, lists the recordings, downloads RECORDING_ID (MCAP) into
DOWNLOAD_TO with the bearer TOKEN and exports it as CSV, fetches its summary and plot, checks
what must be refused (401 without the token, 400 for `../`, 413 for a 1 MB body), then sends
the slave an e-stop, waits to see it latched at the slave and, as a peer e-stop, at the
master, acknowledges both (they stay idle), starts both and waits for the slave to engage
again. Prints one JSON document of what it saw for the Rust test to assert on. Exits
non-zero if the service never became ready.
"""

import json
import socket
import sys
import time
import urllib.error
import urllib.request

from prometheus_client.parser import text_string_to_metric_families


def request(base, path, token=None, method="GET", body=None, raw=False):
    req = urllib.request.Request(base + path, method=method, data=body)
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            data = r.read()
            return r.status, r.headers.get("Content-Type", ""), data if raw else data.decode()
    except urllib.error.HTTPError as e:
        return e.code, e.headers.get("Content-Type", ""), e.read().decode(errors="replace")


def oversized_post(base, path, token, length):
    """POSTs headers announcing a LENGTH-byte body and reads the answer before sending any of
    it: a service that refuses large bodies answers from Content-Length alone (and may close
    the connection while a client is still sending, which would race)."""
    host, port = base.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=10) as sock:
        sock.sendall((f"POST {path} HTTP/1.1\r\nHost: {host}\r\nAuthorization: Bearer {token}\r\n"
                      f"Content-Type: application/octet-stream\r\nContent-Length: {length}\r\n\r\n").encode())
        status_line = sock.makefile("rb").readline().decode()
    return int(status_line.split()[1])


def get(base, path):
    return request(base, path)


def wait_for(base, station_id, predicate, timeout_s):
    """Polls /api/stations/{id} until predicate(status) holds; returns the last status."""
    deadline = time.monotonic() + timeout_s
    status = None
    while time.monotonic() < deadline:
        code, _, body = get(base, f"/api/stations/{station_id}")
        status = json.loads(body).get("status") if code == 200 else None
        if status and predicate(status):
            return True, status
        time.sleep(0.05)
    return False, status


def main():
    base, trial, timeout_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
    token, recording_id, download_to = sys.argv[4], sys.argv[5], sys.argv[6]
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

    ready_at = time.monotonic()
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

    # Recordings, over Zenoh from the stations' own directories (the token is needed).
    code, _, body = request(base, "/api/recordings", token)
    out["recordings"] = {"code": code, "list": json.loads(body) if code == 200 else body}
    code, _, body = request(base, f"/api/recordings/{recording_id}", token)
    out["recording"] = {"code": code, "body": json.loads(body) if code == 200 else body}
    start = time.monotonic()
    code, content_type, data = request(base, f"/api/recordings/{recording_id}/download", token, raw=True)
    out["download"] = {"code": code, "content_type": content_type, "bytes": len(data),
                       "seconds": time.monotonic() - start}
    if code == 200:
        with open(download_to, "wb") as f:
            f.write(data)
    code, content_type, text = request(base, f"/api/recordings/{recording_id}/csv", token)
    lines = text.splitlines() if code == 200 else []
    out["csv"] = {"code": code, "content_type": content_type, "rows": max(len(lines) - 1, 0),
                  "header": lines[0].split(",") if lines else []}
    code, _, body = request(base, f"/api/recordings/{recording_id}/summary", token)
    out["summary"] = {"code": code, "body": json.loads(body) if code == 200 else body}
    code, content_type, svg = request(base, f"/api/recordings/{recording_id}/summary.svg", token)
    out["svg"] = {"code": code, "content_type": content_type, "polylines": svg.count("<polyline")}

    # What must be refused.
    slave = ids[1]
    out["refused"] = {
        "estop_without_token": request(base, f"/api/stations/{slave}/estop", method="POST", body=b"")[0],
        "estop_wrong_token": request(base, f"/api/stations/{slave}/estop", "wrong-token-0123456789", "POST", b"")[0],
        "download_without_token": get(base, f"/api/recordings/{recording_id}/download")[0],
        "list_without_token": get(base, "/api/recordings")[0],
        "info_without_token": get(base, f"/api/recordings/{recording_id}")[0],
        "summary_without_token": get(base, f"/api/recordings/{recording_id}/summary")[0],
        "csv_without_token": get(base, f"/api/recordings/{recording_id}/csv")[0],
        "traversal": request(base, "/api/recordings/..%2F..%2Fetc%2Fpasswd", token)[0],
        "traversal_download": request(base, "/api/recordings/x.slave..%2F..%2Fetc/download", token)[0],
        "megabyte_body": oversized_post(base, f"/api/stations/{slave}/estop", token, 1 << 20),
    }

    # E-stop the slave, see it latch there and at the master, acknowledge both (idle), start
    # both, see the slave engage again.
    master = ids[0]
    code, _, body = request(base, f"/api/stations/{slave}/estop", token, "POST", b"")
    sent = time.monotonic()
    latched, status = wait_for(base, slave, lambda s: s.get("fault") == "e_stop", 5)
    peer_latched, _ = wait_for(base, master, lambda s: s.get("fault") == "peer_e_stop", 5)
    out["estop"] = {"code": code, "latched": latched, "peer_latched": peer_latched,
                    "seconds": time.monotonic() - sent, "state": (status or {}).get("state")}
    codes = [request(base, f"/api/stations/{sid}/acknowledge", token, "POST", b"")[0]
             for sid in (slave, master)]
    idle, _ = wait_for(base, slave, lambda s: s.get("state") == "idle", 5)
    time.sleep(1.0)
    _, still = wait_for(base, slave, lambda s: True, 2)
    codes += [request(base, f"/api/stations/{sid}/start", token, "POST", b"")[0]
              for sid in (slave, master)]
    sent = time.monotonic()
    engaged, status = wait_for(base, slave, lambda s: s.get("state") == "engaged" and not s.get("fault"), 8)
    out["acknowledge"] = {"codes": codes, "idle": idle, "idle_after_1s": (still or {}).get("state"),
                          "engaged": engaged, "seconds": time.monotonic() - sent,
                          "state": (status or {}).get("state"), "fault": (status or {}).get("fault")}
    out["seconds_since_ready"] = time.monotonic() - ready_at
    print(json.dumps(out))


if __name__ == "__main__":
    main()
