"""The command lines: :mod:`~stack.cli.args` (the flags both scripts share, their choices
built from the registries and constants), :mod:`~stack.cli.track` (``scripts/track.py``) and
:mod:`~stack.cli.sweep` (``scripts/sweep.py``). Each script is a few lines calling ``main``."""
