#!/usr/bin/env python3
"""Identify an arm's dynamic parameters: see `python scripts/identify.py --help`."""

import sys

from stack.cli.identify import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], prog="identify.py"))
