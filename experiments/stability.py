"""Settle every reorientation candidate of the object library in MuJoCo and report how many stay.

Usage: PYTHONPATH=. python experiments/stability.py [--every K] [--tilt-deg D] [--duration S]
"""

from __future__ import annotations

import argparse

import numpy as np

from mjx_reorient.world.library import library_names
from mjx_reorient.world.placements import measure_stability


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--every", type=int, default=1, help="use every K-th library object")
    ap.add_argument("--tilt-deg", type=float, default=1.0, help="release tilt [deg]")
    ap.add_argument("--duration", type=float, default=1.0, help="simulated time [s]")
    args = ap.parse_args()
    names = library_names()[:: args.every]
    r = measure_stability(names, tilt=np.deg2rad(args.tilt_deg), duration=args.duration)
    print(
        f"{len(names)} objects, {r['total']} candidates: {r['stable']} stayed "
        f"({100 * r['fraction']:.2f}%) within 5 mm / 3 deg after {args.duration} s; "
        f"{r['seconds']:.1f} s total, {1e3 * r['candidate_seconds']:.1f} ms per candidate set"
    )
    for name, row, dt, dr in r["failures"]:
        print(f"  moved: {name} row {row}: {1e3 * dt:.1f} mm, {np.rad2deg(dr):.1f} deg")


if __name__ == "__main__":
    main()
