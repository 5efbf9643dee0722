"""The live session without a browser: its reference, commands, push and record; and
``track.py --interactive`` run without a terminal (until --duration) and its bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from stack.errors import InvalidArgument
from stack.live.session import LiveSession, default_push_force
from stack.scenario import Scenario, build
from stack.sim.integrators import STEPS

ROOT = Path(__file__).resolve().parents[1]
TRACK = ROOT / "scripts" / "track.py"


def session(robot="two_link", space="task", **kw) -> LiveSession:
    return LiveSession(build(Scenario(robot=robot, space=space, duration=0.5, **kw)))


@pytest.mark.parametrize("robot, space", [("two_link", "task"), ("two_link", "joint"),
                                          ("ur5", "task"), ("panda", "task")])
def test_a_new_target_is_reached_and_the_reference_stays_continuous(robot, space):
    s = session(robot, space)
    assert np.allclose(s.q, s.robot.home) and np.allclose(s.target, s.home_target())
    s.advance_to(0.3)
    step = np.zeros(len(s.target))
    step[0] = 0.05 if space == "task" else 0.3
    assert s.set_target(s.target + step).accepted
    before = s.reference.at(s.t - 1e-9)
    after = s.reference.at(s.t + 1e-9)
    for a, b in zip(before[:3], after[:3]):  # q, v, a continuous across the replan
        assert np.allclose(a, b, atol=1e-6)
    s.advance_to(5.0)  # (the report's gains Kp = Kd = 4 on the 2-link arm: slow but sure)
    if space == "task":
        assert np.linalg.norm(s.task.x(s.q) - s.target) < 1e-3  # [m]
    else:
        assert np.linalg.norm(s.q - s.target) < 1e-3  # [rad]
    # the reference it followed kept the joint velocity limits
    v_ref = np.array([r.q for r in [row[5] for row in s._rows]])
    speed = np.abs(np.diff(v_ref, axis=0)) / s.dt
    assert np.all(speed <= np.minimum(s.limits.v_max, 3.0) + 1e-6)


def test_unreachable_and_out_of_limit_targets_are_refused_and_nothing_changes():
    s = session()
    before = s.target.copy()
    event = s.set_target([5.0, 0.0])  # 5 m from a 0.9 m arm
    assert not event.accepted and "unreachable" in event.note
    assert np.array_equal(s.target, before)
    event = s.set_target([np.nan, 0.0])
    assert not event.accepted and "finite" in event.note
    j = session("panda", "joint")
    q = j.robot.home.copy()
    q[3] = 0.5  # joint 4's upper limit is −0.0698 rad
    event = j.set_target(q)
    assert not event.accepted and "panda_joint4" in event.note
    assert [e.accepted for e in s.events + j.events] == [False, False, False]


def test_gains_change_from_the_next_step_and_bad_ones_are_refused():
    s = session()
    s.advance_to(0.1)
    assert s.set_gain("kp", 9.0).accepted
    s.advance_to(0.2)
    kp = np.array([row[8][0] for row in s._rows])
    assert np.all(kp[:10] == 4.0) and np.all(kp[10:] == 9.0)
    assert not s.set_gain("kp", -1.0).accepted and s.gain("kp") == 9.0
    assert not s.set_gain("ki", 1.0).accepted  # operational-space has kp, kd only


def test_a_push_is_the_stated_force_through_the_jacobian_for_its_duration():
    s = session()
    f = default_push_force(s.robot)
    mass = sum(s.robot.model.inertias[j].mass for j in range(1, s.robot.model.njoints))
    assert np.allclose(f, [0, 0, -0.2 * 9.81 * mass])
    s.advance_to(0.2)
    assert s.push().accepted
    q, v, t = s.q.copy(), s.v.copy(), s.t
    s.step()
    # the step equals the plant's step under the applied torque plus J_linᵀ f
    tau = s._rows[-1][3]
    J = pin.computeFrameJacobian(s.robot.model, s.robot.model.createData(), q,
                                 s.robot.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
    q1, v1 = STEPS["rk4"](s.plant, q, v, tau + J.T @ f, s.dt)
    assert np.allclose(s.q, q1, atol=1e-12) and np.allclose(s.v, v1, atol=1e-12)
    s.advance_to(t + 1.0)
    log = s.log()
    pushed = np.flatnonzero(np.any(log.extra["f_ext"] != 0, axis=1))
    assert len(pushed) == 10 and np.isclose(log.t[pushed[0]], t)
    assert np.allclose(log.extra["f_ext"][pushed], f)


def test_pause_reset_and_the_record():
    s = session()
    s.set_target(s.target + [0.05, 0.0])
    s.advance_to(0.5)
    s.pause()
    assert s.advance_to(5.0) == 0 and s.t == pytest.approx(0.5)
    s.resume()
    s.advance_to(0.6)
    s.reset()
    assert np.array_equal(s.q, s.robot.home) and np.array_equal(s.target, s.home_target())
    assert s.t == pytest.approx(0.6)  # the time goes on
    s.advance_to(0.7)
    log = s.log({"real_time_factor": 1.0})
    assert np.allclose(np.diff(log.t), s.dt)
    names, table = log.columns()
    assert names[-9:] == ["target1", "target2", "kp1", "kp2", "kd1", "kd2",
                          "f_ext1", "f_ext2", "f_ext3"]
    assert table.shape == (70, len(names))
    kinds = [e["kind"] for e in log.summary()["interactive"]["events"]]
    assert kinds == ["target", "pause", "resume", "reset"]


def test_a_pose_task_is_refused_with_what_to_give():
    with pytest.raises(InvalidArgument, match="--task position"):
        LiveSession(build(Scenario(robot="ur5", task="pose", duration=0.5)))


def run_track(*args, timeout=120):
    return subprocess.run([sys.executable, str(TRACK), *args], capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, timeout=timeout, cwd=ROOT)


def test_without_a_terminal_it_runs_for_duration_and_saves_the_session(tmp_path):
    out = tmp_path / "run"
    r = run_track("--interactive", "--duration", "1.5", "--out", str(out), "--html", "replay.html")
    assert r.returncode == 0, r.stderr
    assert "open http://127.0.0.1:" in r.stdout and "ended by duration" in r.stdout
    summary = json.loads((out / "summary.json").read_text())
    record = summary["interactive"]
    assert record["stopped_by"] == "duration" and record["simulated_time"] == pytest.approx(1.5)
    assert summary["steps"] == 150 and record["frames"] > 10
    for name in ("log.csv", "log.npz", "task_path.png", "torques.png", "replay.html"):
        assert (out / name).is_file(), name


@pytest.mark.parametrize("args, message", [
    (["--interactive", "--viz"], "drop --viz"),
    (["--interactive", "--zmq-url", "tcp://127.0.0.1:6000"], "drop --zmq-url"),
    (["--push-force", "1", "0", "0"], "add --interactive"),
    (["--interactive", "--robot", "ur5", "--task", "pose"], "--task position"),
])
def test_bad_interactive_input_is_one_line_and_exit_2(args, message, tmp_path):
    r = run_track(*args, "--duration", "1", "--out", str(tmp_path / "run"))
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_the_live_trace_pieces_join_without_a_gap():
    """Whatever the frame, the last older piece sent and the last recent piece meet at one
    point, and the recent piece ends on the newest position."""
    from stack.live.driver import TRACE_POINTS, _Trace

    class View:
        def __init__(self):
            self.sent = {}

        def set_trace(self, points, part=""):
            self.sent[part] = np.array(points)

    trace, view = _Trace(), View()
    for frame in range(1500):  # (past TRACE_POINTS: the oldest points are dropped)
        point = np.array([frame, 0.0, 0.0])
        trace.add(point)
        trace.send(view, frame)
        if frame % 5 == 0 and frame > 0:
            recent = view.sent["_recent"]
            assert np.array_equal(recent[-1], point)
            if "_old" in view.sent:
                assert recent[0][0] <= view.sent["_old"][-1][0]  # they meet: no gap
            else:
                assert recent[0][0] == 0  # (no older piece yet: the recent one is all)
            assert len(recent) <= 61 and len(trace.points) <= TRACE_POINTS


def test_a_viewer_that_dies_mid_session_ends_it_and_keeps_the_session():
    """The server stopped 1 s into a session: the drive ends ("viewer", with the message) and
    every step done so far is there to save."""
    import threading

    from stack.live.driver import drive
    from stack.viz.arm_view import ArmView
    from stack.viz.server import start_server
    from stack.viz.window import connect

    s = session()
    server = start_server()
    try:
        view = ArmView(s.robot, connect(server.zmq_url, timeout=1.0))
        threading.Timer(1.0, server.stop).start()
        record = drive(s, view, duration=30.0)
    finally:
        server.stop()
    assert record["stopped_by"] == "viewer" and "no answer" in record["viewer_error"]
    assert 50 < s.steps < 500
    log = s.log(record)
    assert len(log.t) == s.steps and log.summary()["interactive"]["stopped_by"] == "viewer"
