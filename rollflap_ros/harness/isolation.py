"""Keep this process's DDS traffic to itself: loopback only, a ROS domain of its own, logs in a temporary folder.

Used by the test suite, the demo, the benchmarks and CI, which share machines with other processes. Child processes
inherit the environment and so join the same domain, which is what a test that starts nodes wants.
"""
from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path
from typing import IO

# Domain IDs 1..100 stay clear of the default domain 0 and within the range whose ports never collide.
_DOMAIN_RANGE = range(1, 101)
_OWNER_VAR = "ROLLFLAP_DOMAIN_OWNER"
_held_lock: IO[str] | None = None


def _try_lock(domain_id: int) -> IO[str] | None:
    path = Path(tempfile.gettempdir()) / f"rollflap_ros-domain-{domain_id}.lock"
    handle = open(path, "a+")  # noqa: SIM115 - held open for the life of the process on purpose
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    return handle


def claim_domain_id() -> int:
    """Return a ROS_DOMAIN_ID that no other process of this project on this machine holds.

    The claim is an exclusive ``flock`` on a file in the temporary folder, held until this process exits, so it is
    released even when the process is killed. A process started by a claimer inherits its domain instead of claiming
    a new one.

    Returns
    -------
    int
        The domain ID, in 1..100.
    """
    global _held_lock
    inherited = os.environ.get(_OWNER_VAR)
    if inherited is not None and "ROS_DOMAIN_ID" in os.environ:
        return int(os.environ["ROS_DOMAIN_ID"])
    if _held_lock is not None:
        return int(os.environ["ROS_DOMAIN_ID"])
    offset = os.getpid() % len(_DOMAIN_RANGE)
    for k in range(len(_DOMAIN_RANGE)):
        domain_id = _DOMAIN_RANGE[(offset + k) % len(_DOMAIN_RANGE)]
        lock = _try_lock(domain_id)
        if lock is not None:
            _held_lock = lock
            os.environ["ROS_DOMAIN_ID"] = str(domain_id)
            os.environ[_OWNER_VAR] = str(os.getpid())
            return domain_id
    raise RuntimeError(f"every ROS domain ID in {_DOMAIN_RANGE.start}..{_DOMAIN_RANGE.stop - 1} is held by another run")


def isolate_ros_environment(*, log_dir: str | os.PathLike[str] | None = None) -> int:
    """Set up this process (and its children) for loopback-only DDS in a domain of its own.

    Call before ``rclpy.init()``. Sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a claimed ``ROS_DOMAIN_ID`` and
    ``ROS_LOG_DIR``/``ROS_HOME`` under ``log_dir`` (a new temporary folder if not given).

    Returns
    -------
    int
        The ROS domain ID in use.
    """
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated since Jazzy; the range above replaces it
    domain_id = claim_domain_id()
    if "ROS_LOG_DIR" not in os.environ or log_dir is not None:
        base = Path(log_dir) if log_dir is not None else Path(tempfile.mkdtemp(prefix="rollflap_ros-ros-home-"))
        os.environ["ROS_HOME"] = str(base)
        os.environ["ROS_LOG_DIR"] = str(base / "log")
    return domain_id
