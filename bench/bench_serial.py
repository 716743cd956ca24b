"""Sustained setpoint stream over a pty to the emulated rig and Maestro, at 115200 and 1 Mbaud.

For each device and baud: the link's capacity (baud / (10 bits x bytes per frame)), the target
rate (the issue's goal: 90 % of capacity or 1 kHz, whichever is lower; we pace at
min(capacity, 1 kHz)), then three runs of the same backend call:

* ``paced``    - our deadline sender (sleep to 0.3 ms before the deadline, then spin);
* ``sleep``    - the baseline: ``time.sleep(period)`` after each send, in the same process;
* ``unpaced``  - as fast as the host can go, showing what a pty does with "baud" (nothing).

Reported: frames/s achieved, period jitter |T - T_nominal| p50/p99 at the sender and at the
emulator, latency from the ``send_setpoints`` call to the bytes being read by the emulator
(p50/p99), and lost/corrupted frames (rig: seq gaps and CRC errors at the emulator; both: every
value the emulator decoded compared with what the host encoded).

Run: ``python bench/bench_serial.py [--seconds 2] [--devices rig maestro]``
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rollflap_ros.emulators.maestro import MaestroEmulator
from rollflap_ros.hardware import riglink
from rollflap_ros.hardware.calibration import load_calibration
from rollflap_ros.hardware.maestro import Op
from rollflap_ros.hardware.maestro_backend import MaestroBackend

CALIBRATION = Path(__file__).resolve().parents[1] / "launch_scripts" / "calibration"
BAUDS = (115_200, 1_000_000)
FRAME_BYTES = {"rig": riglink.frame_size(riglink.MsgType.SETPOINT), "maestro": 7}  # Set Multiple Targets x2


@dataclass
class Result:
    device: str
    baud: int
    mode: str
    target_hz: float
    capacity_hz: float
    achieved_hz: float
    send_jitter_p50_us: float
    send_jitter_p99_us: float
    arrive_jitter_p99_us: float
    latency_p50_us: float
    latency_p99_us: float
    lost: int
    corrupted: int


def pace_deadline(period: float):
    """Our sender: absolute deadlines (no drift), coarse sleep then a short spin."""
    next_t = time.perf_counter()

    def wait() -> None:
        nonlocal next_t
        next_t += period
        remaining = next_t - time.perf_counter()
        if remaining > 3e-4:
            time.sleep(remaining - 3e-4)
        while time.perf_counter() < next_t:
            time.sleep(0)  # spin, but hand the GIL to the emulator thread while doing so
    return wait


def pace_sleep(period: float):
    """Baseline: sleep one period after each send (drifts by the send time and sleep overshoot)."""
    return lambda: time.sleep(period)


def pace_none(period: float):
    return lambda: None


def make(device: str):
    if device == "rig":
        from rollflap_ros.emulators.rig import RigEmulator
        from rollflap_ros.hardware.rig_backend import RigBackend
        return RigEmulator(telemetry_rate_hz=100), RigBackend(
            calibration=load_calibration(CALIBRATION / "rig.yaml"), telemetry_rate_hz=100)
    return MaestroEmulator(), MaestroBackend(calibration=load_calibration(CALIBRATION / "maestro.yaml"))


def received(device: str, emu) -> list[tuple[float, tuple[int, int]]]:
    """(arrival time, decoded device units) of every setpoint the emulator decoded."""
    if device == "rig":
        return [(t, (round(sp.right * 1e6), round(sp.left * 1e6))) for t, _, sp in emu.setpoint_log]
    return [(t, c.values) for t, c in emu.log if c.op is Op.SET_MULTIPLE_TARGETS]


def clear_log(device: str, emu) -> None:
    (emu.setpoint_log if device == "rig" else emu.log).clear()


def run(device: str, baud: int, mode: str, seconds: float) -> Result:
    capacity = baud / (10 * FRAME_BYTES[device])
    target = min(capacity, 1000.0)
    period = 1.0 / target
    emu, backend = make(device)
    with emu:
        backend.open(port=emu.port, baud=baud)
        cal = backend.calibration
        clear_log(device, emu)
        gaps_before = getattr(emu, "seq_gaps", 0)
        wait = {"paced": pace_deadline, "sleep": pace_sleep, "unpaced": pace_none}[mode](period)
        sent_t, expected = [], []
        n = int(seconds * target) if mode != "unpaced" else int(seconds * 5000)
        start = time.perf_counter()
        for i in range(n):
            # A slow triangle inside the limits, well under the speed limit: never clamped, so
            # every encoded value is exactly what the host meant.
            angle = 0.3 * (1 - abs((i % 400) / 200 - 1))
            backend.poll()
            t = time.perf_counter()
            limited = backend.send_setpoints(right=angle, left=-angle, dt=period)
            sent_t.append(t)
            expected.append((cal.right.to_device(limited.right), cal.left.to_device(limited.left)))
            wait()
            if mode == "unpaced" and time.perf_counter() - start > seconds:
                break
        time.sleep(0.2)
        backend.close()
        got = received(device, emu)
        lost = len(expected) - len(got) + (getattr(emu, "seq_gaps", 0) - gaps_before)
        corrupted = sum(1 for (_, g), e in zip(got, expected) if tuple(g) != e)
        if device == "rig":
            corrupted += emu.reader.crc_errors + emu.reader.framing_errors
    sent = np.array(sent_t)
    arrive = np.array([t for t, _ in got])
    send_jit = np.abs(np.diff(sent) - period) * 1e6
    arr_jit = np.abs(np.diff(arrive) - period) * 1e6 if len(arrive) > 2 else np.array([np.nan])
    m = min(len(sent), len(arrive))
    latency = (arrive[:m] - sent[:m]) * 1e6
    return Result(device, baud, mode, target, capacity, (len(sent) - 1) / (sent[-1] - sent[0]),
                  float(np.percentile(send_jit, 50)), float(np.percentile(send_jit, 99)),
                  float(np.percentile(arr_jit, 99)), float(np.percentile(latency, 50)),
                  float(np.percentile(latency, 99)), lost, corrupted)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--devices", nargs="+", default=["rig", "maestro"], choices=["rig", "maestro"])
    args = parser.parse_args()
    results = [run(d, b, m, args.seconds) for d in args.devices for b in BAUDS for m in ("paced", "sleep", "unpaced")]
    head = (f"{'device':8} {'baud':>8} {'mode':8} {'capacity/s':>10} {'target/s':>9} {'achieved/s':>10} "
            f"{'%target':>7} {'jit p50 us':>10} {'jit p99 us':>10} {'arr p99 us':>10} {'lat p50 us':>10} "
            f"{'lat p99 us':>10} {'lost':>5} {'bad':>4}")
    print("A pty ignores the baud rate: 'unpaced' shows the raw pty/host speed; 'paced' paces at")
    print("min(capacity, 1 kHz) itself, which is what a real UART at that baud would allow.\n")
    print(head)
    print("-" * len(head))
    for r in results:
        print(f"{r.device:8} {r.baud:>8} {r.mode:8} {r.capacity_hz:>10.0f} {r.target_hz:>9.0f} {r.achieved_hz:>10.0f} "
              f"{100 * r.achieved_hz / r.target_hz:>6.1f}% {r.send_jitter_p50_us:>10.1f} {r.send_jitter_p99_us:>10.1f} "
              f"{r.arrive_jitter_p99_us:>10.1f} {r.latency_p50_us:>10.1f} {r.latency_p99_us:>10.1f} {r.lost:>5} {r.corrupted:>4}")
    print()
    for d in args.devices:
        for b in BAUDS:
            paced, sleep = (next(r for r in results if (r.device, r.baud, r.mode) == (d, b, m)) for m in ("paced", "sleep"))
            print(f"{d} @ {b}: paced vs time.sleep baseline - rate {paced.achieved_hz / sleep.achieved_hz:.2f}x, "
                  f"p99 period jitter {sleep.send_jitter_p99_us / max(paced.send_jitter_p99_us, 1e-3):.1f}x smaller")


if __name__ == "__main__":
    main()
