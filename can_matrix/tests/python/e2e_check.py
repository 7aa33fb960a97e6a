"""The independent side of can_matrix's end-to-end profile test (tests/it/e2e.rs).

Reads JSON from stdin: {"p01": {"data_id": N, "mode": "both|alt|low|nibble",
"ours": [hex, ...], "theirs": [[hex, counter], ...]}, "p02": {"data_id_list": [16 ints],
"ours": [...], "theirs": [...]}}. For each of "ours" (payloads the Rust side
protected) it prints whether the `autosar-e2e` package's check accepts them; for each
of "theirs" (random payloads with a counter) it protects them with the package and
prints the result, for the Rust side to check. Output: JSON on stdout.
"""

import json
import sys

import e2e.p01
import e2e.p02

MODES = {
    "both": e2e.p01.E2E_P01_DATAID_BOTH,
    "alt": e2e.p01.E2E_P01_DATAID_ALT,
    "low": e2e.p01.E2E_P01_DATAID_LOW,
    "nibble": e2e.p01.E2E_P01_DATAID_NIBBLE,
}


def with_counter(data, counter):
    data[1] = (data[1] & 0xF0) | counter
    return data


def main():
    req = json.load(sys.stdin)
    out = {}
    p1 = req["p01"]
    mode = MODES[p1["mode"]]
    out["p01_ours_ok"] = [
        e2e.p01.e2e_p01_check(bytearray.fromhex(h), p1["data_id"], data_id_mode=mode)
        for h in p1["ours"]
    ]
    theirs = []
    for h, counter in p1["theirs"]:
        d = with_counter(bytearray.fromhex(h), counter)
        e2e.p01.e2e_p01_protect(d, p1["data_id"], data_id_mode=mode, increment_counter=False)
        theirs.append(d.hex())
    out["p01_theirs"] = theirs
    p2 = req["p02"]
    ids = bytes(p2["data_id_list"])
    out["p02_ours_ok"] = [
        e2e.p02.e2e_p02_check(bytearray.fromhex(h), ids) for h in p2["ours"]
    ]
    theirs = []
    for h, counter in p2["theirs"]:
        d = with_counter(bytearray.fromhex(h), counter)
        e2e.p02.e2e_p02_protect(d, ids, increment_counter=False)
        theirs.append(d.hex())
    out["p02_theirs"] = theirs
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
