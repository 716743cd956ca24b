"""Whole numbers for double parameters (issue 24 item 3), over real DDS: every node (planner, sim, driver,
roll_controller) started with an integer for a double parameter, by ``-p`` and by a parameters file (what a launch
argument becomes), runs and reports the float; ``set_parameters`` with an integer succeeds and reads back as a
double; an out-of-range integer is still refused with the reason; a bool or a string is still refused; an integer
parameter stays an integer."""
from __future__ import annotations

from dataclasses import dataclass

import pytest
import rclpy
import yaml
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters

from support import installed_executable, spin_until

pytestmark = pytest.mark.ros
T = ParameterType


@dataclass(frozen=True)
class Case:
    """One node and the double parameters it is given whole numbers for (each value an int)."""

    executable: str
    node: str
    in_file: tuple[str, int]       # given in a --params-file at start-up
    on_command_line: tuple[str, int]  # given with -p at start-up
    set_later: tuple[str, int]     # set through the parameter service
    out_of_range: tuple[str, int]  # an integer outside the declared range
    integer_param: tuple[str, int] | None = None  # an INTEGER parameter: stays one


CASES = [
    Case("planner_node", "planner", in_file=("c_star", 2), on_command_line=("max_wing_speed", 60),
         set_later=("c_star", 3), out_of_range=("c_star", -1)),
    # physics_rate is start-up only (read-only): a whole number at start-up is all a user can give it.
    Case("sim_node", "sim", in_file=("c_star", 2), on_command_line=("physics_rate", 2000),
         set_later=("publish_rate", 250), out_of_range=("publish_rate", 0), integer_param=("noise_seed", 3)),
    Case("driver_node", "driver", in_file=("stream_rate", 250), on_command_line=("watchdog_timeout", 1),
         set_later=("settle_time", 1), out_of_range=("settle_time", 6), integer_param=("telemetry_rate", 250)),
    Case("controller_node", "roll_controller", in_file=("result_timeout", 5), on_command_line=("hold_time", 2),
         set_later=("planner_timeout", 20), out_of_range=("planner_timeout", 1000),
         integer_param=("max_strokes", 4)),
]


def _value(kind: int, v) -> ParameterValue:
    field = {T.PARAMETER_BOOL: "bool_value", T.PARAMETER_INTEGER: "integer_value",
             T.PARAMETER_DOUBLE: "double_value", T.PARAMETER_STRING: "string_value"}[kind]
    msg = ParameterValue(type=kind)
    setattr(msg, field, v)
    return msg


class Params:
    """A test-side client of one node's parameter services."""

    def __init__(self, context, fqn: str) -> None:
        self.node = rclpy.create_node("int_params_client", context=context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.fqn = fqn
        self._get = self.node.create_client(GetParameters, f"{fqn}/get_parameters")
        self._set = self.node.create_client(SetParameters, f"{fqn}/set_parameters")

    def ready(self, timeout: float) -> bool:
        return spin_until(self.node, lambda: self._get.service_is_ready() and self._set.service_is_ready(),
                          timeout=timeout, executor=self.executor)

    def call(self, client, request, timeout: float = 20.0):
        future = client.call_async(request)
        assert spin_until(self.node, future.done, timeout=timeout, executor=self.executor), client.srv_name
        return future.result()

    def get(self, name: str) -> ParameterValue:
        return self.call(self._get, GetParameters.Request(names=[name])).values[0]

    def set(self, name: str, value: ParameterValue):
        return self.call(self._set, SetParameters.Request(parameters=[Parameter(name=name, value=value)])).results[0]

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()


def assert_double(value: ParameterValue, expected: float, where: str) -> None:
    assert value.type == T.PARAMETER_DOUBLE, (where, value)
    assert value.double_value == expected and isinstance(value.double_value, float), (where, value)


@pytest.mark.parametrize("case", CASES, ids=[c.node for c in CASES])
def test_a_node_takes_whole_numbers_for_its_double_parameters_at_start_up_and_at_run_time(case, ros_context,
                                                                                         start_process, tmp_path):
    namespace = f"/int_params_{case.node}"
    params_file = tmp_path / "params.yaml"
    # As a launch file's parameters dict (a launch argument c_star:=2) reaches the node: a YAML int in a file.
    params_file.write_text(yaml.safe_dump({"/**": {"ros__parameters": {case.in_file[0]: case.in_file[1]}}}))
    name, number = case.on_command_line
    process = start_process([installed_executable(case.executable), "--ros-args", "-r", f"__ns:={namespace}",
                             "-r", f"/diagnostics:={namespace}/diagnostics", "--params-file", str(params_file),
                             "-p", f"{name}:={number}"], name=case.node)
    params = Params(ros_context, f"{namespace}/{case.node}")
    try:
        assert params.ready(30.0), (process.proc.poll(), process.output()[-3000:])
        # Started with whole numbers: running, and each reads back as the float.
        for given, where in ((case.in_file, "params file"), (case.on_command_line, "-p")):
            assert_double(params.get(given[0]), float(given[1]), f"{given[0]} from the {where}")
        assert process.proc.poll() is None, process.output()[-3000:]

        # set_parameters with an integer: accepted, stored as a double.
        name, number = case.set_later
        result = params.set(name, _value(T.PARAMETER_INTEGER, number))
        assert result.successful, (name, result.reason)
        assert_double(params.get(name), float(number), f"{name} set to the integer {number}")

        # Still refused, with the reason, and nothing changes: an integer out of range, a bool, a string.
        bad_name, bad_number = case.out_of_range
        before = params.get(bad_name)
        refused = params.set(bad_name, _value(T.PARAMETER_INTEGER, bad_number))
        assert not refused.successful and "range" in refused.reason, (bad_name, bad_number, refused)
        for wrong in (_value(T.PARAMETER_BOOL, True), _value(T.PARAMETER_STRING, str(bad_number)),
                      _value(T.PARAMETER_STRING, "2")):
            refused = params.set(bad_name, wrong)
            assert not refused.successful and refused.reason, (bad_name, wrong, refused)
        assert params.get(bad_name) == before

        # An integer parameter is untouched: an integer is taken as one, a double still refused.
        if case.integer_param is not None:
            name, number = case.integer_param
            assert params.set(name, _value(T.PARAMETER_INTEGER, number)).successful
            value = params.get(name)
            assert value.type == T.PARAMETER_INTEGER and value.integer_value == number, value
            assert not params.set(name, _value(T.PARAMETER_DOUBLE, float(number))).successful

        if case.node == "driver":
            # The driver keeps a bad start-up value as a reason for configure to fail: the whole numbers are none.
            change = params.node.create_client(ChangeState, f"{namespace}/driver/change_state")
            assert spin_until(params.node, change.service_is_ready, timeout=20.0, executor=params.executor)
            answer = params.call(change, ChangeState.Request(
                transition=Transition(id=Transition.TRANSITION_CONFIGURE)))
            assert not answer.success  # no port given
            assert spin_until(params.node, lambda: "configure failed" in process.output(), timeout=10.0,
                              executor=params.executor), process.output()[-3000:]
            log = process.output()
            assert "port is empty" in log and "expecting type" not in log, log[-3000:]
        assert process.proc.poll() is None, process.output()[-3000:]
    finally:
        params.close()
