#!/usr/bin/env python3
"""A three-cylinder excavator controller on a mobile-machinery CAN matrix, running on its
own 10 ms timer, written against nothing but its DBC (python-can and cantools).

It stands for a team's own controller: it does not know the harness, it reads
fixtures/machines/mini_excavator.dbc (or the DBC given with --dbc) and speaks that matrix
as it would on the machine: 29-bit ids, positions in mm, velocities in mm/s, commands in
% of the valve drivers' range. Every cycle (--period-ms, 10 by default) it takes the
latest target and position of each cylinder and sends

    u = kp (target - position) + kff target_velocity      (%, clamped to +-100)

in ValveCommands, with a 4-bit alive counter and a CRC-8/AUTOSAR over the data id
0x3021 and bytes 0..6 (computed here, as the controller's own E2E library would); every
100 ms it sends VcuStatus. It never waits for the harness: frames are read between its
deadlines. MachineStatus in mode Finished ends it with status 0.

It joins the bus through socketcand (python-can's `socketcand` interface), so it runs
unchanged against socketcand serving a real bench's can0 and against the harness's
virtual bus served by `hil bus socketcand`, whose access token it takes from
$HIL_SOCKETCAND_TOKEN (the channel becomes "CHANNEL TOKEN").

What a team tests with it besides tracking: `--stop-after S` stops the valve commands
after S s (a hung task: the machine must go to its safe state), `--corrupt-every N`
sends every N-th ValveCommands with a wrong CRC (the machine must drop it).

    mini_excavator_controller.py --host 127.0.0.1 --port 29536 --channel vcan0
"""

import argparse
import os
import sys
import time

import can
import cantools

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_DBC = os.path.join(HERE, "..", "..", "fixtures", "machines", "mini_excavator.dbc")

CYLINDERS = ("Boom", "Arm", "Bucket")
# Where each cylinder's position and velocity come from (message, position, velocity).
SENSORS = {
    "Boom": ("BoomArmPos", "BoomPos", "BoomVel"),
    "Arm": ("BoomArmPos", "ArmPos", "ArmVel"),
    "Bucket": ("BucketPos", "BucketPos", "BucketVel"),
}
VALVE_DATA_ID = 0x3021
HEARTBEAT_S = 0.1


def crc8_autosar(data: bytes) -> int:
    """CRC-8/AUTOSAR: poly 0x2F, init 0xFF, xorout 0xFF, not reflected (check 0xDF)."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


assert crc8_autosar(b"123456789") == 0xDF


class Matrix:
    """The DBC: encodes the controller's messages, decodes the machine's."""

    def __init__(self, path: str):
        self.db = cantools.database.load_file(path, database_format="dbc", strict=True)
        self.valve = self.db.get_message_by_name("ValveCommands")
        self.status = self.db.get_message_by_name("VcuStatus")
        self.finished = self.db.get_message_by_name("MachineStatus").get_signal_by_name(
            "MachineMode"
        ).choice_to_number("Finished")
        self.valve_counter = 0

    def valve_commands(self, commands: dict, enable: bool, corrupt: bool) -> can.Message:
        values = {f"{c}ValveCmd": round(commands.get(c, 0.0), 2) for c in CYLINDERS}
        values.update(ValveCommands_Cnt=self.valve_counter, ValveEnable=int(enable), ValveCommands_CRC=0)
        self.valve_counter = (self.valve_counter + 1) % 16
        data = bytearray(self.valve.encode(values, strict=True))
        crc = crc8_autosar(bytes([VALVE_DATA_ID & 0xFF, VALVE_DATA_ID >> 8]) + bytes(data[:7]))
        data[7] = crc ^ 0xFF if corrupt else crc
        return can.Message(arbitration_id=self.valve.frame_id, data=data, is_extended_id=True)

    def vcu_status(self, state: str) -> can.Message:
        data = self.status.encode({"VcuState": state}, strict=True)
        return can.Message(arbitration_id=self.status.frame_id, data=data, is_extended_id=True)

    def decode(self, frame: can.Message):
        """(message name, signals) of a frame of the matrix; None for anything else."""
        if frame.is_error_frame or frame.is_remote_frame or not frame.is_extended_id:
            return None
        try:
            msg = self.db.get_message_by_frame_id(frame.arbitration_id)
        except KeyError:
            return None
        if len(frame.data) != msg.length:
            return None
        return msg.name, msg.decode(bytes(frame.data), decode_choices=False)


def leave_realtime() -> None:
    """Back to the normal scheduler before the interpreter's teardown, which takes tens of
    ms of CPU: under SCHED_FIFO (the harness grants it in real time, as a bench's
    launcher would) it would hold up every other real-time task of its priority on this
    CPU for that long."""
    try:
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass


def control(latest: dict, kp: float, kff: float) -> dict:
    """Each cylinder's command (%) from the latest targets and positions; {} until all
    of them have come once."""
    pos = latest.get("TargetPositions")
    vel = latest.get("TargetVelocities")
    if pos is None or vel is None or any(SENSORS[c][0] not in latest for c in CYLINDERS):
        return {}
    out = {}
    for c in CYLINDERS:
        msg, position, _ = SENSORS[c]
        u = kp * (pos[f"{c}Target"] - latest[msg][position]) + kff * vel[f"{c}TargetVel"]
        out[c] = max(-100.0, min(100.0, u))
    return out


def run(args) -> int:
    matrix = Matrix(args.dbc)
    token = os.environ.get("HIL_SOCKETCAND_TOKEN", "")
    channel = f"{args.channel} {token}" if token else args.channel
    bus = can.Bus(interface="socketcand", host=args.host, port=args.port, channel=channel)
    period = args.period_ms / 1000.0
    latest = {}
    sent = overruns = corrupted = 0
    try:
        bus.send(matrix.vcu_status("Ready"))
        print(
            f"mini_excavator_controller.py: on socketcand {args.host}:{args.port} channel "
            f"{args.channel}, every {args.period_ms} ms, kp {args.kp} %/mm, kff {args.kff} % s/mm",
            file=sys.stderr,
        )
        start = time.monotonic()
        deadline = start
        next_heartbeat = start + HEARTBEAT_S
        last_frame = start
        while True:
            now = time.monotonic()
            if now >= deadline:
                commands = control(latest, args.kp, args.kff)
                stopped = args.stop_after is not None and now - start >= args.stop_after
                if not stopped:
                    sent += 1
                    corrupt = args.corrupt_every > 0 and sent % args.corrupt_every == 0
                    corrupted += corrupt
                    bus.send(matrix.valve_commands(commands, bool(commands), corrupt))
                if now >= next_heartbeat:
                    bus.send(matrix.vcu_status("Active"))
                    next_heartbeat += HEARTBEAT_S
                deadline += period
                if deadline < now:
                    # Late by more than a cycle: skip the missed ones rather than burst.
                    overruns += 1
                    deadline = now + period
            frame = bus.recv(timeout=max(0.0, deadline - time.monotonic()))
            if frame is None:
                # python-can's socketcand client does not report a closed connection.
                if time.monotonic() - last_frame > 5.0:
                    print("mini_excavator_controller.py: no frame for 5 s: the machine is gone", file=sys.stderr)
                    return 1
                continue
            last_frame = time.monotonic()
            decoded = matrix.decode(frame)
            if decoded is None:
                continue
            name, signals = decoded
            latest[name] = signals
            if name == "MachineStatus" and int(signals["MachineMode"]) == matrix.finished:
                print(
                    f"mini_excavator_controller.py: finished after {sent} ValveCommands "
                    f"({corrupted} corrupted on purpose, {overruns} overruns)",
                    file=sys.stderr,
                )
                return 0
    finally:
        leave_realtime()
        bus.shutdown()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--host", default="127.0.0.1", help="socketcand host (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=29536, help="socketcand port (default 29536)")
    p.add_argument("--channel", default="vcan0", help="channel to open (default vcan0)")
    p.add_argument("--dbc", default=DEFAULT_DBC, help="the machine's DBC")
    p.add_argument("--period-ms", type=float, default=10.0, help="control period, ms (default 10)")
    p.add_argument("--kp", type=float, default=1.5, help="position gain, %%/mm (default 1.5)")
    p.add_argument("--kff", type=float, default=0.22, help="velocity feed-forward, %% s/mm (default 0.22)")
    p.add_argument("--stop-after", type=float, default=None, metavar="S", help="stop the valve commands after S s")
    p.add_argument("--corrupt-every", type=int, default=0, metavar="N", help="a wrong CRC on every N-th ValveCommands")
    args = p.parse_args(argv)
    try:
        return run(args)
    except (can.CanError, OSError) as e:
        print(f"mini_excavator_controller.py: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
