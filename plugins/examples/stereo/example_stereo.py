#!/usr/bin/env python3
"""An example out-of-process stereo matcher for rigtrace (see plugins/PROTOCOL.md).

Sum of absolute differences of luminance over a (2 radius + 1)^2 window, winner-take-all over
the requested disparity range; a point at left x is at right x - d. With `wrap` the rows are
circular; without it, disparities whose window would leave the image are not considered and
pixels with none left are invalid (+inf). Standard library only, and slow: for small images.
"""
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import pfm  # noqa: E402


def luminance(rows):
    return [[0.2126 * r + 0.7152 * g + 0.0722 * b for (r, g, b) in row] for row in rows]


def main(request_path):
    with open(request_path) as f:
        req = json.load(f)
    left, right = luminance(pfm.read(req["left"])), luminance(pfm.read(req["right"]))
    h, w = len(left), len(left[0])
    rad = int(req["params"]["radius"])
    dmin, dmax, wrap = req["min_disparity"], req["max_disparity"], req["wrap"]
    inf = float("inf")
    out = []
    for j in range(h):
        rows = [min(max(j + dy, 0), h - 1) for dy in range(-rad, rad + 1)]
        row_out = []
        for i in range(w):
            best, best_d = inf, inf
            for d in range(dmin, dmax + 1):
                if not wrap and (i - d - rad < 0 or i + rad >= w):
                    continue
                cost = 0.0
                for jj in rows:
                    lrow, rrow = left[jj], right[jj]
                    for dx in range(-rad, rad + 1):
                        x = i + dx
                        if wrap:
                            cost += abs(lrow[x % w] - rrow[(x - d) % w])
                        else:
                            x = min(max(x, 0), w - 1)
                            cost += abs(lrow[x] - rrow[x - d])
                if cost < best:
                    best, best_d = cost, float(d)
            row_out.append(best_d)
        out.append(row_out)
    pfm.write(req["outputs"]["disparity"], out)
    print(f"example-sad: {w}x{h}, disparities {dmin}..{dmax}", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1])
