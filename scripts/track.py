#!/usr/bin/env python3
"""Track a trajectory with one controller of the ladder: see `python scripts/track.py --help`."""

import sys

from stack.cli.track import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], prog="track.py"))
