#!/usr/bin/env python3
"""Fill README.md's results sections from demo runs' ``summary.json`` (no hand-copied figures).

  python tools/readme_results.py --summary runs/demo/summary.json --name default --command "make demo"
  python tools/readme_results.py --summary runs/demo7/summary.json --name seed7 --command "depthseg demo --seed 7"

replaces the part of README.md between ``<!-- demo-results:NAME:start -->`` and ``<!-- demo-results:NAME:end -->``
(``--print`` prints the block instead).
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout without installing

from depthseg.errors import DepthsegError  # noqa: E402
from depthseg.io.atomic import atomic_write_text  # noqa: E402
from depthseg.pipeline.summary import replace_block, results_block  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--summary", type=Path, required=True, help="a demo's summary.json")
    p.add_argument("--name", required=True, help="the README section's name (demo-results:NAME markers)")
    p.add_argument("--command", required=True, help="the command that made the run, as the README states it")
    p.add_argument("--readme", type=Path, default=Path(__file__).resolve().parent.parent / "README.md")
    p.add_argument("--print", action="store_true", help="print the block instead of writing the README")
    args = p.parse_args(argv)
    try:
        summary = json.loads(args.summary.read_text(encoding="utf-8"))
        block = results_block(summary, args.command)
        if args.print:
            print(block)
            return 0
        atomic_write_text(args.readme, replace_block(args.readme.read_text(encoding="utf-8"), args.name, block,
                                                     str(args.readme)))
    except (OSError, json.JSONDecodeError, KeyError, DepthsegError) as e:
        print(f"readme_results: {args.summary}: {e}", file=sys.stderr)
        return 2
    print(f"{args.readme}: section {args.name!r} filled from {args.summary}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
