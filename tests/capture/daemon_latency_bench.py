#!/usr/bin/env python3
"""Reply latency of the capture daemon's `status` under idle and dribbling clients (issue 13).

Starts `mdreg-capture daemon` on the replay of the shared Kinect frames, keeps --idle connections
open that never send (each reopened when the daemon closes it) and --dribblers that send one byte
every 1.5 s, then times --requests `status` exchanges (connect, send, reply read to EOF) one after
the other, --interval-ms apart. Prints one JSON line: count, failures, median and max in ms. A benchmark, not a test:

  python tests/capture/daemon_latency_bench.py --bin build/bin/mdreg-capture --idle 10 --dribblers 1
"""

import argparse
import json
import os
import shutil
import socket
import statistics
import struct
import subprocess
import tempfile
import threading
import time


def connect(path, timeout_s):
    """A blocking connect bounded by SO_SNDTIMEO: a Unix socket whose backlog is full makes a
    non-blocking connect fail with EAGAIN at once, a blocking one waits for room."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sec = int(timeout_s)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, struct.pack("ll", sec, int((timeout_s - sec) * 1e6)))
    try:
        s.connect(path)
    except OSError:
        s.close()
        raise
    s.settimeout(timeout_s)
    return s


def reconnecting(path, stop):
    """Connections to the daemon, a new one each time the previous is done, until stop."""
    while not stop.is_set():
        try:
            s = connect(path, 1.0)
        except OSError:
            time.sleep(0.05)
            continue
        with s:
            yield s


def hold_idle(path, stop):
    """One connection that never sends; reopened whenever the daemon closes it."""
    for s in reconnecting(path, stop):
        while not stop.is_set():
            try:
                if s.recv(4096) == b"":
                    break
            except socket.timeout:
                continue
            except OSError:
                break


def dribble(path, stop, interval_s=1.5):
    """One byte every interval_s, never a newline; reopened whenever the daemon closes it."""
    for s in reconnecting(path, stop):
        for _ in range(512):
            if stop.wait(interval_s):
                break
            try:
                s.sendall(b"s")
            except OSError:
                break


def status_once(path, timeout_s):
    t0 = time.monotonic()
    with connect(path, timeout_s) as s:
        s.sendall(b"status\n")
        reply = b""
        while True:
            left = timeout_s - (time.monotonic() - t0)
            if left <= 0:
                raise TimeoutError("no reply")
            s.settimeout(left)
            chunk = s.recv(4096)
            if not chunk:
                break
            reply += chunk
    if not json.loads(reply)["ok"]:
        raise RuntimeError(reply.decode())
    return time.monotonic() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", required=True, help="path of mdreg-capture")
    ap.add_argument("--data", default=os.environ.get("MDREG_DATA", "/work/shared/data"))
    ap.add_argument("--requests", type=int, default=100)
    ap.add_argument("--idle", type=int, default=0)
    ap.add_argument("--dribblers", type=int, default=0)
    ap.add_argument(
        "--interval-ms",
        type=float,
        default=50.0,
        help="pause between requests, so that they span the load's deadlines and reconnects",
    )
    ap.add_argument("--timeout", type=float, default=30.0, help="s per status request")
    ap.add_argument("--budget", type=float, default=120.0, help="s for all requests; stop early beyond")
    args = ap.parse_args()

    work = tempfile.mkdtemp(prefix="mdreg-daemon-bench-")
    sock = os.path.join(work, "sock", "capture.sock")
    log = open(os.path.join(work, "daemon.log"), "w")
    daemon = subprocess.Popen(
        [
            args.bin,
            "daemon",
            "--fps",
            "30",
            "--loop",
            "--source",
            os.path.join(args.data, "kinect/grabber_sequences/pcd"),
            "--out",
            os.path.join(work, "out"),
            "--socket",
            sock,
        ],
        stdout=log,
        stderr=log,
    )
    stop = threading.Event()
    threads = []
    try:
        for _ in range(100):
            if os.path.exists(sock):
                break
            time.sleep(0.05)
        status_once(sock, 10)  # the daemon is up
        threads = [threading.Thread(target=hold_idle, args=(sock, stop), daemon=True) for _ in range(args.idle)]
        threads += [threading.Thread(target=dribble, args=(sock, stop), daemon=True) for _ in range(args.dribblers)]
        for t in threads:
            t.start()
        time.sleep(0.3)  # the load is connected
        times, failures = [], []
        t_start = time.monotonic()
        for _ in range(args.requests):
            if time.monotonic() - t_start > args.budget:
                break
            try:
                times.append(status_once(sock, args.timeout))
            except Exception as e:  # noqa: BLE001 - counted and reported
                failures.append(str(e))
            time.sleep(args.interval_ms / 1000)
        ms = [1000 * t for t in times]
        print(
            json.dumps(
                {
                    "idle": args.idle,
                    "dribblers": args.dribblers,
                    "requests": len(times),
                    "failures": len(failures),
                    "median_ms": round(statistics.median(ms), 2) if ms else None,
                    "max_ms": round(max(ms), 2) if ms else None,
                    "seconds": round(time.monotonic() - t_start, 1),
                    "first_failure": failures[0] if failures else None,
                }
            )
        )
    finally:
        stop.set()
        daemon.terminate()
        try:
            daemon.wait(15)
        except subprocess.TimeoutExpired:
            daemon.kill()
            daemon.wait()
        for t in threads:
            t.join(5)
        log.close()
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
