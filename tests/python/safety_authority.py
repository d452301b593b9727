"""Drives the safety-authority checks against a running web-status and station pair.

    python3 safety_authority.py BASE_URL TRIAL TOKEN ZENOH_ENDPOINT[,ZENOH_ENDPOINT...]

Over HTTP (web-status, with the bearer TOKEN) and as a local Zenoh peer with no operator key
(an `eclipse-zenoh` session connected to the ZENOH_ENDPOINTs, like any process on the host):

1. waits until both stations are engaged;
2. e-stops the master through web-status and waits to see the slave latch `peer_e_stop`;
3. without the key, tries to resume: bare acknowledge and start on both stations' command keys,
   a signed envelope whose MAC is random, and an acknowledge on each station's *peer* control
   key (what a peer station sends); checks both stay faulted and counts what they refused;
4. acknowledges both through web-status (they go idle and stay idle), then starts both
   (they engage);
5. the reverse: e-stops the slave, sees the master latch, acknowledges and starts both;
6. a bare e-stop from the keyless client: honoured (stop is open to everyone);
7. reads the refusals from /metrics with the Prometheus text parser.

Prints one JSON document of what it saw; the Rust test asserts on it and on the recordings.
"""

import json
import os
import struct
import sys
import time
import urllib.error
import urllib.request

import zenoh
from prometheus_client.parser import text_string_to_metric_families

MAGIC = b"TH"
PROTOCOL_VERSION = 5
KIND_CONTROL = 5
START, ESTOP, ACKNOWLEDGE = 0, 2, 3


def control_frame(command: int, seq: int = 1) -> bytes:
    """A bare `Control` frame: header, then postcard's varint seq and variant (both < 128)."""
    return MAGIC + bytes([PROTOCOL_VERSION, KIND_CONTROL]) + struct.pack("<I", 1) + bytes([seq, command])


def forged_envelope(command: int) -> bytes:
    """A signed-command envelope ("THOC") with a MAC made of random bytes."""
    frame = control_frame(command)
    origin = b"intruder"
    issued = time.time_ns()
    body = b"THOC" + bytes([1, len(origin)]) + origin + struct.pack("<Q", issued)
    body += struct.pack("<H", len(frame)) + frame
    return body + os.urandom(32)


def request(base, path, token=None, method="GET"):
    req = urllib.request.Request(base + path, method=method, data=b"" if method == "POST" else None)
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()
    except OSError as e:
        return 0, str(e)


def status(base, sid):
    code, body = request(base, f"/api/stations/{sid}")
    return json.loads(body).get("status") if code == 200 else None


def wait_for(base, sid, predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        last = status(base, sid)
        if last and predicate(last):
            return True, last
        time.sleep(0.05)
    return False, last


def engaged(s):
    return s.get("state") == "engaged" and not s.get("fault")


def main() -> int:
    base, trial, token, endpoint = sys.argv[1:5]
    master, slave = f"{trial}.master", f"{trial}.slave"
    out = {}
    ok, _ = wait_for(base, slave, engaged, 90)
    ok2, _ = wait_for(base, master, engaged, 30)
    out["engaged_at_start"] = ok and ok2

    def post(sid, command):
        return request(base, f"/api/stations/{sid}/{command}", token, "POST")[0]

    def resume_both():
        codes = [post(slave, "acknowledge"), post(master, "acknowledge")]
        idle = all(wait_for(base, sid, lambda s: s.get("state") == "idle", 5)[0] for sid in (slave, master))
        time.sleep(1.0)
        still = [(status(base, sid) or {}).get("state") for sid in (slave, master)]
        codes += [post(slave, "start"), post(master, "start")]
        back = all(wait_for(base, sid, engaged, 10)[0] for sid in (slave, master))
        return {"codes": codes, "idle": idle, "idle_after_1s": still, "engaged": back}

    # 2. The master's operator stops the trial.
    code = post(master, "estop")
    latched, _ = wait_for(base, master, lambda s: s.get("fault") == "e_stop", 5)
    peer, _ = wait_for(base, slave, lambda s: s.get("fault") == "peer_e_stop", 5)
    out["master_estop"] = {"code": code, "latched": latched, "slave_latched": peer}

    # 3. A local process without the key tries to resume them.
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps(endpoint.split(",")))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as session:
        time.sleep(1.5)  # routes to the stations' subscribers
        puts = [
            (f"telehaptic/{trial}/{role}/command", payload)
            for role in ("slave", "master")
            for payload in (control_frame(ACKNOWLEDGE), control_frame(START))
        ]
        puts.append((f"telehaptic/{trial}/slave/command", forged_envelope(ACKNOWLEDGE)))
        # On each station's peer control key: what the other station would send.
        puts.append((f"telehaptic/{trial}/master/control", control_frame(ACKNOWLEDGE)))
        puts.append((f"telehaptic/{trial}/slave/control", control_frame(START)))
        for key, payload in puts:
            session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        time.sleep(1.5)
        states = {sid: status(base, sid) or {} for sid in (slave, master)}
        out["keyless_resume"] = {
            "sent": len(puts),
            "states": {sid: [s.get("state"), s.get("fault")] for sid, s in states.items()},
            "refused": {sid: s.get("link", {}).get("commands_refused") for sid, s in states.items()},
        }

        # 4. The operator resumes them: idle until started.
        out["resume_after_master_estop"] = resume_both()

        # 5. The reverse: the slave's operator stops the trial.
        code = post(slave, "estop")
        latched, _ = wait_for(base, slave, lambda s: s.get("fault") == "e_stop", 5)
        peer, _ = wait_for(base, master, lambda s: s.get("fault") == "peer_e_stop", 5)
        out["slave_estop"] = {"code": code, "latched": latched, "master_latched": peer}
        out["resume_after_slave_estop"] = resume_both()

        # 6. A bare e-stop from the keyless client is honoured.
        session.put(f"telehaptic/{trial}/slave/command", control_frame(ESTOP),
                    congestion_control=zenoh.CongestionControl.BLOCK)
        latched, _ = wait_for(base, slave, lambda s: s.get("fault") == "e_stop", 5)
        peer, _ = wait_for(base, master, lambda s: s.get("fault") == "peer_e_stop", 5)
        out["keyless_estop"] = {"latched": latched, "master_latched": peer}
        out["resume_after_keyless_estop"] = resume_both()

    # 7. The refusals in /metrics.
    code, text = request(base, "/metrics")
    refused = {}
    for family in text_string_to_metric_families(text):
        if family.name == "telehaptic_link_commands_refused":
            for sample in family.samples:
                refused[sample.labels.get("role")] = sample.value
    out["metrics_refused"] = refused
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
