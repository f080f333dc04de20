"""Where a finished demo's seconds went: each stage's share, and for trainings the seconds an optimiser step.

    python bench/bench_demo_budget.py [--demo runs/demo]

Reads the demo's own records (``stages/<stage>.json``: seconds; ``train/<run>/scalars.csv``: the engine's
``train/steps_per_s``) and prints, stage by stage and grouped (world and dataset, depth sources, SCADC training,
segmenter training, evaluation, report), the seconds, their share of the total, and for a training the steps, the
seconds a step (its wall time over its steps, start-up and validation included) and the engine's median steps a
second (the loop alone). Nothing is re-run: the figures are those of the run, whose load the demo's records do not
hold (run the demo on idle cores for figures to compare). Without a finished demo it says so and exits 0.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from pathlib import Path

import _machine

REPO = Path(__file__).resolve().parents[1]
GROUPS = (("world and dataset", ("synth", "match-raw")), ("depth sources", ("depth-",)),
          ("SCADC training", ("train-scadc",)), ("segmenter training", ("train-",)),
          ("evaluation", ("evaluate-",)), ("report", ("compare",)))


def group_of(stage: str) -> str:
    for name, prefixes in GROUPS:
        if any(stage == p or stage.startswith(p) for p in prefixes):
            return name
    return "other"


def engine_rate(run: Path) -> float | None:
    """Median ``train/steps_per_s`` the engine logged for a run (the loop alone), or None."""
    path = run / "scalars.csv"
    if not path.is_file():
        return None
    rates = [float(r["value"]) for r in csv.DictReader(path.open()) if r["name"] == "train/steps_per_s"]
    return statistics.median(rates) if rates else None


def steps_of(argv: list[str]) -> int | None:
    for a in argv:
        if a.startswith("train.steps="):
            return int(a.split("=", 1)[1])
    return None


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--demo", type=Path, default=REPO / "runs" / "demo")
    _machine.add_arguments(p)
    args = p.parse_args()
    _machine.start(args, "bench_demo_budget", timed=False,
                   note="figures from a finished demo's records, not measured now")
    record = args.demo / "demo.json"
    if not record.is_file() or not (args.demo / "summary.json").is_file():
        print(f"bench_demo_budget: no finished demo in {args.demo} (run `make demo`): skipped")
        return 0
    commands = [argv[1:] for argv in json.loads(record.read_text())["stages"]]
    rows = []
    for name in json.loads((args.demo / "summary.json").read_text())["seconds"]:
        if name == "total":
            continue
        rec = args.demo / "stages" / f"{name}.json"
        if not rec.is_file():
            continue
        seconds = float(json.loads(rec.read_text())["seconds"])
        argv = next((a for a in commands if f"train.output_dir={args.demo / 'train' / name[6:]}" in a), [])
        steps = steps_of(argv) if name.startswith("train-") else None
        rate = engine_rate(args.demo / "train" / name[6:]) if steps else None
        rows.append((name, group_of(name), seconds, steps, rate))
    total = sum(r[2] for r in rows)
    print(f"demo {args.demo}: {total:.0f} s over {len(rows)} stages")
    print(f"  {'stage':34s} {'group':19s} {'s':>7s} {'share':>6s} {'steps':>6s} {'s/step':>7s} {'loop steps/s':>12s}")
    for name, group, seconds, steps, rate in rows:
        per = f"{seconds / steps:7.3f}" if steps else f"{'':7s}"
        print(f"  {name:34s} {group:19s} {seconds:7.1f} {100 * seconds / total:5.1f}% {steps or '':>6} {per} "
              f"{'' if rate is None else f'{rate:12.2f}'}")
    print("  by group:")
    for group in dict.fromkeys(r[1] for r in rows):
        s = sum(r[2] for r in rows if r[1] == group)
        n = sum(r[3] or 0 for r in rows if r[1] == group)
        print(f"  {group:34s} {s:7.1f} s {100 * s / total:5.1f}%" + (f"  {n} steps, {s / n:.3f} s a step" if n else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
