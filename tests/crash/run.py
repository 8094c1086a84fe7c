#!/usr/bin/env python3
"""Crash test (issue 8 point 5): a batch of 20 real jobs while the server is killed with SIGKILL
at random moments 10 times and restarted each time. At the end every job must have succeeded or
failed with a reason, every artifact must read back with its recorded SHA-256, and
`avrecon check` (PRAGMA integrity_check plus a re-hash of every stored input and artifact) must
find the data folder sound.

    python3 tests/crash/run.py            # writes tests/crash/last-output.txt
    python3 tests/crash/run.py --seed 7 --kills 10 --jobs 20

Needs only Python 3, curl and cargo. Not part of CI (it takes about a minute and kills
processes); its last output is kept in the repository.
"""

import argparse
import hashlib
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.join(ROOT, "target", "release", "avrecon")
LINES = []


def say(line):
    LINES.append(line)
    print(line, flush=True)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, data_dir, port, log):
        self.data_dir, self.port, self.log, self.proc = data_dir, port, log, None

    def start(self):
        env = dict(os.environ, AVRECON_DATA_DIR=self.data_dir, AVRECON_WORKERS="2",
                   AVRECON_ADDR=f"127.0.0.1:{self.port}", AVRECON_LEASE_SECONDS="3",
                   AVRECON_MAX_ATTEMPTS="5", RUST_LOG="warn")
        self.proc = subprocess.Popen([BIN, "serve"], env=env, stdout=self.log, stderr=self.log)
        deadline = time.time() + 30
        while time.time() < deadline:
            try:
                with urllib.request.urlopen(f"{base(self.port)}/readyz", timeout=1) as r:
                    if r.status == 200:
                        return
            except (urllib.error.URLError, ConnectionError, OSError):
                time.sleep(0.05)
        raise SystemExit("the server did not become ready")

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=30)


def base(port):
    return f"http://127.0.0.1:{port}"


def get_json(url):
    with urllib.request.urlopen(url, timeout=10) as r:
        return json.loads(r.read())


def submit(port, capture, key):
    """POST the capture with curl; None while the server is down."""
    args = ["curl", "-s", "-o", "-", "-w", "\n%{http_code}", "-H", f"Idempotency-Key: {key}",
            "-F", f"manifest=<{capture['manifest']}"]
    for part, path in capture["files"]:
        args += ["-F", f"{part}=@{path}"]
    out = subprocess.run(args + [f"{base(port)}/v1/jobs"], capture_output=True, text=True)
    body, _, code = out.stdout.rpartition("\n")
    if code != "202":
        return None
    return json.loads(body)["id"]


def synth(kind, scene, out):
    subprocess.run([BIN, "synth", kind, "--scene", os.path.join(ROOT, scene), "--out", out],
                   check=True, capture_output=True)
    files = sorted(f for f in os.listdir(out) if f.startswith("frame_") or f == "rir.wav")
    part = "frame" if kind == "sonar" else "rir"
    return {"manifest": os.path.join(out, "manifest.json"),
            "files": [(part, os.path.join(out, f)) for f in files]}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--kills", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=20)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)
    work = tempfile.mkdtemp(prefix="avrecon-crash-")
    data_dir = os.path.join(work, "data")
    captures = [synth("room", "examples/room-audio-ur2/scene.json", os.path.join(work, "room")),
                synth("sonar", "examples/sonar-prism-3views/scene.json", os.path.join(work, "sonar"))]
    log = open(os.path.join(work, "server.log"), "w")
    server = Server(data_dir, free_port(), log)
    server.start()
    say(f"# crash test {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}, seed {args.seed}: "
        f"{args.jobs} jobs (room UR2 and sonar prism, alternating), {args.kills} SIGKILLs")

    # Submit in the background, retrying (same Idempotency-Key) while the server is down.
    ids = [None] * args.jobs

    pace = random.Random(args.seed + 1)

    def submitter():
        for i in range(args.jobs):
            while ids[i] is None:
                ids[i] = submit(server.port, captures[i % 2], f"crash-{args.seed}-{i}")
                if ids[i] is None:
                    time.sleep(0.1)
            time.sleep(pace.uniform(0.0, 0.3))

    thread = threading.Thread(target=submitter)
    thread.start()
    busy_at_kill = 0
    for k in range(args.kills):
        time.sleep(rng.uniform(0.2, 1.2))
        try:
            busy = get_json(f"{base(server.port)}/v1/info")["busy_workers"]
        except (urllib.error.URLError, OSError):
            busy = 0
        busy_at_kill += 1 if busy else 0
        server.kill()
        say(f"kill {k + 1}: SIGKILL with {busy} worker(s) busy, "
            f"{sum(1 for i in ids if i)} of {args.jobs} jobs submitted")
        server.start()
    thread.join()

    deadline = time.time() + 300
    while True:
        jobs = [get_json(f"{base(server.port)}/v1/jobs/{i}") for i in ids]
        if all(j["status"] in ("succeeded", "failed", "cancelled") for j in jobs):
            break
        if time.time() > deadline:
            raise SystemExit("jobs still not final after 5 minutes")
        time.sleep(0.2)

    failures = []
    artifacts = 0
    for j in jobs:
        if j["status"] == "failed" and not (j.get("error") or {}).get("type"):
            failures.append(f"job {j['id']} failed without a reason")
        if j["status"] not in ("succeeded", "failed"):
            failures.append(f"job {j['id']} ended {j['status']}")
        for a in get_json(f"{base(server.port)}/v1/jobs/{j['id']}/artifacts"):
            with urllib.request.urlopen(f"{base(server.port)}/v1/jobs/{j['id']}/artifacts/"
                                        f"{a['name']}", timeout=30) as r:
                data = r.read()
            artifacts += 1
            if hashlib.sha256(data).hexdigest() != a["sha256"] or len(data) != a["bytes"]:
                failures.append(f"artifact {a['name']} of job {j['id']} does not match")
    statuses = {}
    for j in jobs:
        statuses[j["status"]] = statuses.get(j["status"], 0) + 1
    attempts = {}
    for j in jobs:
        attempts[j["attempts"]] = attempts.get(j["attempts"], 0) + 1
    say(f"kills with a job running: {busy_at_kill} of {args.kills}")
    say(f"jobs: {json.dumps(statuses, sort_keys=True)}; attempts per job: "
        f"{json.dumps(dict(sorted(attempts.items())))}")
    for j in jobs:
        if j["status"] == "failed":
            say(f"  failed {j['id']}: {j['error']['type']}: {j['error']['detail']}")
    say(f"artifacts read back over HTTP: {artifacts}, each matching its SHA-256 and size: "
        f"{'yes' if not any('artifact' in f for f in failures) else 'NO'}")
    server.stop()
    check = subprocess.run([BIN, "check", "--data-dir", data_dir], capture_output=True, text=True)
    for line in check.stdout.strip().splitlines():
        say(f"avrecon check: {line}")
    if check.returncode != 0:
        failures.append("avrecon check found the folder not sound")
    for f in failures:
        say(f"FAIL {f}")
    say("PASS" if not failures else "FAIL")
    with open(os.path.join(ROOT, "tests", "crash", "last-output.txt"), "w") as out:
        out.write("\n".join(LINES) + "\n")
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
