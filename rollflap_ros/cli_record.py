"""``rollflap record [--out FILE.mcap]``: record the rig's topics and its nodes' parameters to an MCAP file.

The plain-machine equivalent of ``ros2 bag record -s mcap`` for this package (rosbag2 is not on PyPI), in the same
file layout, so the file opens in Foxglove, PlotJuggler and ``ros2 bag info``. By default it records every topic of
the package in ``--namespace`` (``roll_command``, ``downstroke_profile``, ``roll_state``, ``joint_states``,
``stroke_result``, ``wing_commands``) and ``/diagnostics``, plus the parameters of each rollflap node there. It stops
after ``--duration`` seconds, or on Ctrl-C or SIGTERM, writes out everything received, closes the file and prints
the counts per topic and ``recorded N messages on K topics in S s to FILE`` (exit status 0; 1 if the file could not
be written; 2 for bad arguments). Without ``--out`` it writes a new file in the current folder named after the
local date and time, ``rollflap_YYYY_MM_DD-HH_MM_SS.mcap`` (as ``ros2 bag record`` names its bags), never an
existing one.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from rollflap_ros.base import checks
from rollflap_ros.base.signals import StopRequest, catch_stop
from rollflap_ros.files.writing import check_output

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``record`` on an argparse sub-parser collection and return its parser."""
    from rollflap_ros.cli import ranged

    parser = subparsers.add_parser("record", help="record the rig's topics and parameters to an MCAP file",
                                   description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", metavar="FILE.mcap",
                        help="the MCAP file to write (default: a new rollflap_YYYY_MM_DD-HH_MM_SS.mcap in the current "
                             "folder, named after the local date and time)")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC",
                        help="topics to record, relative to --namespace or absolute (default: every topic of the "
                             "package and /diagnostics); other topics are recorded once a publisher appears")
    parser.add_argument("--duration", action=ranged(0.0, 7 * 86400.0, above=True, unit="s"), metavar="S",
                        help="stop after S seconds, a week at most (default: at Ctrl-C)")
    parser.add_argument("--namespace", default="/", help="ROS namespace of the rig, e.g. /rig_a (default: the root)")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd",
                        help="MCAP chunk compression (default zstd; rosbag2 writes none by default)")
    parser.add_argument("--overwrite", action="store_true", help="replace FILE if it exists")
    parser.set_defaults(func=run)
    return parser


def default_name(now: float | None = None, *, folder: str | os.PathLike[str] = ".") -> Path:
    """A recording's name when ``--out`` is not given: ``rollflap_YYYY_MM_DD-HH_MM_SS.mcap`` (local time, as
    ``ros2 bag record`` names a bag) in ``folder``, with ``_2``, ``_3``, ... before ``.mcap`` when that name is taken
    (two recordings started in one second); never the name of something that exists, a link included."""
    stamp = time.strftime("%Y_%m_%d-%H_%M_%S", time.localtime(now))
    path = Path(folder) / f"rollflap_{stamp}.mcap"
    count = 1
    while os.path.lexists(path):
        count += 1
        path = Path(folder) / f"rollflap_{stamp}_{count}.mcap"
    return path


def _check(args: argparse.Namespace) -> Path:
    if args.duration is not None and not args.duration > 0:
        checks.fail("--duration", "> 0 s", args.duration)
    if args.out is None:
        # A new name is never an existing file: --overwrite has nothing to replace. The file is still created
        # exclusively (create_file), so a name taken in the meantime is refused, not written through.
        return check_output(path=default_name(), overwrite=False, what="the recording")
    return check_output(path=args.out, overwrite=args.overwrite, what="--out")


def run(args: argparse.Namespace) -> int:
    """Record until ``--duration`` elapses or SIGINT/SIGTERM; print the counts; return the exit status."""
    out = _check(args)
    # What stopped it: the first SIGINT/SIGTERM; later ones (a second Ctrl-C, `ros2 launch` forwarding one) are
    # ignored and must not cut the file short.
    stop = catch_stop(StopRequest())

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from rollflap_ros.recording import Recorder

    def say(line: str) -> None:
        print(line, flush=True)

    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    try:
        recorder = Recorder(out=out, topics=args.topics, namespace=args.namespace, compression=args.compression,
                            log=say, overwrite=args.overwrite and args.out is not None)
        recorder.start()
        deadline = args.duration
        while not stop.is_set() and recorder.running:
            remaining = None if deadline is None else deadline - recorder.elapsed
            if remaining is not None and remaining <= 0:
                stop.set("duration")
                break
            # A signal's handler runs at once (in this, the main, thread); the loop sees it within 0.1 s.
            time.sleep(0.1 if remaining is None else min(0.1, remaining))
        summary = recorder.stop(reason=stop.signal_name or "shutdown")
    finally:
        rclpy.try_shutdown()
    print(summary.table())
    print(summary.line(), flush=True)
    if recorder.failed is not None or summary.stop_reason.startswith("error"):
        print(f"rollflap record: {summary.stop_reason}", file=sys.stderr)
        return 1
    return 0
