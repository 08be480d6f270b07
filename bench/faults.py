"""Benchmark: the fault-injection suite, one line per fault.

Runs the fault tests (serial link, bridge, the twin's lab faults, graph nodes, flow data,
recorder) as they run in `make test`, collects the FAULT line each scenario prints (injected,
detected, recovered, data lost, time to safe state), prints them as a table and writes
bench/results/faults.json.
Data lost must be zero, or within the allowance the line states ("50 ms of at most 1000 ms":
a SIGKILLed recorder loses the chunk it had not flushed); the script exits 1 otherwise or
when a scenario fails.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
SUITES = [
    "test/firmware/test_faults_serial.py",
    "test/firmware/test_faults_bridge.py",
    "test/firmware/test_safety_hostile_host.py",
    "test/firmware/test_twin_faults.py",
    "test/integration/test_faults_nodes.py",
    "test/integration/test_faults_flow.py",
    "test/integration/test_faults_recorder.py",
]
LINE = re.compile(r"^(FAULT|SAFETY) (?P<what>[^:]+): (?P<rest>.*)$")
ALLOWANCE = re.compile(r"^(?P<lost>[0-9.]+)\s*(?P<unit>\w*) of at most (?P<allowed>[0-9.]+)\s*(?P=unit)\b")


def data_lost(value: str) -> bool:
    """True when the row lost data beyond what it states it may lose."""
    value = value.strip()
    allowance = ALLOWANCE.match(value)
    if allowance:
        return float(allowance["lost"]) > float(allowance["allowed"])
    counts = [part.split()[0] for part in value.split("/") if part.split()]
    return any(count not in ("0", "-") for count in counts)


def parse(line: str) -> dict[str, str] | None:
    match = LINE.match(line.strip())
    if not match:
        return None
    fields = {"fault": match["what"]}
    for part in re.split(r", (?=[a-z ]+ )", match["rest"]):
        key, _, value = part.partition(" ")
        for name in ("injected", "detected", "recovered", "data lost", "time to safe state", "wrong periods"):
            if part.startswith(name):
                key, value = name, part[len(name):].strip()
        fields[key.strip()] = value.strip()
    return fields


def main() -> int:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    cmd = [sys.executable, "-m", "pytest", "-q", "-s", "-rf", "-p", "no:cacheprovider", *SUITES]
    run = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    rows = [row for row in (parse(line) for line in run.stdout.splitlines()) if row]
    width = max((len(r["fault"]) for r in rows), default=10)
    print(f"{'fault':<{width}}  {'detected':<40} {'recovered':<30} {'data lost':<22} time to safe state")
    for r in rows:
        print(f"{r['fault']:<{width}}  {r.get('detected', '-')[:40]:<40} {r.get('recovered', '-')[:30]:<30} "
              f"{r.get('data lost', '-')[:22]:<22} {r.get('time to safe state', '-')}")
    summary = run.stdout.strip().splitlines()[-1] if run.stdout.strip() else run.stderr[-500:]
    failed = [line.strip() for line in run.stdout.splitlines() if line.startswith("FAILED ")]
    print(f"pytest: {summary}", *failed, sep="\n")
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = {"faults": rows, "pytest": summary, "failed": failed}
    (RESULTS / "faults.json").write_text(json.dumps(out, indent=2))
    lost = [r for r in rows if data_lost(r.get("data lost", "0"))]
    if run.returncode != 0 or lost:
        print(f"FAILED: pytest exit {run.returncode}; data lost in {[r['fault'] for r in lost]}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
