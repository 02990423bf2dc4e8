//! Closest-hit and any-hit traversal of packets of [`WIDTH`] coherent rays (neighbouring
//! camera rays, and their shadow rays towards one light): the packet walks the tree once. At
//! each node the child boxes are tested one child at a time across the lanes (one ray per
//! SIMD lane, `test_children`), and each triangle of a leaf that any ray hits is tested
//! against all the lanes at once (`intersect_lanes`). For closest hits the children are
//! visited nearest first by their nearest ray, and a ray drops out of a subtree that its box
//! test missed or that starts beyond its closest hit. An any-hit packet visits them in slot
//! order (as the one-ray any-hit traversal does), and a ray leaves it at its first hit.
//!
//! Each lane's box and triangle tests are its ray's own (`intersect_children` in
//! `bvh/mod.rs`, `hit_distance` there), operation for operation, and it accepts
//! a triangle under the same rule (tmin <= t < tmax). Only the order in which a ray meets
//! the nodes can differ from its own traversal's, and with it which of two ties it keeps:
//! two triangles hit at exactly the same t, or (since a box's entry distance and a
//! triangle's t round differently) a triangle on a box's face hit within rounding of
//! another. Which one wins then can depend on the packet's other rays, and so on the tile's
//! width and the samples per pixel, never on the thread count. On the benchmark's rays and
//! the test's, every ray got its own traversal's t, bit for bit, and the images stayed
//! byte-identical.
//!
//! The lanes' arithmetic is unfused, as glam's and obvhs's is in a build without FMA (the
//! default). A build with FMA enabled (`-C target-cpu=native`) fuses glam's cross product
//! but not the lanes', and their t can then differ in the last bits (which the packet test
//! checks).
//!
//! Camera rays of a row are coherent enough that the packet's rays mostly visit the same
//! nodes, and it saves their repeated work: the per-node control flow (children ordered,
//! pushed and popped once), the triangle test (one SIMD test for eight) and the box test's
//! setup. Measured with `rigtrace bench --scene room:100k --projection mono --no-render
//! --threads 1` (4096 x 2048 rays from the room's centre), runs alternated: one ray at a
//! time 8.4-9.2 M rays/s against 11.8-12.7 M in packets with each lane's own box test; in
//! later runs, that packet 11.0-11.8 M against 12.6-13.7 M with the box test across the
//! lanes (kept). Packets of 4 and 16 rays were no faster than 8.

use std::mem::MaybeUninit;

use obvhs::{cwbvh::node::CwBvhNode, ray::Ray, rt_triangle::RtTriangle};

use super::{STACK, Segment, fmax, fmin, leaf, nearest_first};

/// Rays per packet: one per f32 lane of an AVX register.
pub(super) const WIDTH: usize = 8;

/// A node still to visit: its index, the packet's rays that hit its box (bit l: ray l) and
/// each one's entry distance.
#[derive(Clone, Copy)]
struct Entry {
    node: u32,
    lanes: u32,
    tnear: [f32; WIDTH],
}

/// The packet's rays, one per lane, in columns (axis, then lane) for the lane-wise box and
/// triangle tests, and each lane's closest hit so far (`tmax`, and `best`, the BVH-ordered
/// triangle; u32::MAX for none). In an any-hit packet a lane's `tmax` becomes -infinity at
/// its first hit, so that it takes no part from then on.
struct Lanes {
    /// Per axis: each ray's inverse direction (obvhs's `Ray::inv_direction`) and whether
    /// its direction is negative.
    inv: [[f32; WIDTH]; 3],
    neg: [[bool; WIDTH]; 3],
    origin: [[f32; WIDTH]; 3],
    dir: [[f32; WIDTH]; 3],
    tmin: [f32; WIDTH],
    tmax: [f32; WIDTH],
    best: [u32; WIDTH],
}

/// `tri` against every lane: `Some` lanes whose ray hits it with tmin <= t < tmax get t.
/// Each lane's arithmetic is [`super::hit_distance`]'s, operation for operation (glam's
/// cross and dot products, unfused), so a lane's t is the bits a single ray gets.
#[inline(always)]
fn intersect_lanes(tri: &RtTriangle, l: &Lanes) -> [f32; WIDTH] {
    let (v0, e1, e2, ng) = (tri.v0, tri.e1, tri.e2, tri.ng);
    let [ox, oy, oz] = &l.origin;
    let [dx, dy, dz] = &l.dir;
    let mut out = [f32::INFINITY; WIDTH];
    for k in 0..WIDTH {
        let (cx, cy, cz) = (v0.x - ox[k], v0.y - oy[k], v0.z - oz[k]);
        // r = dir x c
        let rx = dy[k] * cz - dz[k] * cy;
        let ry = dz[k] * cx - dx[k] * cz;
        let rz = dx[k] * cy - dy[k] * cx;
        let inv_det = 1.0 / ((ng.x * dx[k] + ng.y * dy[k]) + ng.z * dz[k]);
        let u = ((rx * e2.x + ry * e2.y) + rz * e2.z) * inv_det;
        let v = ((rx * e1.x + ry * e1.y) + rz * e1.z) * inv_det;
        let w = 1.0 - u - v;
        let inside = u >= 0.0 && v >= 0.0 && w >= 0.0;
        let t = ((ng.x * cx + ng.y * cy) + ng.z * cz) * inv_det;
        let hit = inv_det != 0.0 && inside && t >= l.tmin[k] && t < l.tmax[k];
        out[k] = if hit { t } else { f32::INFINITY };
    }
    out
}

/// Bit k set where `flags[k]` is 1 (each flag 0 or 1).
#[inline(always)]
fn lane_bits(flags: [u8; WIDTH]) -> u32 {
    // Gathers the low bit of each byte into the top byte, byte k to bit 56 + k.
    (u64::from_le_bytes(flags).wrapping_mul(0x0102_0408_1020_4080) >> 56) as u32
}

/// What [`test_children`] found at a node: per child slot, the lanes whose ray hits its box
/// (none for an empty slot) and each lane's entry distance.
struct ChildHits {
    lanes: [u32; 8],
    tnear: [[f32; WIDTH]; 8],
}

/// The slab test of node `n`'s 8 child boxes (`intersect_children` in `bvh/mod.rs`) for
/// every lane of `active` at once, one child at a time across the lanes: each lane's
/// arithmetic is that of its ray's own test, operation for operation, so it gets the same
/// bits.
#[inline(always)]
fn test_children(n: &CwBvhNode, l: &Lanes, active: u32) -> ChildHits {
    let ext = |k: usize| f32::from_bits((n.e[k] as u32) << 23);
    let p = [n.p.x, n.p.y, n.p.z];
    let mut scale = [[0.0f32; WIDTH]; 3];
    let mut offset = [[0.0f32; WIDTH]; 3];
    for a in 0..3 {
        for k in 0..WIDTH {
            scale[a][k] = ext(a) * l.inv[a][k];
            offset[a][k] = (p[a] - l.origin[a][k]) * l.inv[a][k];
        }
    }
    let lo = [&n.child_min_x, &n.child_min_y, &n.child_min_z];
    let hi = [&n.child_max_x, &n.child_max_y, &n.child_max_z];
    let mut out = ChildHits {
        lanes: [0; 8],
        tnear: [[0.0; WIDTH]; 8],
    };
    for i in 0..8 {
        if n.child_meta[i] == 0 {
            continue;
        }
        let mut hit = [0u8; WIDTH];
        for k in 0..WIDTH {
            // Axis a's entry and exit distances, nearer first.
            let slab = |a: usize| {
                let t_lo = lo[a][i] as f32 * scale[a][k] + offset[a][k];
                let t_hi = hi[a][i] as f32 * scale[a][k] + offset[a][k];
                if l.neg[a][k] {
                    (t_hi, t_lo)
                } else {
                    (t_lo, t_hi)
                }
            };
            let ((nx, fx), (ny, fy), (nz, fz)) = (slab(0), slab(1), slab(2));
            let t0 = fmax(fmax(nx, ny), fmax(nz, l.tmin[k]));
            let t1 = fmin(fmin(fx, fy), fmin(fz, l.tmax[k]));
            out.tnear[i][k] = t0;
            hit[k] = (t0 <= t1) as u8;
        }
        out.lanes[i] = lane_bits(hit) & active;
    }
    out
}

/// Closest hits of `rays` (at most [`WIDTH`]) into `out`: (BVH-ordered triangle, t).
///
/// With `ANY`, each ray's first hit found instead (an any-hit query: a ray stops at the first
/// triangle it hits, and children are visited in slot order, as in the one-ray any-hit
/// traversal), after testing BVH-ordered triangle `first` (if any) on every ray. Returns the
/// triangle that blocked the packet's last blocked ray (u32::MAX for none), for the next
/// packet's `first`.
#[inline(always)]
fn packet<const ANY: bool>(
    nodes: &[CwBvhNode],
    tris: &[RtTriangle],
    rays: &[Segment],
    first: u32,
    out: &mut [Option<(u32, f32)>],
) -> u32 {
    debug_assert!(rays.len() <= WIDTH && rays.len() == out.len());
    let mut l = Lanes {
        inv: [[1.0; WIDTH]; 3],
        neg: [[false; WIDTH]; 3],
        origin: [[0.0; WIDTH]; 3],
        // Unused lanes: a ray that hits nothing (tmax < tmin).
        dir: [[1.0; WIDTH]; 3],
        tmin: [0.0; WIDTH],
        tmax: [f32::NEG_INFINITY; WIDTH],
        best: [u32::MAX; WIDTH],
    };
    for (k, s) in rays.iter().enumerate() {
        let r: Ray = s.to_ray();
        for a in 0..3 {
            l.inv[a][k] = r.inv_direction[a];
            l.neg[a][k] = r.direction[a] < 0.0;
            l.origin[a][k] = r.origin[a];
            l.dir[a][k] = r.direction[a];
        }
        l.tmin[k] = r.tmin;
        l.tmax[k] = r.tmax;
    }
    let mut stack = [const { MaybeUninit::<Entry>::uninit() }; STACK];
    let mut sp = 0usize;
    let mut node = 0u32;
    let mut active = if nodes.is_empty() {
        0
    } else {
        (1u32 << rays.len()) - 1
    };
    // With `ANY`: the t of each lane's hit. A lane that has found one gets tmax = -infinity,
    // so that every box and triangle test fails for it from then on.
    let mut found = [f32::INFINITY; WIDTH];
    let mut take = |l: &mut Lanes, j: usize, k: u32, t: f32| {
        l.best[j] = k;
        if ANY {
            found[j] = t;
            l.tmax[j] = f32::NEG_INFINITY;
        } else {
            l.tmax[j] = t;
        }
    };
    if ANY && active != 0 {
        if let Some(tri) = tris.get(first as usize) {
            let t = intersect_lanes(tri, &l);
            for (j, &t) in t.iter().enumerate() {
                if active >> j & 1 != 0 && t < l.tmax[j] {
                    take(&mut l, j, first, t);
                    active &= !(1 << j);
                }
            }
        }
    }
    // The lanes without a hit yet (only tracked with `ANY`: when none is left, the packet is
    // done).
    let mut pending = active;
    'nodes: while active != 0 {
        let n = &nodes[node as usize];
        let boxes = test_children(n, &l, active);
        let union = boxes
            .lanes
            .iter()
            .enumerate()
            .fold(0, |u, (i, &m)| u | ((m != 0) as u32) << i);
        // The leaves hit by any ray, each triangle against all lanes; a lane takes it if its
        // ray hit the leaf's box.
        let mut leaves = union & !(n.imask as u32);
        while leaves != 0 {
            let i = leaves.trailing_zeros() as usize;
            leaves &= leaves - 1;
            let lanes = boxes.lanes[i];
            for k in leaf(n, i) {
                let t = intersect_lanes(&tris[k as usize], &l);
                for (j, &t) in t.iter().enumerate() {
                    if lanes >> j & 1 != 0 && t < l.tmax[j] {
                        take(&mut l, j, k, t);
                        if ANY {
                            pending &= !(1 << j);
                        }
                    }
                }
                if ANY && pending == 0 {
                    break 'nodes;
                }
            }
        }
        // The inner children hit by any ray that still starts before its closest hit,
        // nearest first by their nearest ray.
        let mut children = [(0.0f32, 0u32, 0u32); 8];
        let mut count = 0;
        let mut inner = union & n.imask as u32;
        while inner != 0 {
            let i = inner.trailing_zeros() as usize;
            inner &= inner - 1;
            let mut lanes = 0u32;
            let mut key = f32::INFINITY;
            for (j, &t) in boxes.tnear[i].iter().enumerate() {
                if boxes.lanes[i] >> j & 1 != 0 && t < l.tmax[j] {
                    lanes |= 1 << j;
                    key = key.min(t);
                }
            }
            if lanes != 0 {
                children[count] = (key, i as u32, lanes);
                count += 1;
            }
        }
        if !ANY {
            nearest_first(&mut children[..count], |c| c.0);
        }
        let index = |slot: u32| {
            let below = (n.imask as u32) & ((1u32 << slot) - 1);
            n.child_base_idx + below.count_ones()
        };
        if count > 0 {
            for &(_, slot, lanes) in children[1..count].iter().rev() {
                assert!(sp < STACK, "BVH deeper than the traversal stack");
                stack[sp].write(Entry {
                    node: index(slot),
                    lanes,
                    tnear: boxes.tnear[slot as usize],
                });
                sp += 1;
            }
            node = index(children[0].1);
            active = children[0].2;
            continue;
        }
        // Pop the next node that some ray still reaches before its closest hit.
        active = 0;
        while sp > 0 {
            sp -= 1;
            // SAFETY: entries below `sp` were written by the push above.
            let e = unsafe { stack[sp].assume_init() };
            let mut lanes = 0;
            for (j, &t) in e.tnear.iter().enumerate() {
                lanes |= ((e.lanes >> j & 1 != 0 && t < l.tmax[j]) as u32) << j;
            }
            if lanes != 0 {
                node = e.node;
                active = lanes;
                break;
            }
        }
    }
    let mut remember = u32::MAX;
    for (k, o) in out.iter_mut().enumerate() {
        let t = if ANY { found[k] } else { l.tmax[k] };
        *o = (l.best[k] != u32::MAX).then_some((l.best[k], t));
        if l.best[k] != u32::MAX {
            remember = l.best[k];
        }
    }
    remember
}

/// Every [`WIDTH`] rays of `rays` as a packet; with `ANY`, each packet first tests the
/// triangle that blocked the last blocked ray before it (`*first` at the start; left at the
/// last one found).
#[inline(always)]
fn packets<const ANY: bool>(
    nodes: &[CwBvhNode],
    tris: &[RtTriangle],
    rays: &[Segment],
    first: &mut u32,
    out: &mut [Option<(u32, f32)>],
) {
    for (r, o) in rays.chunks(WIDTH).zip(out.chunks_mut(WIDTH)) {
        let blocker = packet::<ANY>(nodes, tris, r, *first, o);
        if ANY && blocker != u32::MAX {
            *first = blocker;
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn packets_avx2<const ANY: bool>(
    nodes: &[CwBvhNode],
    tris: &[RtTriangle],
    rays: &[Segment],
    first: &mut u32,
    out: &mut [Option<(u32, f32)>],
) {
    packets::<ANY>(nodes, tris, rays, first, out)
}

/// [`packets`] on the AVX2 build where the CPU has it.
fn dispatch<const ANY: bool>(
    nodes: &[CwBvhNode],
    tris: &[RtTriangle],
    rays: &[Segment],
    first: &mut u32,
    out: &mut [Option<(u32, f32)>],
) {
    assert_eq!(rays.len(), out.len());
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        return unsafe { packets_avx2::<ANY>(nodes, tris, rays, first, out) };
    }
    packets::<ANY>(nodes, tris, rays, first, out)
}

/// The closest hit of every ray of `rays` into `out` (as long): (BVH-ordered triangle, t),
/// [`WIDTH`] neighbouring rays at a time.
pub(super) fn closest(
    nodes: &[CwBvhNode],
    tris: &[RtTriangle],
    rays: &[Segment],
    out: &mut [Option<(u32, f32)>],
) {
    let mut none = u32::MAX;
    dispatch::<false>(nodes, tris, rays, &mut none, out)
}

/// A hit on every ray of `rays` that has one, into `out` (as long): (BVH-ordered triangle,
/// t), the first one found; [`WIDTH`] neighbouring rays at a time, each packet first testing
/// BVH-ordered triangle `*last` on all its rays, which is left at the last blocker found.
/// Whether a ray has a hit never depends on `*last`.
pub(super) fn any(
    nodes: &[CwBvhNode],
    tris: &[RtTriangle],
    rays: &[Segment],
    last: &mut u32,
    out: &mut [Option<(u32, f32)>],
) {
    dispatch::<true>(nodes, tris, rays, last, out)
}
