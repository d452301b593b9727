"""Sends garbage to Telehaptic stations, as a broken or hostile host would (fault drill e).

Usage: python3 send_garbage.py --trial NAME --tcp HOST:PORT [--tcp ...]
                               --zenoh ENDPOINT [--zenoh ...] --certs DIR [--seed N]

1. Raw bytes at each --tcp endpoint (a station's Zenoh TLS listener): short connections of
   random bytes, one 8 MiB write, one connection that sends half a TLS record header and waits.
2. Zenoh publications on the trial's keys, from a session holding a valid lab certificate (the
   master's: an insider, which peer-to-peer stations cannot tell from the real master, while
   routers' access control would): random frames, frames with the right magic but a wrong
   version, right headers with truncated bodies, and oversized payloads, on the sample and
   control keys of both roles.

Prints one JSON line with what it sent and exits 0; it is deterministic given --seed.
"""
import argparse
import json
import random
import socket
import struct
import sys
import time

import zenoh

MAGIC = b"TH"
PROTOCOL_VERSION = 5
KIND_SAMPLE, KIND_CONTROL = 1, 5
PAIR_ID = 1
MAX_FRAME_BYTES = 512


def raw_tcp(rng: random.Random, endpoint: str) -> int:
    """Connections made to `endpoint` (host:port), each sending garbage."""
    host, port = endpoint.rsplit(":", 1)
    made = 0
    payloads = [rng.randbytes(rng.randint(1, 4096)) for _ in range(40)]
    payloads.append(rng.randbytes(8 << 20))
    for data in payloads:
        try:
            with socket.create_connection((host, int(port)), timeout=3) as s:
                made += 1
                s.settimeout(3)
                s.sendall(data)
        except OSError:
            pass  # the listener hung up on us: what it should do
    # Half a TLS record header, then silence: a listener must not wait on it forever.
    try:
        with socket.create_connection((host, int(port)), timeout=3) as s:
            made += 1
            s.sendall(b"\x16\x03")
            time.sleep(0.5)
    except OSError:
        pass
    return made


def frames(rng: random.Random, kind: int):
    """Garbage frames for a key carrying `kind`, none of which can decode."""
    out = []
    for _ in range(300):
        junk = bytearray(rng.randbytes(rng.randint(1, MAX_FRAME_BYTES)))
        junk[0] = rng.choice([0x00, 0xFF, ord("H")])  # never the magic's "T"
        out.append(bytes(junk))
    for _ in range(300):
        header = MAGIC + bytes([rng.choice([0, 1, 3, 0xFF]), kind]) + struct.pack("<I", PAIR_ID)
        out.append(header + rng.randbytes(rng.randint(0, 64)))
    for _ in range(300):
        # The right header and a body cut short: at most 2 bytes cannot hold a sample or a
        # control message.
        header = MAGIC + bytes([PROTOCOL_VERSION, kind]) + struct.pack("<I", PAIR_ID)
        out.append(header + rng.randbytes(rng.randint(0, 2)))
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trial", required=True)
    ap.add_argument("--tcp", action="append", default=[])
    ap.add_argument("--zenoh", action="append", default=[])
    ap.add_argument("--certs", required=True)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    rng = random.Random(args.seed)

    connections = sum(raw_tcp(rng, e) for e in args.tcp)

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps(args.zenoh))
    conf.insert_json5("scouting/multicast/enabled", "false")
    tls = {
        "root_ca_certificate": f"{args.certs}/ca.pem",
        "connect_certificate": f"{args.certs}/master.pem",
        "connect_private_key": f"{args.certs}/master.key",
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }
    for key, value in tls.items():
        conf.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    sent = oversized = 0
    with zenoh.open(conf) as session:
        time.sleep(1.0)  # routes to the stations' subscribers
        for role in ("master", "slave"):
            for stream, kind in (("state", KIND_SAMPLE), ("control", KIND_CONTROL)):
                key = f"telehaptic/{args.trial}/{role}/{stream}"
                pub = session.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.BLOCK
                )
                batch = frames(rng, kind)
                for _ in range(20):
                    batch.append(rng.randbytes(rng.randint(MAX_FRAME_BYTES + 1, 64 << 10)))
                    oversized += 1
                rng.shuffle(batch)
                for i, f in enumerate(batch):
                    pub.put(f)
                    sent += 1
                    if i % 50 == 49:
                        time.sleep(0.005)  # about 10 000 frames/s, as fast as the real ones
                pub.undeclare()
        time.sleep(0.5)  # let the last ones leave
    print(
        json.dumps(
            {
                "tcp_connections": connections,
                "zenoh_frames": sent,
                "oversized": oversized,
                "per_station": sent // 2,
            }
        ),
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
