"""Run every benchmark script (``bench/bench_*.py``) and print their figures in one table (``make bench``).

Each script runs in its own process (so peak-memory figures stay its own); its full output is printed as it
finishes, and the table at the end gives each script's exit status, seconds and the lines it printed that carry a
figure against a target or a baseline (``target``, ``x ResNet``, ``ratio``, ``vs``), or else its last line.

Like every bench it first prints the machine (``bench/_machine.py``) and refuses to run (exit 3) when the 1-min load
average is above the core count; ``--allow-loaded`` is passed on to every script, whose lines are then marked.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
from pathlib import Path

import _machine

BENCH = Path(__file__).resolve().parent
KEY = re.compile(r"target|ratio|\bvs\b|x resnet|speed-?up", re.IGNORECASE)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _machine.add_arguments(p)
    args = p.parse_args()
    _machine.start(args, "run_all")
    extra = ["--allow-loaded"] if args.allow_loaded else []
    rows, failed = [], 0
    for script in sorted(BENCH.glob("bench_*.py")):
        print(f"== {script.name}", flush=True)
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, str(script), *extra], capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        print(done.stdout + done.stderr, flush=True)
        lines = [ln.strip() for ln in done.stdout.splitlines() if ln.strip()]
        keep = [ln for ln in lines if KEY.search(ln)] or lines[-1:]
        rows.append((script.name, "ok" if done.returncode == 0 else f"exit {done.returncode}", seconds, keep))
        failed += done.returncode != 0
    width = max(len(r[0]) for r in rows)
    print(f"\n{'benchmark':<{width}}  status   seconds  figures")
    for name, status, seconds, keep in rows:
        first, *rest = keep or ["-"]
        print(f"{name:<{width}}  {status:<7} {seconds:8.1f}  {first}")
        for ln in rest:
            print(f"{'':<{width}}  {'':<7} {'':8}  {ln}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
