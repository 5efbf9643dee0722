#!/usr/bin/env python3
"""Sweep gains, model mismatch, initial offsets or dt: see `python scripts/sweep.py --help`."""

import sys

from stack.cli.sweep import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], prog="sweep.py"))
