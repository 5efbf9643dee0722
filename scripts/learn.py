#!/usr/bin/env python3
"""Learn an arm's residual torque from its run logs: see `python scripts/learn.py --help`."""

import sys

from stack.cli.learn import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], prog="learn.py"))
