#!/usr/bin/env python3
"""Track a trajectory with one controller of the ladder: see `python scripts/track.py --help`."""

import sys

from stack.cli import plot_child  # (light: the plotting child forks before Pinocchio's import)

plots = plot_child.start_early(sys.argv[1:])

from stack.cli.track import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], prog="track.py", plots=plots))
