#!/usr/bin/env python3
"""Runs the workspace's test binaries concurrently, each as soon as cargo has built it.

`scripts/test.sh` pipes `cargo test --no-run --message-format=json-render-diagnostics`
into this script. `cargo test` itself runs its test binaries one after another, after the
last one is built, and the runtime's integration tests spend most of their 80 s waiting on
child processes, sockets and timeouts; here every binary starts when its
`compiler-artifact` message arrives, so the waiting overlaps the remaining compilation and
the other binaries. Each binary runs as `cargo test` would run it: in its package's
directory, with `CARGO_MANIFEST_DIR` / `CARGO_PKG_NAME` set, and with the arguments given
after `--`. Its output goes to `<target>/test-logs/<binary>.log` and is printed whole when
it ends, so the outputs of concurrent binaries never interleave. The exit status is 0 only
if cargo built everything and every binary passed; a summary names each binary's result.

Integration tests (and benches) run the workspace's binaries (`CARGO_BIN_EXE_<name>`, the
Python tests' `colonav` CLI), but cargo compiles them concurrently with those binaries and may
report a test before the binary it runs is linked: on a cold build the `colonav` binary is the
last artifact of all. So a test binary of kind `test` or `bench` is held until every binary
target of the workspace (`cargo metadata --no-deps`) has been built, or until cargo exits
(a binary that this invocation does not build is not waited for longer than that).

Usage: { cargo test --no-run --message-format=json-render-diagnostics ...;
         echo "{\"reason\": \"cargo-exit\", \"status\": $?}"; } \\
           | python3 scripts/run_tests.py --logs DIR [-- TEST_ARGS...]
The last line carries cargo's exit status; without it the build counts as failed.
"""

import argparse
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path


class Running:
    """One test binary started by this script."""

    def __init__(self, artifact, test_args, logs):
        target = artifact["target"]
        self.exe = artifact["executable"]
        self.package = artifact["package_id"]
        self.manifest = Path(artifact["manifest_path"])
        self.label = f"{self.manifest.parent.name or '.'}: {target['kind'][0]} {target['name']} ({target['src_path']})"
        self.log_path = Path(logs) / (Path(self.exe).name + ".log")
        self.log = open(self.log_path, "wb")
        env = dict(os.environ)
        env["CARGO_MANIFEST_DIR"] = str(self.manifest.parent)
        env["CARGO_PKG_NAME"] = package_name(self.package)
        self.start = time.monotonic()
        # Its own process group, so that stopping it also stops the processes it spawned.
        self.proc = subprocess.Popen(
            [self.exe, *test_args],
            cwd=self.manifest.parent,
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        self.secs = None
        # The binary's wall time is taken when it exits, not when the main loop notices.
        self.ended = None
        threading.Thread(target=self._wait, daemon=True).start()

    def _wait(self):
        self.proc.wait()
        self.ended = time.monotonic()

    def poll(self):
        """True once the binary has exited (its log is then closed)."""
        if self.secs is None and self.ended is not None:
            self.secs = self.ended - self.start
            self.log.close()
        return self.secs is not None

    def stop(self):
        """Kills the binary and every process of its group (the processes its tests spawned)."""
        if self.ended is not None:
            return
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    def result_line(self):
        """libtest's `test result: ...` line, or how the binary ended without one."""
        text = self.log_path.read_text(errors="replace")
        lines = [l for l in text.splitlines() if l.startswith("test result:")]
        if lines:
            return lines[-1]
        return f"no `test result` line (exit status {self.proc.returncode})"


def package_name(package_id):
    """`path+file:///.../actors#colonav-actors@0.1.0` → `colonav-actors`; old formats too."""
    if "#" in package_id:
        tail = package_id.split("#", 1)[1]
        return tail.split("@", 1)[0] if "@" in tail else Path(package_id.split("#", 1)[0]).name
    return package_id.split(" ", 1)[0]


def workspace_bins():
    """(package, binary) of every binary target of the workspace, from `cargo metadata`;
    None if cargo cannot tell (then integration tests wait for cargo to exit)."""
    try:
        out = subprocess.run(
            ["cargo", "metadata", "--no-deps", "--format-version", "1", "--offline"],
            capture_output=True, check=True, timeout=120,
        ).stdout
        meta = json.loads(out)
    except (OSError, subprocess.SubprocessError, json.JSONDecodeError) as e:
        print(f"run_tests: cargo metadata failed ({e}); integration tests start when cargo exits", file=sys.stderr, flush=True)
        return None
    return {(p["name"], t["name"]) for p in meta["packages"] for t in p["targets"] if "bin" in t["kind"]}


def report(run):
    """Prints one finished binary's whole output under a header."""
    status = "ok" if run.proc.returncode == 0 else f"FAILED (exit status {run.proc.returncode})"
    print(f"\n──── {run.label}: {status}, {run.secs:.1f} s", flush=True)
    sys.stdout.write(run.log_path.read_text(errors="replace"))
    sys.stdout.flush()


def main():
    argv = sys.argv[1:]
    test_args = []
    if "--" in argv:
        i = argv.index("--")
        argv, test_args = argv[:i], argv[i + 1 :]
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--logs", required=True, help="directory for the binaries' outputs")
    a = p.parse_args(argv)
    Path(a.logs).mkdir(parents=True, exist_ok=True)

    started, reported = [], set()

    def interrupted(signum, _frame):
        # The binaries run in their own sessions, out of reach of the terminal's Ctrl-C.
        for r in started:
            r.stop()
        print(f"\nstopped by signal {signum}: killed {len(started)} test binaries", file=sys.stderr, flush=True)
        sys.exit(128 + signum)

    signal.signal(signal.SIGINT, interrupted)
    signal.signal(signal.SIGTERM, interrupted)
    signal.signal(signal.SIGHUP, interrupted)
    cargo_status = None
    # Integration tests wait for the workspace's binaries (see the module's doc).
    bins_needed = workspace_bins()
    bins_built = set()
    held = []

    def start(msg):
        started.append(Running(msg, test_args, a.logs))
        print(f"started {started[-1].label} at {time.monotonic() - t0:.0f} s", flush=True)

    def start_held():
        while held:
            start(held.pop(0))
    t0 = time.monotonic()

    def report_finished():
        for r in started:
            if id(r) not in reported and r.poll():
                reported.add(id(r))
                report(r)

    # cargo's messages arrive minutes apart while it compiles: read them in a thread, so that
    # binaries that end meanwhile are reported when they end.
    lines = queue.Queue()

    def read_stdin():
        for line in sys.stdin:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=read_stdin, daemon=True).start()
    while True:
        try:
            line = lines.get(timeout=0.2)
        except queue.Empty:
            report_finished()
            continue
        if line is None:
            break
        line = line.strip()
        if not line.startswith("{"):
            continue
        try:
            msg = json.loads(line)
        except json.JSONDecodeError:
            continue
        reason = msg.get("reason")
        if reason == "compiler-message":
            rendered = msg.get("message", {}).get("rendered")
            if rendered:
                sys.stderr.write(rendered)
        elif reason == "cargo-exit":
            cargo_status = msg.get("status")
        elif reason == "compiler-artifact" and msg.get("profile", {}).get("test") and msg.get("executable"):
            kinds = msg["target"]["kind"]
            if ("test" in kinds or "bench" in kinds) and (bins_needed is None or not bins_needed <= bins_built):
                held.append(msg)
                waiting = "cargo" if bins_needed is None else ", ".join(sorted(n for _, n in bins_needed - bins_built))
                print(f"built {msg['target']['name']} ({package_name(msg['package_id'])}): waiting for {waiting}", flush=True)
            else:
                start(msg)
        elif reason == "compiler-artifact" and "bin" in msg.get("target", {}).get("kind", []):
            bins_built.add((package_name(msg["package_id"]), msg["target"]["name"]))
            if bins_needed is not None and bins_needed <= bins_built:
                start_held()
        report_finished()

    cargo_ok = cargo_status == 0
    if cargo_ok:
        # What cargo was asked to build is built: binaries still awaited are not part of it.
        start_held()
    else:
        print(f"cargo failed to build the tests (exit status {cargo_status}); stopping the test binaries", flush=True)
        for r in started:
            if not r.poll():
                r.stop()
    while any(not r.poll() for r in started):
        time.sleep(0.2)
        report_finished()
    report_finished()

    failed = [r for r in started if r.proc.returncode != 0]
    print(f"\n════ {len(started)} test binaries in {time.monotonic() - t0:.0f} s", flush=True)
    for r in started:
        print(f"  {'ok    ' if r.proc.returncode == 0 else 'FAILED'} {r.secs:6.1f} s  {r.label}: {r.result_line()}")
    if not started:
        print("no test binary was built", flush=True)
    if not cargo_ok or failed or not started:
        sys.exit(1)


if __name__ == "__main__":
    main()
