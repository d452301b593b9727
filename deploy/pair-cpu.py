#!/usr/bin/env python3
"""What a live pair costs this machine: per-thread CPU of both stations, and what is left.

    python3 deploy/pair-cpu.py [--bin-dir target/debug] [--seconds 20] [--master-config F]
                               [--slave-config F] [--no-hog]

Runs a slave and a master (the forceps on the soft object, 10 kHz, on loopback with the
default deploy/configs/*.toml unless configs are given), samples every thread's CPU time from
/proc/<pid>/task/<tid>/stat over the middle of the run, and, beside them, an ordinary-priority
busy loop: the share of a core it gets is what the pair leaves to everything else (a browser,
web-status, the recorder's own process mates). Prints one line per thread above 1 % and the
stations' own summaries of timing and link.
"""
import argparse
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def ticks(path):
    """utime + stime of a /proc stat file, in clock ticks."""
    fields = open(path).read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])


def threads(pids):
    out = {}
    for name, pid in pids.items():
        for tid in os.listdir(f"/proc/{pid}/task"):
            try:
                comm = open(f"/proc/{pid}/task/{tid}/comm").read().strip()
                out[(name, tid, comm)] = ticks(f"/proc/{pid}/task/{tid}/stat")
            except OSError:
                pass  # the thread ended between listing and reading
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--bin-dir", default=os.path.join(ROOT, "target", "debug"))
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--master-config", default=os.path.join(ROOT, "deploy/configs/master.toml"))
    p.add_argument("--slave-config", default=os.path.join(ROOT, "deploy/configs/slave.toml"))
    p.add_argument("--no-hog", action="store_true", help="no competing busy loop")
    a = p.parse_args()
    if a.seconds < 8:
        sys.exit("--seconds: at least 8 (the window is the middle of the run)")
    hz = os.sysconf("SC_CLK_TCK")
    work = tempfile.mkdtemp(prefix="pair-cpu-")
    trial = f"pair-cpu-{os.getpid()}"
    scenario = os.path.join(ROOT, "deploy/scenarios/forceps-soft.toml")

    def station(role, config, seconds):
        return subprocess.Popen(
            [os.path.join(a.bin_dir, f"{role}-station"), "--scenario", scenario, "--trial", trial,
             "--record-dir", work, "--seconds", str(seconds), "--config", config],
            stdout=open(os.path.join(work, f"{role}.out"), "w"), stderr=subprocess.STDOUT)

    slave = station("slave", a.slave_config, a.seconds + 1)
    time.sleep(0.5)
    master = station("master", a.master_config, a.seconds)
    window = a.seconds * 0.4
    time.sleep(a.seconds * 0.3)
    hog = None if a.no_hog else subprocess.Popen([sys.executable, "-c", "while True: pass"])
    print(f"sampling {window:.0f} s from {a.seconds * 0.3:.0f} s ...", file=sys.stderr)
    pids = {"slave": slave.pid, "master": master.pid}
    before = threads(pids)
    hog_before = ticks(f"/proc/{hog.pid}/stat") if hog else 0
    time.sleep(window)
    after = threads(pids)
    if hog:
        hog_pct = (ticks(f"/proc/{hog.pid}/stat") - hog_before) / hz / window * 100
        hog.kill()
    total = {}
    for key, t in sorted(after.items()):
        pct = (t - before.get(key, 0)) / hz / window * 100
        total[key[0]] = total.get(key[0], 0.0) + pct
        if pct >= 1:
            print(f"{key[0]:7} {key[2]:16} {pct:5.1f} % of a core")
    for name, pct in total.items():
        print(f"{name:7} {'(all threads)':16} {pct:5.1f} %")
    if hog:
        print(f"an ordinary-priority busy loop beside them got {hog_pct:.1f} % of a core")
    master.wait()
    slave.wait()
    for role in ("master", "slave"):
        for line in open(os.path.join(work, f"{role}.out")):
            if line.lstrip().startswith(("final state", "loop ", "deadlines", "link ")):
                print(f"{role:7} {line.strip()}")
    print(f"recordings and logs: {work}", file=sys.stderr)


if __name__ == "__main__":
    main()
