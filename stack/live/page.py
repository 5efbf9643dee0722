"""The page's side of a live run: controls and readouts in Meshcat's own panel (dat.GUI).

Each control is a meshcat ``set_control`` command; its callback (JavaScript the page evaluates)
sends ``{"type": "control", "name", "value"}`` back over the page's websocket, which our
launcher queues (:mod:`stack.viz.meshcat_server`) and :meth:`Panel.poll` fetches. Sliders
fire while they are dragged; every value is a command.

Controls: one slider per target coordinate (task: ``target x [m]``...; joint: ``<joint>
[rad]``), one per gain (``kp``, ``kd``, ``ki``... a value for every axis), three per world
obstacle (``<name> x [m]``, ``y``, ``z``: its centre, ± 0.3 × the arm's size about its start;
a refused move puts them back), the buttons ``push``, ``pause / resume`` and ``reset``;
readouts (number boxes the page shows and the run updates): ``error [mm]`` (task) or
``error [mrad]`` (joint), ``saturated joints`` (how many commands beyond their torque limit),
``real-time factor`` and ``time [s]``, and with collision checks ``closest [mm]`` (the
smallest signed distance over the pairs).
"""

from __future__ import annotations

import json

import numpy as np

__all__ = ["Panel", "button", "readout", "slider"]

PUSH, PAUSE, RESET = "push", "pause / resume", "reset"
CLOSEST = "closest [mm]"
TASK_AXES = {"planar": ("X", "Y"), "position": ("x", "y", "z")}


def _send(name: str) -> str:
    """The callback: send the control's value (null for a button) to the run."""
    key = json.dumps(name)
    return (f"(value) => this.connection.send(JSON.stringify({{type: 'control', name: {key}, "
            "value: (value === undefined ? null : value)}))")


def slider(name: str, value: float, lo: float, hi: float, step: float) -> dict:
    return {"type": "set_control", "name": name, "callback": _send(name), "value": float(value),
            "min": float(lo), "max": float(hi), "step": float(step)}


def button(name: str, *, open_panel: bool = False) -> dict:
    """A button (no "value" key: meshcat's viewer then makes a button of the callback); with
    ``open_panel`` its callback, evaluated once as the control is added, also opens the panel
    (meshcat's starts closed on a small page)."""
    callback = _send(name)
    if open_panel:
        callback = f"(() => {{ this.gui.open(); return {callback}; }})()"
    return {"type": "set_control", "name": name, "callback": callback}


def readout(name: str, value: float, step: float = 0.001) -> dict:
    """A number box the run updates (no min/max: dat.GUI shows a box, not a slider; the step
    sets the digits shown, which dat.GUI would otherwise take from the first value)."""
    return {"type": "set_control", "name": name, "callback": "() => {}", "value": float(value),
            "step": float(step)}


def show(name: str, value: float) -> dict:
    """A new value in a control, without running its callback."""
    return {"type": "set_control_value", "name": name, "value": float(value),
            "invoke_callback": False}


def _number(value) -> float | None:
    """A slider's value as a float (±inf for an integer beyond floats), or None when it is not
    a number (a string, a list, a boolean, null)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        return float(value)
    except OverflowError:  # (JSON carries integers of any size)
        return float("inf") if value > 0 else float("-inf")


def _step(lo: float, hi: float) -> float:
    """A slider step: about a thousandth of the range, rounded to 1, 2 or 5 × 10^k."""
    raw = (hi - lo) / 1000.0
    exp = np.floor(np.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10**exp >= raw:
            return float(m * 10**exp)
    return float(raw)


def position_of(session, index: int, axis: int) -> float:
    """Obstacle ``index``'s centre coordinate ``axis`` now [m]."""
    return float(session.obstacles.positions[index, axis])


class Panel:
    """The controls of one :class:`~stack.live.session.LiveSession` in a page.

    Parameters
    ----------
    session : the live session whose target, gains and state the controls change.
    window : a live viewer window with ``send_control`` and ``events`` (our launcher's).

    Attributes
    ----------
    targets : slider name → the target coordinate it moves (index).
    gains : slider name → gain name.
    obstacles : slider name → (obstacle index, axis 0..2) it moves.
    """

    def __init__(self, session, window):
        self.session, self.window = session, window
        self.targets: dict[str, int] = {}
        self.gains: dict[str, str] = {}
        self.obstacles: dict[str, tuple[int, int]] = {}
        self.error_name = "error [mm]" if session.space == "task" else "error [mrad]"
        self.error_scale = 1e3
        self._shown: dict[str, float] = {}

    def target_names(self) -> list[str]:
        s = self.session
        if s.space == "task":
            axes = TASK_AXES[s.task.kind]
            return [f"target {a} [m]" for a in axes]
        return [f"{name} [rad]" for name in s.robot.joint_names]

    def build(self) -> None:
        """Send every control, with the session's current values."""
        s, send = self.session, self.window.send_control
        lo, hi = s.target_range()
        for i, name in enumerate(self.target_names()):
            self.targets[name] = i
            send(slider(name, s.target[i], lo[i], hi[i], _step(lo[i], hi[i])))
        for gain in s.controller.gain_names:
            value = s.gain(gain)
            if not value > 0:
                continue  # (a zero gain has no scale to slide over)
            self.gains[gain] = gain
            send(slider(gain, value, value / 20.0, value * 5.0, _step(value / 20.0, value * 5)))
        if s.obstacles is not None:
            for i, ob in enumerate(s.obstacles.names):
                lo, hi = s.obstacles.slider_range(i)
                for axis, a in enumerate("xyz"):
                    name = f"{ob} {a} [m]"
                    self.obstacles[name] = (i, axis)
                    send(slider(name, s.obstacles.positions[i, axis], lo[axis], hi[axis],
                                _step(lo[axis], hi[axis])))
        if not s.kinematic:
            send(button(PUSH))
        send(button(PAUSE, open_panel=True))
        send(button(RESET))
        for name in (self.error_name, "saturated joints", "real-time factor", "time [s]"):
            send(readout(name, 0.0))
        if s.obstacles is not None:
            send(readout(CLOSEST, 0.0, 0.1))

    def poll(self) -> list:
        """Apply the page's commands since the last poll; returns (event, received) pairs
        (``received``: when the page's message reached the server, ``time.time()`` [s]).

        The target slider messages of one poll are merged: each coordinate takes its latest
        value and the target is set once (one inverse kinematics however many messages came:
        10⁴ unreachable targets in one frame took 41 ms each, 7 minutes of a frozen run);
        the messages merged away, and those a later ``reset`` supersedes, are refused events
        saying so. A slider value that is not a number, and a name the panel has no control
        of, are refused events too (the page's own controls send neither)."""
        done = []
        pending: dict[int, float] = {}  # target coordinate → its latest value this poll
        merged: list = []  # the target messages of ``pending``: (slider name, value, received)
        moves: dict[int, dict[int, float]] = {}  # obstacle → axis → its latest value
        moved: dict[int, list] = {}  # obstacle → its messages, as ``merged``
        for message in self.window.events():
            if not isinstance(message, dict):
                continue  # (the server queues only objects)
            name, value = message.get("name"), message.get("value")
            received = message.get("received")
            if not isinstance(name, str) or name not in self._names():
                done.append((self._refused("control", name, value, "no control of this name"),
                             received))
                continue
            if name in self.targets or name in self.gains or name in self.obstacles:
                number = _number(value)
                if number is None:
                    kind = ("target" if name in self.targets else
                            "gain" if name in self.gains else "obstacle")
                    done.append((self._refused(kind, name, value, "a slider takes a number"),
                                 received))
                elif name in self.obstacles:
                    i, axis = self.obstacles[name]
                    moves.setdefault(i, {})[axis] = number
                    moved.setdefault(i, []).append((name, number, received))
                elif name in self.targets:
                    pending[self.targets[name]] = number
                    merged.append((name, number, received))
                else:
                    done.append((self.session.set_gain(self.gains[name], number), received))
            elif name == PUSH:
                done.append((self.session.push(), received))
            elif name == PAUSE:
                s = self.session
                done.append((s.resume() if s.paused else s.pause(), received))
            elif name == RESET:
                done.extend(self._superseded(merged, "by a reset"))
                for messages in moved.values():
                    done.extend(self._superseded(messages, "by a reset", "obstacle"))
                pending.clear()
                moves.clear()
                moved.clear()
                done.append((self.session.reset(), received))
                self._show_targets()
        if merged:
            done.extend(self._superseded(merged[:-1], "by a later one in the same frame"))
            target = self.session.target.copy()
            for i, number in pending.items():
                target[i] = number
            done.append((self.session.set_target(target), merged[-1][2]))
        for i, axes in moves.items():
            messages = moved[i]
            done.extend(self._superseded(messages[:-1], "by a later one in the same frame",
                                         "obstacle"))
            position = self.session.obstacles.positions[i].copy()
            for axis, number in axes.items():
                position[axis] = number
            event = self.session.set_obstacle(i, position)
            done.append((event, messages[-1][2]))
            if not event.accepted:  # the sliders back where the obstacle stayed
                for name, (j, axis) in self.obstacles.items():
                    if j == i:
                        self.window.send_control(show(name, position_of(self.session, i, axis)))
        return done

    def _names(self) -> set:
        return {*self.targets, *self.gains, *self.obstacles, PUSH, PAUSE, RESET}

    def _refused(self, kind: str, name, value, note: str):
        """A refused event for a message the panel cannot apply (what it held, shortened)."""
        shown = value if value is None or isinstance(value, (int, float)) else repr(value)[:80]
        return self.session._event(kind, repr(name)[:80] if not isinstance(name, str)
                                   else name[:80], shown, False, note)

    def _superseded(self, messages: list, why: str, kind: str = "target") -> list:
        out = [(self._refused(kind, name, number, f"superseded {why}"), received)
               for name, number, received in messages]
        messages.clear()
        return out

    def _show_targets(self) -> None:
        for name, i in self.targets.items():
            self.window.send_control(show(name, self.session.target[i]))
        for name, (i, axis) in self.obstacles.items():  # (a reset puts them back too)
            self.window.send_control(show(name, position_of(self.session, i, axis)))

    def refresh(self, real_time_factor: float) -> None:
        """Update the readouts (only those whose shown value changed)."""
        s = self.session
        values = {
            self.error_name: round(s.tracking_error * self.error_scale, 3),
            "saturated joints": float(s.saturated),
            "real-time factor": round(real_time_factor, 3),
            "time [s]": round(s.t, 2),
        }
        if s.obstacles is not None:
            values[CLOSEST] = round(s.obstacles.closest(s.q)[0] * 1e3, 1)
        for name, value in values.items():
            if self._shown.get(name) != value:
                self.window.send_control(show(name, value))
                self._shown[name] = value
