#!/usr/bin/env python3
"""Independent cross-check of the bench protocol with cantools and python-can.

Usage: cantools_check.py DBC LOG

Loads DBC with cantools (strict: overlapping signals or signals that do not fit are
errors), reads LOG (candump -L format, `##<flags>` for CAN FD) with python-can's
CanutilsLogReader, decodes every frame with cantools and checks its E2E CRC with a
CRC-8/SAE-J1850 written here from the specification (not the Rust crate's). Prints one
JSON document on stdout:

    {"tools": {...versions...},
     "messages": [{name, id, extended, length, is_fd, cycle_time, signals: [...]}],
     "frames": [{index, id, extended, is_fd, brs, name, crc_ok, signals: {name: value}}]}

The Rust test (can_matrix/tests/it/protocol.rs) compares this with its own reading of
the DBC and its own decoding of the same frames. Exit status 0 unless the DBC or the
log cannot be read at all; mismatches are the Rust side's to judge.
"""

import json
import sys

import can
import cantools


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def data_id(can_id: int, extended: bool) -> int:
    """The E2E data id: the 11-bit id, or a 16-bit fold of a 29-bit one."""
    if extended:
        return (can_id ^ (can_id >> 16)) & 0xFFFF
    return can_id & 0xFFFF


def e2e_crc(can_id: int, extended: bool, payload: bytes) -> int:
    did = data_id(can_id, extended)
    return crc8_sae_j1850(bytes([did & 0xFF, did >> 8]) + payload[1:])


def describe(db):
    out = []
    for m in db.messages:
        out.append(
            {
                "name": m.name,
                "id": m.frame_id,
                "extended": m.is_extended_frame,
                "length": m.length,
                "is_fd": m.is_fd,
                "cycle_time": m.cycle_time,
                "signals": [
                    {
                        "name": s.name,
                        "start": s.start,
                        "length": s.length,
                        "byte_order": s.byte_order,
                        "is_signed": s.is_signed,
                        "scale": s.scale,
                        "offset": s.offset,
                        "minimum": s.minimum,
                        "maximum": s.maximum,
                        "unit": s.unit or "",
                        "has_comment": bool(s.comment),
                    }
                    for s in m.signals
                ],
                "has_comment": bool(m.comment),
            }
        )
    return out


def main(argv):
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    dbc_path, log_path = argv[1], argv[2]
    db = cantools.database.load_file(dbc_path, database_format="dbc", strict=True)
    frames = []
    for index, msg in enumerate(can.CanutilsLogReader(log_path)):
        entry = {
            "index": index,
            "id": msg.arbitration_id,
            "extended": msg.is_extended_id,
            "is_fd": msg.is_fd,
            "brs": msg.bitrate_switch,
        }
        payload = bytes(msg.data)
        try:
            m = db.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            entry["error"] = "unknown id"
            frames.append(entry)
            continue
        entry["name"] = m.name
        entry["crc_ok"] = payload[0] == e2e_crc(msg.arbitration_id, msg.is_extended_id, payload)
        values = m.decode(payload, decode_choices=False, scaling=True)
        entry["signals"] = {k: float(v) for k, v in values.items()}
        frames.append(entry)
    json.dump(
        {
            "tools": {"cantools": cantools.__version__, "python-can": can.__version__},
            "messages": describe(db),
            "frames": frames,
        },
        sys.stdout,
    )
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
