#!/usr/bin/env python3
"""Total variation of each run's valve command, split by frequency band.

Used for docs/paper.md, "Filters in both sliding-mode laws": which part of a law's command
TV the valve can follow (below its ~3 Hz bandwidth) and which it cannot. For every
`CASE-LAW/signals.csv` under the `runs/` directory a `hil paper --out DIR` wrote, the
command column (`<cylinder>_cmd_v`) is band-limited by zeroing its FFT outside each band,
and the TV (sum of |u[k+1] - u[k]|) of what is left is printed beside the total. The bands
do not add up to the total: the TV of a sum is not the sum of the TVs.

    python3 docs/tools/tv_bands.py DIR/runs [--cylinder bucket] [--edges 3,10,20,40]

Needs numpy (not a dependency of the test suite: `python3 -m venv v && v/bin/pip install
numpy`).
"""

import argparse
import csv
import pathlib
import sys

import numpy as np


def band_tvs(t, u, edges):
    """TV of u, then of u restricted to each band between consecutive edges (Hz)."""
    dt = float(np.median(np.diff(t)))
    spectrum = np.fft.rfft(u)
    freqs = np.fft.rfftfreq(len(u), dt)
    out = [float(np.sum(np.abs(np.diff(u))))]
    for lo, hi in zip(edges[:-1], edges[1:]):
        part = np.where((freqs >= lo) & (freqs < hi), spectrum, 0)
        out.append(float(np.sum(np.abs(np.diff(np.fft.irfft(part, len(u)))))))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", type=pathlib.Path, help="the runs/ directory of `hil paper --out DIR`")
    ap.add_argument("--cylinder", default="bucket")
    ap.add_argument("--edges", default="3,10,20,40", help="band edges, Hz (comma-separated)")
    args = ap.parse_args()
    edges = [0.0] + [float(e) for e in args.edges.split(",")] + [float("inf")]
    column = f"{args.cylinder}_cmd_v"
    names = [f"{lo:g}-{hi:g} Hz" for lo, hi in zip(edges[:-2], edges[1:-1])]
    names.append(f"above {edges[-2]:g} Hz")
    runs = sorted(p.parent for p in args.runs.glob("*/signals.csv"))
    if not runs:
        sys.exit(f"{args.runs}: no */signals.csv")
    print("| run | TV (V) | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 2) + "|")
    for run in runs:
        with open(run / "signals.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        if not rows or column not in rows[0]:
            sys.exit(f"{run / 'signals.csv'}: no column `{column}`")
        t = np.array([float(r["t_s"]) for r in rows])
        u = np.array([float(r[column]) for r in rows])
        print(f"| {run.name} | " + " | ".join(f"{v:.1f}" for v in band_tvs(t, u, edges)) + " |")


if __name__ == "__main__":
    main()
