#!/usr/bin/env python3
"""An example out-of-process stitcher for rigtrace (see plugins/PROTOCOL.md).

For each panorama pixel it builds the distorted-ODS ray of shared/spec/jump-ods-math.md
section 4 (or the mono ray), assumes the surface lies on a sphere of `depth` metres around the
rig, projects that point into every camera with the Jump models of section 3 (fisheye and
perspective with two-term radial distortion, angle-axis extrinsics) and averages the nearest
pixels of the cameras that see it, weighted towards each image's centre. Standard library only.
"""
import json
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import pfm  # noqa: E402


def rotation(a):
    """Rodrigues: world-to-camera rotation of an angle-axis vector, as rows."""
    t = math.sqrt(sum(v * v for v in a))
    if t == 0:
        return [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    nx, ny, nz = (v / t for v in a)
    c, s, k = math.cos(t), math.sin(t), 1 - math.cos(t)
    return [
        [c + k * nx * nx, k * nx * ny - s * nz, k * nx * nz + s * ny],
        [k * ny * nx + s * nz, c + k * ny * ny, k * ny * nz - s * nx],
        [k * nz * nx - s * ny, k * nz * ny + s * nx, c + k * nz * nz],
    ]


def project(cam, p):
    """Continuous pixel coordinates of world point p, or None."""
    q = [p[i] - cam["position"][i] for i in range(3)]
    x, y, z = (sum(cam["R"][r][i] * q[i] for i in range(3)) for r in range(3))
    rxy = math.hypot(x, y)
    r0, r1 = cam["radial_distortion"]
    if cam["projection_type"] == "fisheye":
        s = math.atan2(rxy, z)
    else:
        if z <= 0:
            return None
        s = rxy / z
    m = s * (1 + r0 * s * s + r1 * s ** 4)
    f = cam["focal_length"]
    u0, v0 = cam["principal_point"]
    if rxy == 0:
        return (u0, v0)
    return (f * m * x / rxy + u0, f * m * y / rxy + v0)


def k_of(phi, bands, ramp):
    p = math.degrees(phi)
    a, b, c, d = bands["a"], bands["b"], bands["c"], bands["d"]
    sm = (lambda t: t * t * (3 - 2 * t)) if ramp == "smoothstep" else (lambda t: t)
    if p < a or p >= d:
        return 0.0
    if p < b:
        return sm((p - a) / (b - a))
    if p < c:
        return 1.0
    return 1.0 - sm((p - c) / (d - c))


def main(request_path):
    with open(request_path) as f:
        req = json.load(f)
    pano = req["panorama"]
    depth = float(req["params"]["depth"])
    cams = []
    for c in req["cameras"]:
        c = dict(c)
        c["R"] = rotation(c["orientation"])
        c["image"] = pfm.read(c["color"])
        cams.append(c)
    W, H = pano["width"], pano["height"]
    eh = pano["eye_height"]
    r, delta = pano["ipd_m"] / 2, pano["delta_m"]
    ods = pano["projection"] == "ods"
    out = []
    for j in range(H):
        left = j < eh
        y = (j if left else j - eh) + 0.5
        phi = math.pi * (1 - y / eh)
        k = k_of(phi, pano["pole_bands_deg"], pano["pole_ramp"]) if ods else 0.0
        sgn = 1 if left else -1
        row = []
        for i in range(W):
            theta = 2 * math.pi * (i + 0.5) / W
            st, ct, sp, cp = math.sin(theta), math.cos(theta), math.sin(phi), math.cos(phi)
            o = (k * (delta * st - sgn * r * ct), 0.0, k * (delta * ct + sgn * r * st))
            d = (st * sp, cp, ct * sp)
            b = sum(o[n] * d[n] for n in range(3))
            t = -b + math.sqrt(max(b * b - sum(v * v for v in o) + depth * depth, 0.0))
            p = tuple(o[n] + t * d[n] for n in range(3))
            acc, wsum = [0.0, 0.0, 0.0], 0.0
            for c in cams:
                q = project(c, p)
                if q is None:
                    continue
                w, h = c["image_size"]
                if not (0 <= q[0] < w and 0 <= q[1] < h):
                    continue
                wt = min(q[0], w - q[0], q[1], h - q[1]) / min(w, h)
                px = c["image"][int(q[1])][int(q[0])]
                for n in range(3):
                    acc[n] += wt * px[n]
                wsum += wt
            row.append(tuple(a / wsum for a in acc) if wsum > 0 else (0.0, 0.0, 0.0))
        out.append(row)
    pfm.write(req["outputs"]["color"], out)
    print(f"example-fixed-depth: {W}x{H} from {len(cams)} cameras", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1])
