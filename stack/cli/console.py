"""What the scripts print besides their results: each warning as one line on stderr
(``prog: warning: …``), and no floating-point RuntimeWarning at all (a run that produces NaN
or inf is reported once, as a divergence with its time and cause, by the runner)."""

from __future__ import annotations

import contextlib
import sys
import warnings

import numpy as np


@contextlib.contextmanager
def one_line_warnings(prog: str):
    """Inside the block: warnings print as ``prog: warning: <message on one line>``;
    RuntimeWarnings and numpy's floating-point complaints are silent."""

    def show(message, category, filename, lineno, file=None, line=None):
        text = " ".join(str(message).split())
        print(f"{prog}: warning: {text}", file=sys.stderr if file is None else file)

    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.showwarning = show
        yield


def run_guarded(prog: str, body) -> int:
    """``body()``'s exit status, with signals turned into KeyboardInterrupt and warnings into
    one line each (:func:`one_line_warnings`); an interrupt before anything was written is one
    line ("interrupted (SIGINT); nothing written") and the signal's exit status; a user's
    mistake (StackError) or a file that cannot be written is one line and exit status 2. For a
    command that writes its outputs only at its end (identify.py, learn.py)."""
    from stack.cli.args import EXIT_USAGE
    from stack.errors import StackError
    from stack.output import interrupts

    with interrupts.handled(), one_line_warnings(prog):
        try:
            return body()
        except StackError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        except OSError as exc:
            print(f"{prog}: error: cannot write {exc.filename or ''}: {exc.strerror or exc}",
                  file=sys.stderr)
            return EXIT_USAGE
        except KeyboardInterrupt as exc:
            print(f"{prog}: interrupted ({interrupts.signal_name(exc)}); nothing written",
                  file=sys.stderr)
            return interrupts.exit_status(exc)
