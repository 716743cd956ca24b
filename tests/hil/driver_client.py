"""A client for the ``driver`` lifecycle node over real DDS (lifecycle services, e-stop, collectors)."""
from __future__ import annotations

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import Log
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from rollflap_ros.msg import DownstrokeProfile, RollCommand, RollState, StrokeResult
from support import Collector, installed_executable, spin_until, wait_for_match

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
DRIVER_DIAGNOSTICS = "rollflap_ros: driver"  # the DiagnosticStatus name of the driver's /diagnostics
TRANSITIONS = {"configure": Transition.TRANSITION_CONFIGURE, "activate": Transition.TRANSITION_ACTIVATE,
               "deactivate": Transition.TRANSITION_DEACTIVATE, "cleanup": Transition.TRANSITION_CLEANUP}


def driver_args(**params) -> list[str]:
    args = [installed_executable("driver_node"), "--ros-args"]
    for name, value in params.items():
        args += ["-p", f"{name}:={value if value != '' else chr(39) * 2}"]
    return args


class DriverClient:
    """A test node for the ``/driver`` process ``process``: collectors of its topics, publishers to it, its services.

    Once constructed, the driver's services answer and this client's ``/wing_commands`` and ``/downstroke_profile``
    publishers have matched the driver's subscriptions: what is published to the driver from then on reaches it
    (``/roll_command`` goes to a planner: a test that starts one waits for it with :func:`support.wait_for_match`).
    :meth:`close` when done.
    """

    def __init__(self, context, process, name="driver_test_client"):
        self.process = process
        self.node = rclpy.create_node(name, context=context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.states, self.joints, self.results, self.diagnostics = Collector(), Collector(), Collector(), Collector()
        self.profiles_seen, self.rosout = Collector(), Collector()
        self.node.create_subscription(RollState, "/roll_state", self.states, qos_profile_sensor_data)
        self.node.create_subscription(JointState, "/joint_states", self.joints, qos_profile_sensor_data)
        self.node.create_subscription(StrokeResult, "/stroke_result", self.results, QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics, 10)
        self.node.create_subscription(DownstrokeProfile, "/downstroke_profile", self.profiles_seen, QOS)
        self.node.create_subscription(Log, "/rosout", self.rosout, QOS)
        self.profiles = self.node.create_publisher(DownstrokeProfile, "/downstroke_profile", QOS)
        self.commands = self.node.create_publisher(RollCommand, "/roll_command", QOS)
        self.wing_commands = self.node.create_publisher(JointState, "/wing_commands", 10)
        self._change = self.node.create_client(ChangeState, "/driver/change_state")
        self._get = self.node.create_client(GetState, "/driver/get_state")
        self._estop = self.node.create_client(Trigger, "/driver/estop")
        self._set_parameters = self.node.create_client(SetParameters, "/driver/set_parameters")
        assert self._change.wait_for_service(timeout_sec=20.0), process.output()
        assert self._get.wait_for_service(timeout_sec=10.0), process.output()
        # The driver subscribes from its start, but its services answering says nothing of those subscriptions: on a
        # busy machine a setpoint streamed right after activate went out before they had matched, and was lost.
        # The driver's side has matched them once it answers a call of this client's: discovery announces a
        # participant's writers in order, these before the service clients. The profiles publisher also matches
        # this client's own /downstroke_profile subscription.
        assert wait_for_match(self, self.wing_commands, subscriber="/driver", timeout=20.0), process.output()
        assert wait_for_match(self, self.profiles, count=2, subscriber="/driver", timeout=20.0), process.output()

    def wait(self, predicate, timeout: float) -> bool:
        return spin_until(self.node, predicate, timeout=timeout, executor=self.executor)

    def _call(self, client, request):
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=15.0)
        assert future.done(), self.process.output()
        return future.result()

    def transition(self, name: str) -> bool:
        return self._call(self._change, ChangeState.Request(transition=Transition(id=TRANSITIONS[name]))).success

    def state(self) -> str:
        return self._call(self._get, GetState.Request()).current_state.label

    def estop(self) -> Trigger.Response:
        assert self._estop.wait_for_service(timeout_sec=10.0)
        return self._call(self._estop, Trigger.Request())

    def set_parameters(self, **values) -> list:
        """Set driver parameters; the SetParametersResult of each."""
        assert self._set_parameters.wait_for_service(timeout_sec=10.0)
        request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
        return list(self._call(self._set_parameters, request).results)

    def profile(self, command_id: int, *, duration: float, sweep_right: float, sweep_left: float,
                peak: float = 0.5, predicted_roll: float = 0.0) -> DownstrokeProfile:
        """Publish a feasible DownstrokeProfile (angles rad, duration s) straight to the driver; return it."""
        msg = DownstrokeProfile(command_id=command_id, feasible=True, profile="triangular", stroke_duration=duration,
                                sweep_right=sweep_right, sweep_left=sweep_left, peak_time_right=peak,
                                peak_time_left=peak, requested_roll=predicted_roll, predicted_roll=predicted_roll,
                                predicted_roll_rate=0.0)
        self.profiles.publish(msg)
        return msg

    def result_for(self, command_id: int, timeout: float):
        """The StrokeResult with ``command_id`` (waits for it), or None."""
        def found():
            return next((r for r in self.results.messages if r.command_id == command_id), None)
        self.wait(lambda: found() is not None, timeout)
        return found()

    def diag_value(self, key: str, default: str = "") -> str:
        return self.diag()[2].get(key, default)

    def stream(self, right: float, left: float) -> None:
        self.wing_commands.publish(JointState(name=["right_wing_flap", "left_wing_flap"], position=[right, left]))

    def diag(self) -> tuple[int, str, dict]:
        """(level, message, values) of the driver's latest /diagnostics status (other nodes publish there too)."""
        status = next((s for msg in reversed(self.diagnostics.messages) for s in msg.status
                       if s.name == DRIVER_DIAGNOSTICS), None)
        if status is None:
            return -1, "", {}
        level = status.level if isinstance(status.level, int) else int.from_bytes(status.level, "little")
        return level, status.message, {kv.key: kv.value for kv in status.values}

    def close(self) -> None:
        """Shut the executor down, then destroy the node: the order rclpy supports.

        An executor never shut down keeps its guard conditions and the generator of its last wait (with the
        entities of that wait entered) until the garbage collector frees them, at an arbitrary later instant: after
        this context's shutdown, or inside another test's rclpy call. :meth:`Executor.shutdown` releases them and
        its nodes now. No thread spins this executor (the test thread does, through :meth:`wait`): none to join.
        """
        self.executor.shutdown(timeout_sec=5.0)
        self.node.destroy_node()
