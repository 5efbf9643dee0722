#!/usr/bin/env python3
"""Recover an aborted run's log from its journal: see `python scripts/recover.py --help`."""

import sys

from stack.cli.recover import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], prog="recover.py"))
