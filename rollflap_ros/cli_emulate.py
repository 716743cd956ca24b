"""``rollflap emulate --backend rig|maestro|dynamixel``: serve an emulated device on a pty."""

from __future__ import annotations

import argparse
import importlib
from typing import Any

__all__ = ["add_parser", "run"]

_MODULES = {
    "rig": "rollflap_ros.emulators.rig",
    "maestro": "rollflap_ros.emulators.maestro",
    "dynamixel": "rollflap_ros.emulators.dynamixel",
}


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``emulate`` on an argparse sub-parser collection and return its parser.

    The backend-specific options are parsed by the chosen emulator module, so
    ``rollflap emulate --backend rig --c-star 0.5`` works.
    """
    parser = subparsers.add_parser(
        "emulate", help="serve an emulated device on a pty and print its path",
        description=__doc__)
    parser.add_argument("--backend", choices=sorted(_MODULES), required=True)
    parser.add_argument("emulator_args", nargs=argparse.REMAINDER,
                        help="options of the emulator (e.g. --port PATH, --c-star 0.5); see --backend X -- --help")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    """Start the selected emulator's ``main()`` with the remaining arguments; it serves until SIGINT (Ctrl-C) or
    SIGTERM, however many arrive, then removes its pty link and returns 0."""
    from rollflap_ros.emulators.pty_device import stop_on_signals

    stop_on_signals()  # before the emulator's imports: a signal that early still ends it cleanly
    extra = [a for a in args.emulator_args if a != "--"]
    importlib.import_module(_MODULES[args.backend]).main(extra)
    return 0
