"""Parameter abuse through the parameter services (``rcl_interfaces/srv/SetParameters`` and ``...Atomically``),
as any peer in the DDS domain can do it: wrong types, NaN, ±inf, out of range, unknown names, huge strings,
start-up-only parameters. Each is rejected with a reason, the node stays alive, every value is unchanged.

The driver's ``port`` given pyserial URLs (``spy://``, ``socket://``, ``rfc2217://``, ``loop://``, ``alt://``):
configure fails, no file is created, no TCP connection reaches a listener of the test's own.
"""
from __future__ import annotations

import math
import os
import socket
import stat
import threading
import time

import pytest
from rcl_interfaces.msg import Log, Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters, SetParametersAtomically
from rclpy.parameter import Parameter as RclpyParameter

from faults.support_faults import CAL_DIR, CONTROLLER_NAMESPACE, by_id, good_profile, reliable, wait_started
from rollflap_ros.msg import DownstrokeProfile, RollCommand, StrokeResult
from rollflap_ros.srv import PlanRoll
from support import wait_for_match

pytestmark = pytest.mark.ros
HUGE = "x" * 1_000_000
T = ParameterType


def value(kind: int, v=None) -> ParameterValue:
    field = {T.PARAMETER_BOOL: "bool_value", T.PARAMETER_INTEGER: "integer_value", T.PARAMETER_DOUBLE: "double_value",
             T.PARAMETER_STRING: "string_value", T.PARAMETER_BYTE_ARRAY: "byte_array_value",
             T.PARAMETER_BOOL_ARRAY: "bool_array_value", T.PARAMETER_INTEGER_ARRAY: "integer_array_value",
             T.PARAMETER_DOUBLE_ARRAY: "double_array_value", T.PARAMETER_STRING_ARRAY: "string_array_value"}
    msg = ParameterValue(type=kind)
    if kind in field:
        setattr(msg, field[kind], v)
    return msg


def param(name: str, v: ParameterValue) -> Parameter:
    return Parameter(name=name, value=v)


WRONG_TYPES = [value(T.PARAMETER_STRING, "1.0"), value(T.PARAMETER_BYTE_ARRAY, [b"\x01"]),
               value(T.PARAMETER_DOUBLE_ARRAY, [1.0, 2.0]), value(T.PARAMETER_STRING_ARRAY, [HUGE]),
               value(T.PARAMETER_BOOL_ARRAY, [True]), value(T.PARAMETER_INTEGER_ARRAY, [2**63 - 1]),
               value(T.PARAMETER_NOT_SET)]


def hostile_values(spec) -> list[ParameterValue]:
    """Values that must be refused for a parameter declared like ``spec`` (a rollflap_ros ParamSpec)."""
    default = spec.default
    out = list(WRONG_TYPES)
    if isinstance(default, bool):
        out += [value(T.PARAMETER_STRING, "true"), value(T.PARAMETER_INTEGER, 1), value(T.PARAMETER_DOUBLE, 1.0)]
    elif isinstance(default, int):
        out += [value(T.PARAMETER_DOUBLE, float(default) + 0.5), value(T.PARAMETER_DOUBLE, math.nan),
                value(T.PARAMETER_BOOL, True), value(T.PARAMETER_INTEGER, 2**63 - 1),
                value(T.PARAMETER_INTEGER, -2**63)]
        if spec.low is not None:
            out += [value(T.PARAMETER_INTEGER, int(spec.low) - 1), value(T.PARAMETER_INTEGER, int(spec.high) + 1)]
    elif isinstance(default, float):
        out += [value(T.PARAMETER_DOUBLE, v) for v in (math.nan, math.inf, -math.inf, 1e300, -1e300)]
        # A whole number is taken as that float (issue 24 item 3): only one out of range is hostile. The margins are
        # wide: rclpy's range check has a 1e-6 relative tolerance.
        out += [value(T.PARAMETER_BOOL, False)]
        if spec.low is not None:
            out += [value(T.PARAMETER_DOUBLE, spec.low - max(1e-3, abs(spec.low) * 0.01)),
                    value(T.PARAMETER_DOUBLE, spec.high + max(1.0, abs(spec.high))),
                    value(T.PARAMETER_INTEGER, math.floor(spec.low - max(1.0, abs(spec.low)))),
                    value(T.PARAMETER_INTEGER, math.ceil(spec.high + max(1.0, abs(spec.high))))]
    elif isinstance(default, str):
        out = [v for v in out if v.type != T.PARAMETER_STRING]
        out += [value(T.PARAMETER_INTEGER, 3), value(T.PARAMETER_DOUBLE, math.nan), value(T.PARAMETER_BOOL, True)]
        if spec.choices:
            out += [value(T.PARAMETER_STRING, s) for s in ("", "banana", HUGE, spec.choices[0].upper(),
                                                           spec.choices[0] + " ", "\u00e9\u2603")]
    return out


UNKNOWN_NAMES = ["no_such_parameter", "x" * 10_000, "c_star.nested", "/c_star", "c_star ", "\u00e9", "a/b/c", "~"]


class ParameterAbuse:
    """Drives one node's parameter services and keeps score."""

    def __init__(self, peer, node_name: str, process) -> None:
        self.peer, self.node, self.process = peer, node_name, process
        self.tried = self.rejected = 0
        self.problems: list[str] = []

    def call(self, srv, suffix, request):
        response = self.peer.call(srv, f"/{self.node}/{suffix}", request, timeout=20.0)
        assert response is not None, (f"/{self.node}/{suffix} did not answer", self.process.output()[-3000:])
        return response

    def snapshot(self) -> dict:
        names = self.call(ListParameters, "list_parameters", ListParameters.Request()).result.names
        values = self.call(GetParameters, "get_parameters", GetParameters.Request(names=list(names))).values
        return dict(zip(names, values))

    def set(self, *parameters: Parameter):
        return self.call(SetParameters, "set_parameters", SetParameters.Request(parameters=list(parameters))).results

    def expect_refused(self, parameter: Parameter, *, why: str) -> None:
        self.tried += 1
        results = self.set(parameter)
        assert len(results) == 1, results
        shown = (f"{parameter.name[:30]!r} = type {parameter.value.type} "
                 f"{str(parameter.value)[:120]}")
        if results[0].successful:
            self.problems.append(f"{self.node}: {why} accepted: {shown}")
        elif not results[0].reason:
            self.problems.append(f"{self.node}: {why} refused without a reason: {shown}")
        else:
            self.rejected += 1

    def barrage(self, specs, *, skip=()) -> None:
        for spec in specs:
            if spec.name in skip:
                continue
            for v in hostile_values(spec):
                self.expect_refused(param(spec.name, v), why="hostile value")
        for name in UNKNOWN_NAMES:
            self.expect_refused(param(name, value(T.PARAMETER_DOUBLE, 1.0)), why="unknown name")
        self.expect_refused(param("use_sim_time", value(T.PARAMETER_STRING, "yes")), why="wrong type")


def assert_unchanged(before: dict, after: dict) -> None:
    changed = {k: (before.get(k), after.get(k)) for k in set(before) | set(after) if before.get(k) != after.get(k)}
    assert not changed, {k: (str(a)[:100], str(b)[:100]) for k, (a, b) in changed.items()}


def conclude(abuse: ParameterAbuse, *, figures, process, before: dict) -> None:
    """After a barrage: count it, and check the node is alive, every bad set was refused and no value changed."""
    after = abuse.snapshot()
    figures.add("parameter_sets_tried", abuse.tried)
    figures.add("inputs_tried", abuse.tried)
    figures.set("rejected_with_reason", abuse.rejected)
    assert process.proc.poll() is None, process.output()[-3000:]
    assert not abuse.problems, (len(abuse.problems), abuse.problems[:10])
    assert_unchanged(before, after)


def test_planner_refuses_every_hostile_parameter_and_keeps_every_value(planner, peer, figures):
    from rollflap_ros.planner_node import PLANNER_PARAMS

    process = planner()
    client = peer("planner_params")
    abuse = ParameterAbuse(client, "planner", process)
    before = abuse.snapshot()
    abuse.barrage(PLANNER_PARAMS)
    # Atomically: one good change with one bad one changes nothing.
    abuse.tried += 1
    atomic = abuse.call(SetParametersAtomically, "set_parameters_atomically", SetParametersAtomically.Request(
        parameters=[param("c_star", value(T.PARAMETER_DOUBLE, 2.0)), param("i_star", value(T.PARAMETER_DOUBLE,
                                                                                            math.nan))]))
    assert not atomic.result.successful and atomic.result.reason
    abuse.rejected += 1
    conclude(abuse, figures=figures, process=process, before=before)
    answer = client.call(PlanRoll, "/plan_roll", PlanRoll.Request(command=RollCommand(id=5, roll_angle=0.2)))
    assert answer is not None and answer.profile.command_id == 5 and answer.profile.feasible, answer
    figures.add("faults_survived", abuse.tried)


def test_planner_with_a_shipped_calibrations_speed_limit_answers_every_command_without_an_internal_error(
        planner, peer, figures):
    """Issue 13 item 4, as a user following the README does it: max_wing_speed = the calibration's max_speed, at
    run time and at start-up; then the forward-speed model near the longest duration. plan() must never raise: a
    stroke that the limit does not allow is "out of reach" with the reason."""
    process = planner("max_wing_speed:=8.0")
    client = peer("planner_limits")
    assert wait_started(client.wait, process, lambda: client.client(PlanRoll, "/plan_roll").service_is_ready()), \
        ("started with max_wing_speed 8 rad/s (the Maestro calibration's max_speed), the planner did not come up",
         process.proc.poll(), process.output()[-3000:])
    first = client.call(PlanRoll, "/plan_roll", PlanRoll.Request(command=RollCommand(id=1, roll_angle=0.1)))
    assert first is not None and process.proc.poll() is None, (
        "started with max_wing_speed 8 rad/s, the planner does not answer", process.proc.poll(),
        process.output()[-3000:])
    abuse = ParameterAbuse(client, "planner", process)
    answers, next_id = [], iter(range(100, 10_000))
    settings = [dict(max_wing_speed=5.0), dict(max_wing_speed=60.0), dict(max_wing_speed=0.0, u_star=1.5)]
    for setting in settings:
        results = abuse.set(*[RclpyParameter(k, value=v).to_parameter_msg() for k, v in setting.items()])
        abuse.tried += 1
        assert all(r.successful or r.reason for r in results), results
        durations = (0.1, 0.2) if "u_star" not in setting else (9.9,)
        for duration in durations:
            for roll in (0.05, 0.2, -0.4):
                command = RollCommand(id=next(next_id), roll_angle=roll, stroke_duration=duration)
                response = client.call(PlanRoll, "/plan_roll", PlanRoll.Request(command=command), timeout=30.0)
                assert response is not None, (setting, command, process.output()[-3000:])
                answers.append((setting, duration, roll, response.profile))
    figures.add("parameter_sets_tried", abuse.tried)
    figures.add("inputs_tried", len(answers) + abuse.tried)
    figures.add("answers", len(answers))
    assert process.proc.poll() is None, process.output()[-3000:]
    internal = [(s, d, r, p.reason[:120]) for s, d, r, p in answers if "internal error" in p.reason.lower()]
    assert not internal, (f"{len(internal)} of {len(answers)} answers are internal errors", internal[:6])
    wrong_id = [(p.command_id, s) for s, _, _, p in answers if not p.feasible and not p.reason]
    assert not wrong_id, wrong_id[:5]
    figures.add("faults_survived", len(answers))


def test_sim_refuses_every_hostile_parameter_and_start_up_only_changes(sim, peer, figures):
    from rollflap_ros.sim_node import SIM_PARAMS

    process = sim()
    client = peer("sim_params")
    abuse = ParameterAbuse(client, "sim", process)
    assert client.wait(lambda: client.endpoints("/roll_state", publishers=True), 20.0), process.output()
    before = abuse.snapshot()
    abuse.barrage(SIM_PARAMS)
    for name, v in (("time_mode", value(T.PARAMETER_STRING, "fast")),
                    ("physics_rate", value(T.PARAMETER_DOUBLE, 2000.0))):
        abuse.tried += 1
        results = abuse.set(param(name, v))
        assert not results[0].successful and results[0].reason, (name, results)
        abuse.rejected += 1
    # Combinations that are each in range but not together.
    for combination in ([("publish_rate", value(T.PARAMETER_DOUBLE, 5000.0))],
                        [("wing_min", value(T.PARAMETER_DOUBLE, 0.0)), ("wing_max", value(T.PARAMETER_DOUBLE, 0.0))]):
        abuse.tried += 1
        atomic = abuse.call(SetParametersAtomically, "set_parameters_atomically", SetParametersAtomically.Request(
            parameters=[param(n, v) for n, v in combination]))
        if atomic.result.successful:
            abuse.problems.append(f"sim: {combination} accepted")
        else:
            abuse.rejected += 1
    conclude(abuse, figures=figures, process=process, before=before)
    results = client.collect(StrokeResult, "/stroke_result", reliable())
    profiles = client.node.create_publisher(DownstrokeProfile, "/downstroke_profile", reliable())
    assert wait_for_match(client, profiles, timeout=10.0)
    profiles.publish(good_profile(7))
    assert client.wait(lambda: any(r.command_id == 7 for r in results.messages), 15.0), process.output()[-3000:]
    assert by_id(results.messages, "command_id")[7][0].status == "flown"
    figures.add("faults_survived", abuse.tried)


def test_controller_refuses_every_hostile_parameter_and_its_read_only_planner_node(controller, peer, figures):
    """The same barrage on roll_controller (the session's controller fixture, no rig): every hostile set refused with
    a reason, every value unchanged; ``planner_node`` is start-up only, so even a valid node name is refused at run
    time, alone or in an atomic set with a good change."""
    from rollflap_ros.controller_node import CONTROLLER_PARAMS

    client = peer("controller_params")
    node = f"{CONTROLLER_NAMESPACE.strip('/')}/roll_controller"
    abuse = ParameterAbuse(client, node, controller)
    assert wait_started(client.wait, controller,
                        lambda: client.client(ListParameters, f"/{node}/list_parameters").service_is_ready(), 60.0), \
        (controller.proc.poll(), controller.output()[-3000:])
    before = abuse.snapshot()
    assert set(before) >= {spec.name for spec in CONTROLLER_PARAMS}, sorted(before)
    abuse.barrage(CONTROLLER_PARAMS)
    for other in ("other_planner", "/rig_b/planner", "planner"):
        abuse.tried += 1
        results = abuse.set(param("planner_node", value(T.PARAMETER_STRING, other)))
        if results[0].successful or "read" not in results[0].reason.lower():
            abuse.problems.append(f"controller: planner_node := {other!r} at run time: {results[0]}")
        else:
            abuse.rejected += 1
    for bad in (param("planner_node", value(T.PARAMETER_STRING, "other_planner")),
                param("tolerance", value(T.PARAMETER_DOUBLE, math.nan))):
        abuse.tried += 1
        atomic = abuse.call(SetParametersAtomically, "set_parameters_atomically", SetParametersAtomically.Request(
            parameters=[param("c_star", value(T.PARAMETER_DOUBLE, 2.0)), bad]))
        if atomic.result.successful or not atomic.result.reason:
            abuse.problems.append(f"controller: c_star := 2 with {bad.name} {bad.value} atomically: {atomic.result}")
        else:
            abuse.rejected += 1
    # The refusals are the values', not the service's: a good value is taken (and put back).
    good = abuse.set(param("hold_time", value(T.PARAMETER_DOUBLE, 0.25)))
    assert good[0].successful, good
    assert abuse.snapshot()["hold_time"].double_value == 0.25
    assert abuse.set(param("hold_time", before["hold_time"]))[0].successful
    conclude(abuse, figures=figures, process=controller, before=before)
    assert "Traceback" not in controller.output(), controller.output()[-3000:]
    figures.add("faults_survived", abuse.tried)


# ---- the driver ----------------------------------------------------------------------------------------------------

class Listener:
    """A TCP listener on loopback that counts the connections it gets (socket:// and rfc2217:// must not reach it)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.connections = 0
        self.received = b""
        self._running = True
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while self._running:
            try:
                conn, _ = self.sock.accept()
            except (TimeoutError, socket.timeout, OSError):
                continue
            self.connections += 1
            conn.settimeout(0.2)
            try:
                self.received += conn.recv(4096)
            except OSError:
                pass
            conn.close()

    def close(self) -> None:
        self._running = False
        self._thread.join(2.0)
        self.sock.close()


def set_driver(client, **values) -> list:
    request = SetParameters.Request(parameters=[RclpyParameter(k, value=v).to_parameter_msg()
                                                for k, v in values.items()])
    setter = client.node.create_client(SetParameters, "/driver/set_parameters")
    assert setter.wait_for_service(timeout_sec=10.0)
    return client._call(setter, request).results


def test_driver_refuses_hostile_parameters_and_never_opens_a_url_port(device, driver, peer, tmp_path, figures):
    from rollflap_ros.driver_node import DRIVER_PARAMS

    rig = device("rig")
    client = driver(port="", backend="rig", calibration_file=str(CAL_DIR / "rig.yaml"))
    abuse = ParameterAbuse(peer("driver_params"), "driver", client.process)
    before = abuse.snapshot()
    # port, backend and calibration_file are strings read at configure (checked there): their turn comes below.
    abuse.barrage(DRIVER_PARAMS, skip=("port", "backend", "calibration_file"))
    for name in ("port", "calibration_file", "backend"):
        for v in WRONG_TYPES + [value(T.PARAMETER_INTEGER, 3), value(T.PARAMETER_DOUBLE, math.nan)]:
            if v.type != T.PARAMETER_STRING:
                abuse.expect_refused(param(name, v), why="wrong type")
    after = abuse.snapshot()
    assert client.process.proc.poll() is None, client.process.output()[-3000:]
    assert not abuse.problems, (len(abuse.problems), abuse.problems[:10])
    assert_unchanged(before, after)

    # String values that configure must refuse, with a reason, the node staying unconfigured and alive.
    listener = Listener()
    spy_file = tmp_path / "spy-hexdump.txt"
    regular = tmp_path / "not-a-tty.txt"
    regular.write_text("hello\n")
    ports = [f"spy://{rig.port}?file={spy_file}", f"spy://{rig.pty_path}?file={spy_file}&color",
             f"socket://127.0.0.1:{listener.port}", f"socket://localhost:{listener.port}?logging=debug",
             f"rfc2217://127.0.0.1:{listener.port}", "rfc2217://127.0.0.1:1", "loop://", "loop://?logging=debug",
             f"alt://{rig.port}?class=PosixPollSerial", str(regular), "/dev/null", str(tmp_path), HUGE,
             "/dev/" + "x" * 5000, rig.port + "\n"]
    refused = []
    try:
        for port in ports:
            results = set_driver(client, port=port, backend="rig", calibration_file=str(CAL_DIR / "rig.yaml"))
            abuse.tried += 1
            if not all(r.successful for r in results):
                assert all(r.reason for r in results if not r.successful), results
                refused.append(port)
                continue
            configured = client.transition("configure")
            if configured:
                client.transition("cleanup")
                abuse.problems.append(f"configure succeeded with port {port[:80]!r}")
            else:
                refused.append(port)
            assert client.state() == "unconfigured"
        time.sleep(0.3)
        connections, received = listener.connections, listener.received
    finally:
        listener.close()
    figures.add("parameter_sets_tried", abuse.tried)
    figures.add("inputs_tried", abuse.tried)
    figures.set("url_ports_refused", f"{len(refused)} of {len(ports)}")
    assert client.process.proc.poll() is None, client.process.output()[-3000:]
    assert not spy_file.exists(), (f"spy:// wrote {spy_file}", spy_file.read_text()[:300])
    assert connections == 0, f"{connections} TCP connection(s) reached the test's listener; it received {received!r}"
    assert not abuse.problems, abuse.problems
    # A device path configures, as before.
    set_driver(client, port=rig.port, backend="rig", calibration_file=str(CAL_DIR / "rig.yaml"))
    assert client.transition("configure"), client.process.output()[-3000:]
    figures.add("faults_survived", abuse.tried)


def test_driver_calibration_file_content_never_reaches_rosout_and_a_never_ending_file_does_not_hang_it(
        device, driver, tmp_path, figures):
    rig = device("rig")
    client = driver(port=rig.port, backend="rig", calibration_file="")
    logs = []
    client.node.create_subscription(Log, "/rosout", logs.append, reliable(1000))
    secret = "SECRET-7f3a9c-do-not-log"
    private = tmp_path / "private.yaml"
    private.write_text(f"backend: rig\njoints: [\n  {secret}: {{ unclosed\n")
    assert set_driver(client, calibration_file=str(private))[0].successful
    assert not client.transition("configure")
    client.wait(lambda: False, 1.0)
    leaked = [m.msg[:300] for m in logs if secret in m.msg]
    figures.add("inputs_tried", 2)
    assert not leaked, f"a private calibration file's content went to /rosout: {leaked}"
    # A file that never ends (a FIFO nobody writes; /dev/zero, a tty): configure must not block the node.
    fifo = tmp_path / "calibration.fifo"
    os.mkfifo(fifo)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert set_driver(client, calibration_file=str(fifo))[0].successful
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    future = client._change.call_async(ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE)))
    client.executor.spin_until_future_complete(future, timeout_sec=10.0)
    answered = future.done()
    if not answered:  # unblock it, so that the node can be stopped
        try:
            writer = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
            os.write(writer, b"backend: rig\n")
            os.close(writer)
        except OSError:
            pass
        client.executor.spin_until_future_complete(future, timeout_sec=10.0)
    assert answered, "configure with calibration_file = a FIFO blocked the driver (no answer within 10 s)"
    assert not future.result().success
    assert client.process.proc.poll() is None
    figures.add("faults_survived", 2)
