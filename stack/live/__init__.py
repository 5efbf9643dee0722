"""Live runs driven from a browser page: :mod:`stack.live.session` (the closed loop stepped on
demand, its commands and its record), :mod:`stack.live.page` (the page's controls and
readouts in Meshcat's panel) and :mod:`stack.live.driver` (the wall-clock pacing that joins
them)."""
