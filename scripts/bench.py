#!/usr/bin/env python3
"""Benchmark the control step, the closed loop and batched rollouts against their floors."""

import argparse
import json
import sys

from stack.bench.rows import blocks, format_tables, run_all

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    parser.add_argument("--only", metavar="BLOCK", action="append",
                        choices=sorted(blocks()), help="measure only this block (repeatable): "
                        + ", ".join(sorted(blocks())))
    args = parser.parse_args()
    results = run_all(quick=args.quick, only=args.only)
    print(format_tables(results))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    sys.exit(0)
