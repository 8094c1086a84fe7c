#!/usr/bin/env python3
"""How close the dEchorate walls can come from its own annotated echo times (issue 21 point 5).

The dataset gives the room box, every capsule's and the loudspeaker's position, and the times of
the direct sound and of each first-order wall echo at every capsule, annotated by hand. Labelling
is then perfect (each annotated time is known to be that wall's echo), so what is left is the
agreement of the positions and the times: per wall, the coordinate whose image source best
explains the twelve annotated times (one unknown, a robust least-squares fit), and its distance
from the box's wall. No method working from the responses alone can be expected to beat it by
much on this room; a wall it places more than 3 cm off bounds what point 5 can ask of the data.

Two ways of referring the times to the emission are shown: as annotated (the dataset says its
t = 0 is the emission, the recording offset removed), and with one common latency off (the median
of the annotated direct times minus distance / c), which is what `time_zero: "direct_path"` does.

Usage: python3 tests/tools/dechorate_oracle.py [--data ../shared/data/dechorate]
"""

import argparse
import json
import math
from pathlib import Path

WALLS = {  # name: (axis, which end of the box)
    "west": (0, 0), "east": (0, 1), "south": (1, 0), "north": (1, 1), "floor": (2, 0),
    "ceiling": (2, 1),
}


def huber_cost(residuals, scale):
    return sum(r * r / 2 if abs(r) <= scale else scale * (abs(r) - scale / 2) for r in residuals)


def fit_wall(source, mics, times, axis, start, c):
    """The wall coordinate (on `axis`) whose image best explains `times`: a 1-D robust fit, by a
    coarse scan then a golden-section search (the cost is smooth and has one basin near `start`)."""

    def residuals(coord):
        image = list(source)
        image[axis] = 2 * coord - source[axis]
        return [math.dist(image, m) / c - t for m, t in zip(mics, times)]

    def cost(coord):
        return huber_cost(residuals(coord), 50e-6)

    grid = [start + (k - 500) * 1e-3 for k in range(1001)]  # ±0.5 m at 1 mm
    best = min(grid, key=cost)
    lo, hi = best - 1e-3, best + 1e-3
    g = (math.sqrt(5) - 1) / 2
    for _ in range(60):
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        if cost(a) < cost(b):
            hi = b
        else:
            lo = a
    coord = (lo + hi) / 2
    r = residuals(coord)
    return coord, math.sqrt(sum(x * x for x in r) / len(r))


def main():
    here = Path(__file__).resolve().parent
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=here / "../../../shared/data/dechorate")
    args = ap.parse_args()
    geometry = json.loads((args.data / "geometry.json").read_text())
    c = geometry["speed_of_sound_mps_used_in_mat"]
    source = geometry["source_position_m"]
    mics = [m["position_m"] for m in geometry["mics"]]
    box = geometry["room_box_m"]
    bounds = [box["x"], box["y"], box["z"]]
    direct = geometry["toa_direct_s"]
    offsets = sorted(t - math.dist(source, m) / c for t, m in zip(direct, mics))
    latency = offsets[len(offsets) // 2]
    print("annotated direct time minus distance / c, per capsule (us):",
          " ".join(f"{o * 1e6:.0f}" for o in (t - math.dist(source, m) / c
                                                for t, m in zip(direct, mics))))
    for label, off in (("times as annotated", 0.0), (f"common latency {latency * 1e6:.0f} us off",
                                                     latency)):
        print(f"\n{label}:")
        print(f"{'wall':8s} {'fitted':>8s} {'box':>8s} {'error':>9s} {'rms':>7s}")
        for name, (axis, end) in WALLS.items():
            times = [t - off for t in geometry["toa_first_order_s"][name]]
            truth = bounds[axis][end]
            coord, rms = fit_wall(source, mics, times, axis, truth, c)
            print(f"{name:8s} {coord:8.4f} {truth:8.4f} {(coord - truth) * 100:+7.1f} cm"
                  f" {rms * 1e6:5.0f} us")


if __name__ == "__main__":
    main()
