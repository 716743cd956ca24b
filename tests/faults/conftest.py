"""Fixtures of the fault-injection suite: node processes (the installed executables), emulated devices, the test's
DDS peer, and the figures the suite collects for the README ("Reliability and safety").

The figures are written as JSON to ``$ROLLFLAP_FAULT_FIGURES`` if set, else ``<pytest basetemp>/fault-figures.json``,
and printed at the end of the run.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections import defaultdict

import pytest

from faults.support_faults import BAUD, CAL_DIR, CONTROLLER_NAMESPACE, DeviceProcess, Peer
from hil.driver_client import DriverClient, driver_args
from support import REPO, NodeProcess, installed_executable

_FIGURES: dict[str, dict] = defaultdict(dict)
_FIGURES_PATH: list[str] = []


class Figures:
    """Per-test figures: ``figures.add(key, n)`` sums, ``figures.set(key, value)`` records."""

    def __init__(self, test: str) -> None:
        self._row = _FIGURES[test]

    def add(self, key: str, n: int = 1) -> None:
        self._row[key] = self._row.get(key, 0) + n

    def set(self, key: str, value) -> None:
        self._row[key] = value


@pytest.fixture(scope="session")
def _figures_file(tmp_path_factory):
    path = os.environ.get("ROLLFLAP_FAULT_FIGURES") or str(tmp_path_factory.getbasetemp() / "fault-figures.json")
    _FIGURES_PATH.append(path)
    yield path
    _write_figures()


def _totals() -> dict:
    keys = ("inputs_tried", "messages_sent", "answers", "results", "faults_injected", "faults_survived", "lost",
            "setpoints_checked", "limit_violations", "bytes_of_garbage", "parameter_sets_tried")
    return {key: sum(row.get(key, 0) for row in _FIGURES.values() if isinstance(row.get(key, 0), int))
            for key in keys}


def _write_figures() -> None:
    if not _FIGURES_PATH:
        return
    with open(_FIGURES_PATH[0], "w") as handle:
        json.dump({"totals": _totals(), "tests": _FIGURES}, handle, indent=1, sort_keys=True, default=str)


@pytest.fixture
def figures(request, _figures_file):
    row = Figures(request.node.name)
    yield row
    _write_figures()


def pytest_terminal_summary(terminalreporter):
    if not _FIGURES:
        return
    _write_figures()
    terminalreporter.section("fault-injection figures")
    terminalreporter.write_line(f"written to {_FIGURES_PATH[0] if _FIGURES_PATH else '(nowhere)'}")
    terminalreporter.write_line("totals: " + json.dumps(_totals(), sort_keys=True))
    for test, row in _FIGURES.items():
        terminalreporter.write_line(f"{test}: " + json.dumps(row, sort_keys=True, default=str))


@pytest.fixture
def peer(ros_context):
    peers = []

    def make(name: str = "fault_peer") -> Peer:
        p = Peer(ros_context, f"{name}_{len(peers)}")
        peers.append(p)
        return p

    yield make
    for p in peers:
        p.close()


@pytest.fixture
def processes(start_process):
    """``processes(args, name)``: start_process, and at the end SIGINT to all of them at once (then start_process's
    own stop() finds them gone): one wind-down's wait instead of one per process."""
    started = []

    def start(args, name):
        process = start_process(args, name=name)
        started.append(process)
        return process

    yield start
    running = [p for p in started if p.proc.poll() is None]
    for p in running:
        p.proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + 15.0
    for p in running:
        try:
            p.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass  # start_process's stop() terminates it


def _model_node(processes, executable: str, name: str):
    """A starter of ``executable`` with the suite's model (C* = 1, t_f = 0.1 s) and ``name:=value`` overrides."""
    def start(*overrides: str):
        args = [installed_executable(executable), "--ros-args", "-p", "c_star:=1.0", "-p", "stroke_duration:=0.1"]
        for override in overrides:
            args += ["-p", override]
        return processes(args, name=name)

    return start


@pytest.fixture
def planner(processes):
    return _model_node(processes, "planner_node", "planner")


@pytest.fixture
def sim(processes):
    return _model_node(processes, "sim_node", "sim")


_CONTROLLER: list[NodeProcess] = []   # the session's controller process, once started
_LAST_CONTROLLER_TEST: list[str] = []  # node id of the last selected test that uses it


@pytest.fixture(scope="session")
def controller(tmp_path_factory):
    """One controller_node process (node ``roll_controller``) shared by the parameter barrage and the malformed goals
    (one start instead of one per file), stopped after the last selected test that uses it (below) so that it never
    idles through the rest of the run. No rig and no planner: neither is needed to refuse a parameter or a malformed
    goal, and a well-formed goal ends after ``roll_state_timeout`` (0.2 s) with "no roll_state". In a namespace of
    its own (CONTROLLER_NAMESPACE), its /diagnostics remapped there too, so that its /stroke_result reader (KEEP_ALL),
    its /downstroke_profile writer and its diagnostics never meet the other tests' nodes."""
    args = [installed_executable("controller_node"), "--ros-args", "-r", f"__ns:={CONTROLLER_NAMESPACE}",
            "-r", f"/diagnostics:={CONTROLLER_NAMESPACE}/diagnostics", "-p", "roll_state_timeout:=0.2"]
    process = NodeProcess(args, tmp_path_factory.mktemp("fault-controller") / "controller.log", cwd=REPO)
    _CONTROLLER.append(process)
    yield process
    process.stop()
    _CONTROLLER.clear()


@pytest.hookimpl(trylast=True)  # after -k/-m deselection
def pytest_collection_modifyitems(items):
    users = [item.nodeid for item in items if "controller" in getattr(item, "fixturenames", ())]
    _LAST_CONTROLLER_TEST[:] = users[-1:]


def pytest_runtest_teardown(item):
    if _CONTROLLER and _LAST_CONTROLLER_TEST == [item.nodeid]:
        _CONTROLLER[0].stop()  # the session fixture's own stop() later finds it gone


@pytest.fixture
def device(tmp_path):
    devices = []

    def start(kind: str, **options) -> DeviceProcess:
        d = DeviceProcess(kind, tmp_path / f"{kind}-tty-{len(devices)}", **options)
        devices.append(d)
        return d

    yield start
    for d in devices:
        d.stop()


@pytest.fixture
def driver(ros_context, processes):
    """``driver(dev, **params)``: a driver_node process on an emulated device and a DriverClient for it."""
    clients = []

    def start(dev: DeviceProcess | None = None, **params) -> DriverClient:
        if dev is not None:
            params = dict(port=dev.port, backend=dev.kind, baud=BAUD[dev.kind],
                          calibration_file=str(CAL_DIR / f"{dev.kind}.yaml"), **params)
        params.setdefault("settle_time", 0.05)
        params.setdefault("handshake_timeout", 3.0)  # generous: the emulator shares the machine with other tests
        process = processes(driver_args(**params), name="driver")
        if dev is not None:
            dev.wait_ready()  # the device process and the driver process start side by side
        client = DriverClient(ros_context, process, name=f"driver_fault_client_{len(clients)}")
        clients.append(client)
        return client

    yield start
    for client in clients:
        client.close()
