#!/usr/bin/env python3
"""Remake the manual's figures (docs/img/): see `python scripts/figures.py --list`."""

import sys

from stack.cli.figures import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
