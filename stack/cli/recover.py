"""``recover.py OUT``: a run's log from the journal a process abort left in OUT
(:mod:`stack.output.journal`): OUT/log.npz of the steps reached, then the journal removed."""

from __future__ import annotations

import argparse
from pathlib import Path

from stack.cli.console import run_guarded
from stack.output.journal import write_recovered


def main(argv=None, prog: str = "recover.py") -> int:
    parser = argparse.ArgumentParser(
        prog=prog, description="Write OUT/log.npz (t, q, v, tau_cmd of the steps reached) "
                               "from the journal a run that was aborted left in OUT.")
    parser.add_argument("out", metavar="OUT", help="the run's output folder")
    args = parser.parse_args(argv)

    def body() -> int:
        path = write_recovered(Path(args.out))
        print(f"{prog}: wrote {path}")
        return 0

    return run_guarded(prog, body)
