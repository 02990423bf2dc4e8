//! Traversal of a batch of rays, interleaved: [`LANES`] rays are in flight at once, and
//! they advance in rounds of two halves. In the first, each ray tests its node's child boxes
//! and prefetches the triangles of the leaves it hit; in the second, each tests those
//! triangles, picks its next node and prefetches it. While one ray's memory arrives the other
//! rays work. A ray that finishes makes room for the batch's next one.
//!
//! Scattered rays (bounces and their shadow rays) otherwise wait on a cache miss at nearly
//! every node and triangle. Measured on one thread over the benchmark's bounce and shadow
//! rays of a 2048 mono view: 1.1x (bounces, with their f64 refinement) and 1.25x (shadow
//! rays) in the 100 k room, 1.35x and 1.7x in the 1M room, whose nodes and triangles do not
//! fit in the L2 cache. 16 lanes did better than 8 (1.05x and 1.2x in the 100 k room) and 4.
//! Alternating the two halves per ray instead of in rounds cost 5 % against one ray at a
//! time there: which half a ray is in was a branch mispredicted at every step.
//!
//! Each ray visits the same nodes and tests the same triangles in the same order as
//! `traverse_nodes!` (in `bvh/mod.rs`) would, so the answers are the same, bit for bit.

use std::mem::MaybeUninit;

use obvhs::{cwbvh::node::CwBvhNode, ray::Ray, rt_triangle::RtTriangle};

use super::{STACK, Segment, hit_distance, inner_children, intersect_children, leaf};

/// Rays in flight at once.
const LANES: usize = 16;

/// One ray in flight: the state `traverse_nodes!` (in `bvh/mod.rs`) keeps in locals.
struct Lane {
    ray: Ray,
    neg: [bool; 3],
    node: u32,
    best: u32,
    /// The box test's result for `node`, kept between the two phases.
    mask: u32,
    tnear: [f32; 8],
    /// Whether the lane holds a ray.
    live: bool,
    /// Which ray of the batch this is.
    index: usize,
    sp: usize,
}

/// The lanes' traversal stacks, entry `k` of every lane side by side (`[k][lane]`): their
/// tops share cache lines instead of lying a page apart, where they would compete for the
/// same few lines of the L1 cache.
type Stacks = [[MaybeUninit<(u32, f32)>; LANES]; STACK];

#[inline(always)]
fn prefetch(p: *const u8) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch is a hint; it never faults, whatever the address.
    unsafe {
        std::arch::x86_64::_mm_prefetch(p.cast::<i8>(), std::arch::x86_64::_MM_HINT_T0)
    }
}

/// Prefetches every cache line of `v`.
#[inline(always)]
pub(super) fn prefetch_all<T>(v: &T) {
    let p = (v as *const T).cast::<u8>();
    let mut off = 0;
    while off < size_of::<T>() {
        prefetch(p.wrapping_add(off));
        off += 64;
    }
    prefetch(p.wrapping_add(size_of::<T>() - 1));
}

/// The first half of a step: `lane`'s node's box test; prefetches the triangles of the leaves
/// it hits.
#[inline(always)]
fn test_node<const SCATTERED: bool>(lane: &mut Lane, nodes: &[CwBvhNode], tris: &[RtTriangle]) {
    let n = &nodes[lane.node as usize];
    let (mask, tnear) = intersect_children::<SCATTERED>(n, &lane.ray, lane.neg, lane.ray.tmax);
    lane.mask = mask;
    lane.tnear = tnear;
    let mut leaves = mask & !(n.imask as u32);
    while leaves != 0 {
        let i = leaves.trailing_zeros() as usize;
        leaves &= leaves - 1;
        for k in leaf(n, i) {
            prefetch_all(&tris[k as usize]);
        }
    }
}

/// The second half: the leaves' triangles, then the next node (prefetched); returns whether
/// the ray is done.
#[inline(always)]
fn test_leaves<const ANY: bool>(
    (lane, l): (&mut Lane, usize),
    stacks: &mut Stacks,
    nodes: &[CwBvhNode],
    tris: &[RtTriangle],
) -> bool {
    let n = &nodes[lane.node as usize];
    let mask = lane.mask;
    let mut leaves = mask & !(n.imask as u32);
    while leaves != 0 {
        let i = leaves.trailing_zeros() as usize;
        leaves &= leaves - 1;
        for k in leaf(n, i) {
            let t = hit_distance(&tris[k as usize], &lane.ray);
            if t < lane.ray.tmax {
                lane.ray.tmax = t;
                lane.best = k;
                if ANY {
                    return true;
                }
            }
        }
    }
    let mut children = [(0.0f32, 0u32); 8];
    let count = inner_children::<ANY>(n, mask, &lane.tnear, lane.ray.tmax, &mut children);
    if count > 0 {
        for &(t, idx) in children[1..count].iter().rev() {
            assert!(lane.sp < STACK, "BVH deeper than the traversal stack");
            stacks[lane.sp][l].write((idx, t));
            lane.sp += 1;
        }
        lane.node = children[0].1;
    } else {
        loop {
            if lane.sp == 0 {
                return true;
            }
            lane.sp -= 1;
            // SAFETY: entries below `sp` were written by the push above.
            let (idx, t) = unsafe { stacks[lane.sp][l].assume_init() };
            if t < lane.ray.tmax {
                lane.node = idx;
                break;
            }
        }
    }
    prefetch_all(&nodes[lane.node as usize]);
    false
}

/// Traces every ray of `rays`; `out[i]` gets ray i's closest (or, with `ANY`, first found)
/// hit: (index into the BVH-ordered triangles, t).
macro_rules! traverse_batch {
    ($any:ident, $scattered:ident, $nodes:expr, $tris:expr, $rays:expr, $out:expr) => {{
        let (nodes, tris, rays, out): (
            &[CwBvhNode],
            &[RtTriangle],
            &[Segment],
            &mut [Option<(u32, f32)>],
        ) = ($nodes, $tris, $rays, $out);
        assert_eq!(rays.len(), out.len());
        if nodes.is_empty() {
            out.fill(None);
            return;
        }
        let mut lanes: [Lane; LANES] = std::array::from_fn(|_| Lane {
            ray: Ray::new(glam::Vec3A::ZERO, glam::Vec3A::X, 0.0, 0.0),
            neg: [false; 3],
            node: 0,
            best: u32::MAX,
            mask: 0,
            tnear: [0.0; 8],
            live: false,
            index: 0,
            sp: 0,
        });
        // Uninitialised: only entries below a lane's `sp` are ever read.
        let mut stacks: Stacks = [[const { MaybeUninit::uninit() }; LANES]; STACK];
        let mut next = 0;
        let start = |lane: &mut Lane, next: &mut usize| {
            if *next == rays.len() {
                lane.live = false;
                return;
            }
            let ray = rays[*next].to_ray();
            lane.ray = ray;
            lane.neg = [
                ray.direction.x < 0.0,
                ray.direction.y < 0.0,
                ray.direction.z < 0.0,
            ];
            lane.node = 0;
            lane.best = u32::MAX;
            lane.sp = 0;
            lane.index = *next;
            lane.live = true;
            *next += 1;
        };
        for lane in &mut lanes {
            start(lane, &mut next);
        }
        loop {
            let mut live = false;
            for lane in &mut lanes {
                if lane.live {
                    test_node::<$scattered>(lane, nodes, tris);
                    live = true;
                }
            }
            if !live {
                break;
            }
            for (l, lane) in lanes.iter_mut().enumerate() {
                if lane.live && test_leaves::<$any>((lane, l), &mut stacks, nodes, tris) {
                    out[lane.index] = (lane.best != u32::MAX).then_some((lane.best, lane.ray.tmax));
                    start(lane, &mut next);
                }
            }
        }
    }};
}

fn batch_portable<const ANY: bool, const SCATTERED: bool>(
    nodes: &[CwBvhNode],
    tris: &[RtTriangle],
    rays: &[Segment],
    out: &mut [Option<(u32, f32)>],
) {
    traverse_batch!(ANY, SCATTERED, nodes, tris, rays, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn batch_avx2<const ANY: bool, const SCATTERED: bool>(
    nodes: &[CwBvhNode],
    tris: &[RtTriangle],
    rays: &[Segment],
    out: &mut [Option<(u32, f32)>],
) {
    traverse_batch!(ANY, SCATTERED, nodes, tris, rays, out)
}

/// [`traverse_batch`] on the AVX2 build where the CPU has it (as [`super::Bvh::traverse`]).
pub(super) fn traverse<const ANY: bool, const SCATTERED: bool>(
    nodes: &[CwBvhNode],
    tris: &[RtTriangle],
    rays: &[Segment],
    out: &mut [Option<(u32, f32)>],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        return unsafe { batch_avx2::<ANY, SCATTERED>(nodes, tris, rays, out) };
    }
    batch_portable::<ANY, SCATTERED>(nodes, tris, rays, out)
}
