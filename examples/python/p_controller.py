#!/usr/bin/env python3
"""A bucket controller written with python-can and cantools: a proportional position
controller with velocity feed-forward, speaking nothing but the bench's CAN protocol.

It is the Python twin of hil_engine/examples/p_controller.rs, and what a team that writes
its controllers in Python would write. It joins the bus through socketcand:

    can.Bus(interface="socketcand", host=HOST, port=PORT, channel=CHANNEL)

so it runs unchanged against socketcand on a real bench (serving can0) and against the
harness's virtual bus served by `hil bus socketcand`, whose access token it takes from
$HIL_SOCKETCAND_TOKEN (then CHANNEL becomes "CHANNEL TOKEN", which python-can sends as
is). Every frame is encoded and decoded with cantools from fixtures/bench.dbc, with the
DBC's end-to-end protection: byte 0 is a CRC-8/SAE-J1850 over the data id (CAN id, low
byte first) and bytes 1.., bits 8..11 an alive counter, +1 modulo 16 per transmission of
each message.

The tick contract (docs/scenario.md, hil_engine/src/runner/mod.rs): send a Ctrl_Heartbeat after
joining; on each Sync, once that tick's Bucket_Motion and the complete reference
(Bucket_Ref and Bucket_RefDyn with the same alive counter) are in, compute

    u = kp (r - y) + kff r'     (V, clamped to the DBC's +-10 V)

and send a heartbeat when the tick number is a multiple of 10, then Valve_Cmd, last.
Plant_Status in mode Finished ends the program with status 0. Frames with a bad CRC are
ignored (and counted on stderr at the end).

Usage (a scenario's controller command does this through `hil bus socketcand --exec`):

    p_controller.py --host 127.0.0.1 --port 29536 --channel vcan0 [--kp 150] [--kff 22]
"""

import argparse
import os
import sys

import can
import cantools

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_DBC = os.path.join(HERE, "..", "..", "fixtures", "bench.dbc")

# Plant_Mode and Ctrl_State values (the DBC's value tables).
PLANT_FINISHED = 6
CTRL_READY = 1
CTRL_ACTIVE = 2


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected (check 0x4B)."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def e2e_crc(frame_id: int, payload: bytes) -> int:
    """The DBC's E2E CRC of a standard-id frame: data id low byte, high byte, bytes 1.."""
    return crc8_sae_j1850(bytes([frame_id & 0xFF, (frame_id >> 8) & 0xFF]) + payload[1:])


class Protocol:
    """Encodes and decodes bench messages through the DBC, with CRC and alive counters."""

    def __init__(self, dbc_path: str):
        self.db = cantools.database.load_file(dbc_path, database_format="dbc", strict=True)
        self.alive = {}
        self.crc_errors = 0

    def encode(self, name: str, signals: dict) -> can.Message:
        msg = self.db.get_message_by_name(name)
        counter = self.alive.get(name, 0)
        self.alive[name] = (counter + 1) % 16
        values = {s.name: 0 for s in msg.signals}
        values.update(signals)
        values[name + "_Alive"] = counter
        values[name + "_CRC"] = 0
        data = bytearray(msg.encode(values, scaling=True, strict=True))
        data[0] = e2e_crc(msg.frame_id, bytes(data))
        return can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False)

    def decode(self, frame: can.Message):
        """(message name, signals) of a valid bench frame; None for anything else."""
        if frame.is_error_frame or frame.is_remote_frame or frame.is_extended_id:
            return None
        try:
            msg = self.db.get_message_by_frame_id(frame.arbitration_id)
        except KeyError:
            return None
        data = bytes(frame.data)
        if len(data) != msg.length:
            return None
        if data[0] != e2e_crc(msg.frame_id, data):
            self.crc_errors += 1
            return None
        return msg.name, msg.decode(data, decode_choices=False, scaling=True)


def run(args) -> int:
    proto = Protocol(args.dbc)
    # `hil bus socketcand` wants its access token after the channel name; it gives it to
    # the command it starts in the environment (never on the command line, which every
    # user can read). A plain socketcand wants the channel alone.
    token = os.environ.get("HIL_SOCKETCAND_TOKEN", "")
    channel = f"{args.channel} {token}" if token else args.channel
    bus = can.Bus(interface="socketcand", host=args.host, port=args.port, channel=channel)
    heartbeats = 0

    def heartbeat(state: int) -> None:
        nonlocal heartbeats
        bus.send(proto.encode("Ctrl_Heartbeat", {"Ctrl_State": state, "Ctrl_Counter": heartbeats % 65536}))
        heartbeats += 1

    try:
        heartbeat(CTRL_READY)
        print(
            f"p_controller.py: on socketcand {args.host}:{args.port} channel {args.channel}, "
            f"kp {args.kp} V/m, kff {args.kff} V s/m",
            file=sys.stderr,
        )
        tick = None
        position = None
        ref = {}  # "Bucket_Ref"/"Bucket_RefDyn" -> (alive, signals) of the current tick
        answered = 0
        started = False
        while True:
            frame = bus.recv(timeout=5.0)
            if frame is None:
                # Ticks come every few ms once a run is going: 5 s of silence means it is
                # gone (python-can's socketcand client does not report a closed
                # connection, it only stops delivering).
                if started:
                    print("p_controller.py: no frame for 5 s: the run is gone", file=sys.stderr)
                    return 1
                continue
            decoded = proto.decode(frame)
            if decoded is None:
                continue
            name, s = decoded
            if name == "Sync":
                tick, position, ref, started = int(s["Sync_Tick"]), None, {}, True
            elif name == "Bucket_Motion":
                position = s["Bucket_Pos"]
            elif name in ("Bucket_Ref", "Bucket_RefDyn"):
                ref[name] = (int(s[name + "_Alive"]), s)
            elif name == "Plant_Status" and int(s["Plant_Mode"]) == PLANT_FINISHED:
                print(
                    f"p_controller.py: run finished after {answered} ticks "
                    f"({proto.crc_errors} frames with a bad CRC ignored)",
                    file=sys.stderr,
                )
                return 0
            complete = (
                "Bucket_Ref" in ref
                and "Bucket_RefDyn" in ref
                and ref["Bucket_Ref"][0] == ref["Bucket_RefDyn"][0]
            )
            if tick is None or position is None or not complete:
                continue
            r = ref["Bucket_Ref"][1]
            u = args.kp * (r["Bucket_RefPos"] - position) + args.kff * r["Bucket_RefVel"]
            u = max(-10.0, min(10.0, u))
            if tick % 10 == 0:
                heartbeat(CTRL_ACTIVE)
            bus.send(
                proto.encode(
                    "Valve_Cmd",
                    {"Valve_Bucket_Cmd": round(u, 3), "Valve_Bucket_En": 1},
                )
            )
            answered += 1
            tick = None
    finally:
        bus.shutdown()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--host", default="127.0.0.1", help="socketcand host (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=29536, help="socketcand port (default 29536)")
    p.add_argument("--channel", default="vcan0", help="channel to open (default vcan0)")
    p.add_argument("--kp", type=float, default=150.0, help="position gain, V/m (default 150)")
    p.add_argument("--kff", type=float, default=22.0, help="velocity feed-forward, V s/m (default 22)")
    p.add_argument("--dbc", default=DEFAULT_DBC, help="the bench DBC (default fixtures/bench.dbc)")
    args = p.parse_args(argv)
    try:
        return run(args)
    except (can.CanError, OSError) as e:
        print(f"p_controller.py: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
