#!/usr/bin/env python3
"""Runs the test binaries that `cargo test --no-run --message-format=json` built.

Usage: run_test_binaries.py CARGO_JSON LOG_DIR

Two lanes run at the same time: the colonav-actors integration tests (process
start-up, joins, timeouts: mostly waiting) in one, every other test binary one
after another in the other (the Python package's last). Each binary runs as `cargo test` runs it: with its
package's directory as the working directory and cargo's environment for
tests (CARGO_MANIFEST_DIR, CARGO_PKG_NAME, CARGO_CRATE_NAME). Its output goes
to LOG_DIR/<n>-<name>.log; when both lanes are done every log is printed in
cargo's order, then a summary line per binary. Exits non-zero if any binary
failed (or could not start).
"""
import json
import os
import subprocess
import sys
import threading
import time

WAITING_LANE = {("colonav-actors", "test")}
RUN_LAST = {"colonav-python"}


def binaries(cargo_json):
    out = []
    with open(cargo_json) as f:
        for line in f:
            line = line.strip()
            if not line.startswith("{"):
                continue
            msg = json.loads(line)
            if msg.get("reason") != "compiler-artifact" or not msg.get("executable"):
                continue
            if not msg.get("profile", {}).get("test"):
                continue
            pkg = msg["package_id"]
            manifest = msg["manifest_path"]
            target = msg["target"]
            name = target["name"]
            pkg_name = package_name(pkg, manifest)
            out.append({
                "exe": msg["executable"],
                "dir": os.path.dirname(manifest),
                "package": pkg_name,
                "kind": target["kind"][0],
                "name": name,
                "crate": target["name"].replace("-", "_"),
            })
    return out


def package_name(package_id, manifest):
    # package_id: "path+file:///dir#name@0.1.0" or "path+file:///dir/name#0.1.0".
    frag = package_id.rsplit("#", 1)[-1]
    if "@" in frag:
        return frag.split("@", 1)[0]
    return os.path.basename(os.path.dirname(manifest))


def run(b, log_path, results, i):
    env = dict(os.environ)
    env.update({"CARGO_MANIFEST_DIR": b["dir"], "CARGO_PKG_NAME": b["package"], "CARGO_CRATE_NAME": b["crate"]})
    start = time.monotonic()
    with open(log_path, "w") as log:
        log.write(f"     Running {b['kind']} {b['name']} of {b['package']} ({os.path.relpath(b['exe'], b['dir'])})\n")
        log.flush()
        try:
            rc = subprocess.run([b["exe"]], cwd=b["dir"], env=env, stdout=log, stderr=subprocess.STDOUT).returncode
        except OSError as e:
            log.write(f"cannot start {b['exe']}: {e}\n")
            rc = 127
    results[i] = (rc, time.monotonic() - start)


def main():
    cargo_json, log_dir = sys.argv[1], sys.argv[2]
    os.makedirs(log_dir, exist_ok=True)
    bins = binaries(cargo_json)
    if not bins:
        sys.exit(f"{cargo_json}: no test binaries in cargo's output")
    logs = [os.path.join(log_dir, f"{i}-{b['package']}-{b['kind']}-{b['name']}.log") for i, b in enumerate(bins)]
    results = [None] * len(bins)
    waiting = [i for i, b in enumerate(bins) if (b["package"], b["kind"]) in WAITING_LANE]
    # The Python tests last: their venv (scripts/python-venv.sh, started by
    # scripts/test.sh before the build) is then ready instead of waited for.
    others = sorted((i for i in range(len(bins)) if i not in waiting), key=lambda i: (bins[i]["package"] in RUN_LAST, i))

    def lane(ids):
        for i in ids:
            run(bins[i], logs[i], results, i)

    threads = [threading.Thread(target=lane, args=(ids,)) for ids in (waiting, others) if ids]
    start = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.monotonic() - start
    failed = []
    for i, b in enumerate(bins):
        with open(logs[i]) as f:
            sys.stdout.write(f.read())
        sys.stdout.write("\n")
    for i, b in enumerate(bins):
        rc, secs = results[i]
        status = "ok" if rc == 0 else f"FAILED (exit {rc})"
        print(f"test binary {b['package']} {b['kind']} {b['name']}: {status} in {secs:.1f} s")
        if rc != 0:
            failed.append(logs[i])
    print(f"all test binaries: {wall:.1f} s wall, two lanes")
    if failed:
        sys.exit("failed: " + ", ".join(failed))


if __name__ == "__main__":
    main()
