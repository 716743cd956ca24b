"""Recording throughput: `rollflap record` at the default rates, every published message written (issue 10, part 1).

A ``planner_node`` and a ``sim_node`` in real-time mode (500 Hz ``/roll_state`` and ``/joint_states``, 1 Hz
``/diagnostics``) run as child processes; this process sends a RollCommand every 0.5 s (so 2/s profiles, strokes and
results too) and records for ``--seconds`` with the installed ``rollflap record`` (a child process, as a user runs
it). At the same time a plain subscriber in this process, with the recorder's QoS and raw messages but writing
nothing, counts what it receives: the baseline.

"Published" comes from the publishers' own counters: DDS gives every sample of a writer a sequence number; the
recorder stores it in each MCAP message's ``sequence`` and, per publisher, the first and last one it received in
the file's ``rollflap_ros/recording`` metadata; the baseline keeps each message's publisher and number too. Per topic
(summed over its publishers: /diagnostics has two, the planner and the sim):

* published: the sequence numbers from the first to the last message the recorder got from each publisher;
* recorded: the messages in the file (counted in the file); lost = published - recorded (gaps in the recording);
* baseline: the messages of those same ranges the plain subscriber got; recorded/baseline is the ratio;
* head/tail: messages the baseline saw published after the recorder started but before its first message from that
  publisher (the time DDS takes to match a new reader), or before it stopped but after its last; not counted as lost.

Also: the file size, the recorder's CPU time (its rusage), its largest writer queue, and the sim's own timer rate
(from its /diagnostics): under load the sim publishes below 500 Hz, which is not a loss.

Exit status 1 if any topic lost a message inside the recording or the recorder did not exit 0.
``python bench/bench_record.py --seconds 600`` is the issue's 10-minute run. ``--time-mode fast`` lets the sim run as
fast as it can (a stress test beyond the default rates); ``--publish-rate`` sets its state rate (≤ 1000 Hz).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rollflap_ros.harness.isolation import isolate_ros_environment  # noqa: E402
from rollflap_ros.harness.node_process import NodeProcess, installed_executable, package_prefix  # noqa: E402

COMMAND_PERIOD = 0.5  # s: RollCommands at 2/s
COMMAND_ROLL_DEG = 20.0


class Baseline:
    """A plain subscriber on every recorded topic: counts, with each message's publisher sequence number and source
    timestamp, nothing written. Also publishes the RollCommands."""

    def __init__(self, context) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        from rollflap_ros.messages import RELIABLE_QOS
        from rollflap_ros.msg import RollCommand
        from rollflap_ros.recording import DEFAULT_TOPICS, _message_class

        self.node = rclpy.create_node("bench_record_baseline", context=context)
        # topic -> publisher gid (hex) -> [(sequence number, source timestamp [ns])]
        self.seen: dict[str, dict[str, list[tuple[int, int]]]] = {}
        for spec in DEFAULT_TOPICS:  # the recorder's QoS, so that the two differ only in writing
            topic = self.node.resolve_topic_name(spec.name)
            self.seen[topic] = {}
            qos = QoSProfile(history=HistoryPolicy.KEEP_ALL if spec.keep_all else HistoryPolicy.KEEP_LAST,
                             depth=1000, durability=DurabilityPolicy.VOLATILE,
                             reliability=ReliabilityPolicy.RELIABLE if spec.reliable else ReliabilityPolicy.BEST_EFFORT)
            self.node.create_subscription(_message_class(spec.type_name), topic, self._counter(self.seen[topic]), qos,
                                          raw=True)
        self._commands = self.node.create_publisher(RollCommand, "/roll_command", RELIABLE_QOS)
        self._next_id = 1
        self.sending = False
        self.node.create_timer(COMMAND_PERIOD, self._command)
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    @staticmethod
    def _counter(by_publisher: dict[str, list[tuple[int, int]]]):
        def on_message(data: bytes, info: dict) -> None:
            gid = info["publisher_gid"]["data"].hex() if info.get("publisher_gid") else ""
            entries = by_publisher.get(gid)
            if entries is None:
                entries = by_publisher[gid] = []
            entries.append((info["publication_sequence_number"] or 0, info["source_timestamp"]))

        return on_message

    def _command(self) -> None:
        if not self.sending:
            return
        from rollflap_ros.msg import RollCommand

        sign = 1.0 if self._next_id % 2 else -1.0
        msg = RollCommand(id=self._next_id, roll_angle=math.radians(sign * COMMAND_ROLL_DEG), stroke_duration=0.0)
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self._commands.publish(msg)
        self._next_id += 1

    def _spin(self) -> None:
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.05)

    def planner_listening(self) -> bool:
        return self._commands.get_subscription_count() >= 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self._executor.remove_node(self.node)
        self.node.destroy_node()


def _read_back(path: Path) -> tuple[dict[str, int], dict[str, str], list[dict]]:
    """Messages per topic counted in the file; its final recording metadata; the sim's /diagnostics values."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from rollflap_ros.recording import RECORDING_METADATA

    counts: dict[str, int] = {}
    diagnostics: list[dict] = []
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _ in reader.iter_messages(log_time_order=False):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        for _, _, _, decoded in reader.iter_decoded_messages(topics=["/diagnostics"], log_time_order=False):
            diagnostics += [{kv.key: kv.value for kv in status.values} for status in decoded.status
                            if status.hardware_id == "sim"]
        metadata = next(dict(r.metadata) for r in reader.iter_metadata() if r.name == RECORDING_METADATA)
    return counts, metadata, diagnostics


def run(*, seconds: float, compression: str, publish_rate: float, time_mode: str) -> int:
    isolate_ros_environment()
    import rclpy

    workdir = Path(tempfile.mkdtemp(prefix="rollflap-bench-record-"))
    params = package_prefix() / "share" / "rollflap_ros" / "launch" / "rollflap.yaml"
    sim_args = ["-p", f"publish_rate:={publish_rate}", "-p", f"time_mode:={time_mode}"]
    nodes = [NodeProcess([installed_executable(name), "--ros-args", "--params-file", str(params), *extra],
                         workdir / f"{name}.log") for name, extra in (("planner_node", []), ("sim_node", sim_args))]
    context = rclpy.context.Context()
    rclpy.init(context=context)
    baseline = Baseline(context)
    status = 1
    try:
        deadline = time.monotonic() + 60.0
        while not (baseline.planner_listening() and baseline.seen["/roll_state"]):
            if time.monotonic() > deadline:
                raise RuntimeError(f"planner or sim did not come up; logs in {workdir}")
            time.sleep(0.1)
        baseline.sending = True
        time.sleep(2.0)  # strokes under way before the recording starts, as in a lab
        out = workdir / "bench.mcap"
        log = open(workdir / "record.log", "w")
        recorder = subprocess.Popen([str(package_prefix() / "bin" / "rollflap"), "record", "--out", str(out),
                                     "--duration", str(seconds), "--compression", compression],
                                    stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
        _, wait_status, usage = os.wait4(recorder.pid, 0)
        recorder.returncode = os.waitstatus_to_exitcode(wait_status)
        log.close()
        time.sleep(1.0)  # the baseline keeps counting past the recorder's end (tail)
        baseline.sending = False
        status = report(out=out, publish_rate=publish_rate, time_mode=time_mode, compression=compression,
                        usage=usage,
                        returncode=recorder.returncode, baseline=baseline, log_path=workdir / "record.log")
    finally:
        baseline.close()
        rclpy.shutdown(context=context)
        for node in nodes:
            node.stop()
    if status == 0:
        shutil.rmtree(workdir, ignore_errors=True)
    else:
        print(f"logs and the recording kept in {workdir}")
    return status


def report(*, out: Path, publish_rate: float, time_mode: str, compression: str, usage, returncode: int,
           baseline: Baseline,
           log_path: Path) -> int:
    print(log_path.read_text().strip().splitlines()[-1])
    counts, metadata, diagnostics = _read_back(out)
    start_ns, end_ns = int(metadata["start_time_ns"]), int(metadata["end_time_ns"])
    elapsed = float(metadata["duration_s"])
    header = (f"{'topic':<20} {'published':>10} {'recorded':>9} {'lost':>5} {'baseline':>9} {'lost':>5} "
              f"{'head':>5} {'tail':>5} {'rate[Hz]':>9} {'rec/base':>9}")
    print(f"\nrecording {elapsed:.1f} s (sim_node {time_mode}, publish_rate {publish_rate:g} Hz of sim time; "
          f"RollCommand every {COMMAND_PERIOD} s), compression {compression}")
    print(header)
    total = {"published": 0, "recorded": 0, "baseline": 0}
    lost_any = False
    for topic, by_publisher in baseline.seen.items():
        ranges = {p["gid"]: (p["first"], p["last"]) for p in json.loads(metadata[f"publishers:{topic}"])}
        published = sum(last - first + 1 for first, last in ranges.values())
        recorded = counts.get(topic, 0)
        n_base = head = tail = 0
        for gid, entries in by_publisher.items():
            seen = np.asarray(entries, dtype=np.int64).reshape(-1, 2)
            first, last = ranges.get(gid, (np.iinfo(np.int64).max, np.iinfo(np.int64).max))
            n_base += int(np.unique(seen[(seen[:, 0] >= first) & (seen[:, 0] <= last), 0]).size)
            head += int(np.sum((seen[:, 1] >= start_ns) & (seen[:, 0] < first)))
            tail += int(np.sum((seen[:, 1] <= end_ns) & (seen[:, 0] > last)))
        lost = published - recorded
        lost_any |= lost != 0
        ratio = recorded / n_base if n_base else math.nan
        print(f"{topic:<20} {published:>10} {recorded:>9} {lost:>5} {n_base:>9} {published - n_base:>5} "
              f"{head:>5} {tail:>5} {recorded / elapsed:>9.1f} {ratio:>9.4f}")
        total["published"] += published
        total["recorded"] += recorded
        total["baseline"] += n_base
    ratio = total["recorded"] / total["baseline"] if total["baseline"] else math.nan
    print(f"{'total':<20} {total['published']:>10} {total['recorded']:>9} "
          f"{total['published'] - total['recorded']:>5} {total['baseline']:>9} "
          f"{total['published'] - total['baseline']:>5} {'':>5} {'':>5} {total['recorded'] / elapsed:>9.1f} "
          f"{ratio:>9.4f}")
    same = all(metadata[f"received:{t}"] == metadata[f"written:{t}"] for t in baseline.seen)
    cpu = usage.ru_utime + usage.ru_stime
    size = out.stat().st_size
    rates = [float(d["timer_rate_hz"]) for d in diagnostics if "timer_rate_hz" in d]
    print(f"\nfile {size / 1e6:.2f} MB ({size / elapsed / 1e3:.1f} kB/s); recorder CPU {cpu:.1f} s = "
          f"{100 * cpu / elapsed:.1f} % of one core (incl. its ~2 s start-up), max RSS {usage.ru_maxrss / 1024:.0f} MB;"
          f" writer queue max {metadata['max_queue']}; received == written on every topic: {'yes' if same else 'NO'};"
          f" sequence gaps seen by the recorder: {sum(int(metadata[f'missed:{t}']) for t in baseline.seen)}")
    if rates:
        print(f"sim physics timer (its /diagnostics, {len(rates)} reports): median {np.median(rates):.0f} Hz, "
              f"min {min(rates):.0f} Hz (1 kHz physics; /roll_state every {round(1000 / publish_rate)} ticks)")
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs; "
          f"recorder exit status {returncode}")
    return 0 if returncode == 0 and not lost_any and same else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0, help="recording length [s] (default 60)")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    parser.add_argument("--publish-rate", type=float, default=500.0,
                        help="the sim's /roll_state and /joint_states rate [Hz] (default 500, the default rate; "
                             "up to 1000, its physics rate, for headroom)")
    parser.add_argument("--time-mode", choices=("realtime", "fast"), default="realtime",
                        help="the sim's time_mode: realtime (the default rates) or fast (as fast as it can: a "
                             "stress test of the recorder, /roll_state far above 500 Hz of wall time)")
    args = parser.parse_args(argv)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    return run(seconds=args.seconds, compression=args.compression, publish_rate=args.publish_rate,
               time_mode=args.time_mode)


if __name__ == "__main__":
    sys.exit(main())
