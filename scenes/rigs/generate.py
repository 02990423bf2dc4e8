#!/usr/bin/env python3
"""Regenerates odyssey.json and halo.json (standard library only).

The calibrations are synthetic: modelled on the real rigs' layout (a ring of outward-looking
fisheye cameras, plus a zenith camera on the Halo), not their factory calibrations. Small
per-camera perturbations come from a fixed-seed generator so the files are reproducible.

World frame: right-handed, +y down, camera i of the ring looks along
(sin t_i, 0, cos t_i) with t_i = 2 pi i / 16, matching the panorama's theta.
"""
import json
import math
import random

RING = 16
RADIUS = 0.14
IPD = 0.064
W, H = 1920, 1440


def ring_camera(i, rng):
    t = 2 * math.pi * i / RING
    # small mounting errors: ~0.3 deg of yaw/pitch/roll, ~0.4 mm of position
    yaw = t + math.radians(rng.uniform(-0.3, 0.3))
    pitch = math.radians(rng.uniform(-0.3, 0.3))
    roll = math.radians(rng.uniform(-0.3, 0.3))
    r = RADIUS + rng.uniform(-0.0004, 0.0004)
    pos = [r * math.sin(t), rng.uniform(-0.0004, 0.0004), r * math.cos(t)]
    # world_from_camera = Ry(yaw) * Rx(pitch) * Rz(roll); orientation = angle-axis of its
    # transpose (world to camera)
    R = matmul(rot_y(yaw), matmul(rot_x(pitch), rot_z(roll)))
    return camera(f"cam{i:02d}", pos, angle_axis(transpose(R)), 880.0, rng)


def camera(name, pos, orientation, focal, rng):
    return {
        "name": name,
        "position": [round(v, 6) for v in pos],
        "orientation": [round(v, 9) for v in orientation],
        "projection_type": "fisheye",
        "image_size": [W, H],
        "principal_point": [round(W / 2 + rng.uniform(-6, 6), 3), round(H / 2 + rng.uniform(-6, 6), 3)],
        "radial_distortion": [round(rng.uniform(-0.016, -0.008), 6), round(rng.uniform(0.0004, 0.0012), 7)],
        "focal_length": round(focal + rng.uniform(-4, 4), 3),
    }


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return [[1, 0, 0], [0, c, -s], [0, s, c]]


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, 0, s], [0, 1, 0], [-s, 0, c]]


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, -s, 0], [s, c, 0], [0, 0, 1]]


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def transpose(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


def angle_axis(R):
    c = max(-1.0, min(1.0, (R[0][0] + R[1][1] + R[2][2] - 1) / 2))
    theta = math.acos(c)
    if theta < 1e-12:
        return [0.0, 0.0, 0.0]
    v = [R[2][1] - R[1][2], R[0][2] - R[2][0], R[1][0] - R[0][1]]
    if math.pi - theta < 1e-6:
        raise ValueError("angle near pi: not needed for these rigs")
    k = theta / (2 * math.sin(theta))
    return [k * x for x in v]


def rig(rig_type, cams, coverage):
    meta = {
        "major_version_number": 1,
        "minor_version_number": 1,
        "interpupillary_distance_in_meters": IPD,
        "rig_type": rig_type,
        "rig_id": f"rigtrace-synthetic-{rig_type.lower()}",
    }
    meta.update(coverage)
    meta.update({
        "minimum_encodable_depth_in_meters": 0.3,
        "distortion_delta_in_meters": math.sqrt(RADIUS ** 2 - (IPD / 2) ** 2),
        "frames_per_second": 30.0,
        "cameras": cams,
    })
    return meta


def main():
    rng = random.Random(20161)
    ring = [ring_camera(i, rng) for i in range(RING)]
    odyssey = rig("Odyssey", ring, {
        "missing_bottom_coverage_in_degrees": 20.0,
        "missing_top_coverage_in_degrees": 20.0,
        "missing_bottom_depth_coverage_in_degrees": 40.0,
        "missing_top_depth_coverage_in_degrees": 40.0,
        "mono_top_coverage_in_degrees": 10.0,
        "mono_bottom_coverage_in_degrees": 10.0,
        "partial_stereo_top_coverage_in_degrees": 15.0,
        "partial_stereo_bottom_coverage_in_degrees": 15.0,
    })
    rng = random.Random(20171)
    top = camera("cam16", [0.0, -0.052, 0.0],
                 angle_axis(transpose(matmul(rot_x(math.pi / 2), rot_z(math.radians(rng.uniform(-0.3, 0.3)))))),
                 600.0, rng)
    halo = rig("Halo", ring + [top], {
        "missing_bottom_coverage_in_degrees": 20.0,
        "missing_top_coverage_in_degrees": 0.0,
        "missing_bottom_depth_coverage_in_degrees": 40.0,
        "missing_top_depth_coverage_in_degrees": 30.0,
        "mono_top_coverage_in_degrees": 20.0,
        "mono_bottom_coverage_in_degrees": 10.0,
        "partial_stereo_top_coverage_in_degrees": 15.0,
        "partial_stereo_bottom_coverage_in_degrees": 15.0,
    })
    for name, meta in [("odyssey", odyssey), ("halo", halo)]:
        with open(f"{name}.json", "w") as f:
            json.dump(meta, f, indent=2)
            f.write("\n")


if __name__ == "__main__":
    main()
