//! The binary tree of the BVH build, on all cores: PLOC, parallel locally-ordered clustering
//! (Meister and Bittner 2018).
//!
//! Triangles are sorted along a Morton curve, then merged in rounds: in each round every
//! cluster looks for the neighbour within `radius` places on the curve whose union box has
//! the smallest surface area, and pairs that choose each other merge. Each round is three
//! parallel passes over the clusters (choose, count, write) with prefix sums between them,
//! so the tree depends on the triangles only, never on the thread count.
//!
//! obvhs has the same builder, serial unless its `parallel` feature is on, and that feature
//! also switches its reinsertion to sorts whose order of ties depends on the thread count.

use std::sync::atomic::{AtomicU32, Ordering};

use glam::{Mat4, Vec3A, Vec4};
use obvhs::{
    aabb::Aabb,
    bvh2::{Bvh2, node::Bvh2Node},
};
use rayon::prelude::*;

/// Neighbours searched on each side from the third round on (obvhs's `Low` distance).
const RADIUS: usize = 6;
/// The first rounds, where nearly every cluster is a single triangle, search one neighbour
/// on each side.
const NARROW_ROUNDS: usize = 2;
/// Clusters per parallel task in the neighbour search.
const NEIGHBOUR_CHUNK: usize = 4096;
/// Clusters per parallel task in the count and write passes.
const CHUNK: usize = 1 << 14;

/// Builds the binary tree of the `n` primitives whose boxes `aabb` gives: leaves of one
/// primitive (`first_index` is its index, `primitive_indices` the identity), children of a
/// node side by side, parents before children, the root at 0; `parents` filled (as obvhs's
/// `Bvh2::update_parents` fills it).
///
/// # Panics
/// If a box holds a NaN (a round then cannot merge the last clusters).
pub(super) fn build(n: usize, aabb: impl Fn(usize) -> Aabb + Sync) -> Bvh2 {
    let mut bvh = Bvh2 {
        primitive_indices: (0..n as u32).into_par_iter().collect(),
        children_are_ordered_after_parents: true,
        ..Bvh2::default()
    };
    if n == 0 {
        return bvh;
    }
    // Zeroed pages from the OS: the parallel passes that first write them fault them in.
    // Room for a multiple of 4 nodes, so that the buffer holds a whole number of the
    // traversal's triangles (4 nodes of 48 bytes are 3 of 64), which reuse it once the tree
    // is collapsed (see `in_bvh_order`).
    let mut nodes: Vec<Bvh2Node> = bytemuck::zeroed_vec((2 * n).next_multiple_of(4));
    nodes.truncate(2 * n - 1);
    // Each merged child's children learn their parent when the child reaches its place; the
    // root's children keep 0, the root's own entry. (A pass over the finished tree took
    // 7 ms of the 1M room's reinsertion.)
    let parents: Vec<AtomicU32> = bytemuck::zeroed_vec(nodes.len());
    // A round's clusters are either at the bottom of `nodes` or in `spare`, in turn. Merged
    // children are written from the end of `nodes` down (the last merge at 1 and 2), and a
    // round of c clusters has its children's free end at 2c - 1, above the clusters, so the
    // sorted leaves go straight into `nodes` and only the first round's output needs a
    // buffer of its own. (With the leaves in a buffer of their own, the 1M room's build
    // touched 46 MB more.)
    let mut spare: Vec<Bvh2Node> = bytemuck::zeroed_vec(n);
    curve_order(&aabb, &mut nodes[..n], &mut spare);
    let (mut len, mut in_nodes, mut insert) = (n, true, 2 * n - 1);
    let mut rounds = 0;
    let mut best = Vec::with_capacity(n);
    while len > 1 {
        let radius = if rounds < NARROW_ROUNDS { 1 } else { RADIUS };
        let cur = if in_nodes {
            &nodes[..len]
        } else {
            &spare[..len]
        };
        let plan = plan_round(cur, &mut best, radius);
        if in_nodes && 2 * plan.pairs > insert - len {
            // Every cluster pairs up: the lowest children would overwrite the last cluster.
            spare[..len].copy_from_slice(&nodes[..len]);
            in_nodes = false;
        }
        let below = insert - 2 * plan.pairs;
        if in_nodes {
            let (cur, free) = nodes[..insert].split_at_mut(len);
            let next = &mut spare[..plan.clusters];
            let children = &mut free[below - len..];
            write_round(cur, &best, &plan, next, children, below, &parents);
        } else {
            let (free, children) = nodes[..insert].split_at_mut(below);
            let next = &mut free[..plan.clusters];
            write_round(&spare[..len], &best, &plan, next, children, below, &parents);
        }
        (len, in_nodes, insert) = (plan.clusters, !in_nodes, below);
        rounds += 1;
    }
    debug_assert_eq!(insert, 1);
    if !in_nodes {
        nodes[0] = spare[0];
    }
    bvh.nodes = nodes;
    bvh.parents = parents.into_iter().map(AtomicU32::into_inner).collect();
    // Each round deepens the tree by one level at most.
    bvh.max_depth = bvh.max_depth.max(rounds + 1);
    bvh
}

/// Writes the `leaves.len()` leaves in the order of their box centres along a 63-bit Morton
/// curve over the centres' bounds (21 bits per axis), ties in the code broken by triangle
/// index. `scratch` holds the sorted keys on the way; it must be as long as `leaves`.
fn curve_order(
    aabb: &(impl Fn(usize) -> Aabb + Sync),
    leaves: &mut [Bvh2Node],
    scratch: &mut [Bvh2Node],
) {
    let n = leaves.len();
    let centre = |i: usize| aabb(i).center();
    let bounds = (0..n)
        .into_par_iter()
        .map(|i| Aabb::new(centre(i), centre(i)))
        .reduce(Aabb::empty, |a, b| a.union(&b));
    const CELLS: f32 = (1u32 << 21) as f32;
    let scale = Vec3A::splat(CELLS) / (bounds.max - bounds.min).max(Vec3A::splat(1e-30));
    let key = |i: usize| {
        let q = ((centre(i) - bounds.min) * scale).clamp(Vec3A::ZERO, Vec3A::splat(CELLS - 1.0));
        // z in the top bit, as obvhs does. With the longest axis there (x) the rooms had a
        // lower surface-area cost, but the 100k room's camera rays took 15 % more traversal
        // instructions. A coarser code (14 bits per axis, the triangle index in the low bits
        // of one u64 key) took 15 % more at 1M triangles.
        CurveKey {
            code: spread(q.z as u32) << 2 | spread(q.y as u32) << 1 | spread(q.x as u32),
            index: i as u32,
            zero: 0,
        }
    };
    // The keys go into the leaves' memory (unused until the end), then sorted into the
    // scratch's, so that they need no pages of their own.
    let unsorted = &mut bytemuck::cast_slice_mut::<_, CurveKey>(leaves)[..n];
    let sorted = &mut bytemuck::cast_slice_mut::<_, CurveKey>(scratch)[..n];
    sort_keys(key, unsorted, sorted);
    leaves
        .par_iter_mut()
        .zip(&*sorted)
        .for_each(|(leaf, k)| *leaf = Bvh2Node::new(aabb(k.index as usize), 1, k.index));
}

/// A triangle's place on the Morton curve: its code, ties broken by its index.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct CurveKey {
    /// 63 bits.
    code: u64,
    index: u32,
    /// Always 0 (so that the key has no padding).
    zero: u32,
}

/// Writes `key(i)` to `unsorted[i]` for every i, then the keys in ascending order to
/// `sorted` (as long). Codes must be below 2^63. A bucket sort: the keys are spread by their
/// code's top bits (up to 16, about 8 keys per bucket) and each bucket is then sorted alone.
/// (rayon's parallel sort took 24-31 ms for the 1M room's keys.)
fn sort_keys(
    key: impl Fn(usize) -> CurveKey + Sync,
    unsorted: &mut [CurveKey],
    sorted: &mut [CurveKey],
) {
    let n = unsorted.len();
    assert_eq!(sorted.len(), n);
    if n == 0 {
        return;
    }
    let bits = n.ilog2().saturating_sub(3).clamp(1, 16);
    let buckets = 1usize << bits;
    let bucket = |k: &CurveKey| (k.code >> (63 - bits)) as usize;
    // One part per thread: each counts, then places, its own keys.
    let len = n.div_ceil(rayon::current_num_threads().clamp(1, n));
    let counts: Vec<Vec<u32>> = unsorted
        .par_chunks_mut(len)
        .enumerate()
        .map(|(c, part)| {
            let mut count = vec![0u32; buckets];
            for (j, slot) in part.iter_mut().enumerate() {
                *slot = key(c * len + j);
                count[bucket(slot)] += 1;
            }
            count
        })
        .collect();
    // Each bucket's keys from part 0, then from part 1, ...: a slice of `sorted` for each
    // (part, bucket).
    let mut places: Vec<Vec<&mut [CurveKey]>> =
        counts.iter().map(|_| Vec::with_capacity(buckets)).collect();
    let mut sizes = Vec::with_capacity(buckets);
    let mut rest = &mut *sorted;
    for b in 0..buckets {
        let mut size = 0;
        for (part, count) in places.iter_mut().zip(&counts) {
            let (place, tail) = std::mem::take(&mut rest).split_at_mut(count[b] as usize);
            part.push(place);
            rest = tail;
            size += count[b] as usize;
        }
        sizes.push(size);
    }
    unsorted
        .par_chunks(len)
        .zip(places)
        .for_each(|(part, mut places)| {
            for k in part {
                let b = bucket(k);
                let (first, tail) = std::mem::take(&mut places[b])
                    .split_first_mut()
                    .expect("counted");
                *first = *k;
                places[b] = tail;
            }
        });
    let mut rest = sorted;
    let mut by_bucket = Vec::with_capacity(buckets);
    for size in sizes {
        let (keys, tail) = std::mem::take(&mut rest).split_at_mut(size);
        by_bucket.push(keys);
        rest = tail;
    }
    by_bucket.into_par_iter().with_min_len(64).for_each(|keys| {
        // A scene crowded into one corner of its bounds makes large buckets.
        if keys.len() > 1 << 15 {
            keys.par_sort_unstable();
        } else {
            keys.sort_unstable();
        }
    });
}

/// The low 21 bits of `x`, moved to every third bit.
fn spread(x: u32) -> u64 {
    let mut x = u64::from(x) & 0x1f_ffff;
    x = (x | x << 32) & 0x001f_0000_0000_ffff;
    x = (x | x << 16) & 0x001f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    x = (x | x << 2) & 0x1249_2492_4924_9249;
    x
}

/// What one round will make: per chunk of clusters, how many clusters it passes on and how
/// many pairs it merges.
struct Plan {
    chunks: Vec<std::ops::Range<usize>>,
    counts: Vec<(usize, usize)>,
    /// Clusters left for the next round.
    clusters: usize,
    /// Pairs merged.
    pairs: usize,
}

/// Writes to `out[u]` the neighbour of cluster `s + u` within `R` places whose union with it
/// has the smallest surface area; ties go to the higher index (as in obvhs: on the rooms,
/// ties to the lower index cost camera rays 4 % more traversal work). Pairs are ranked by
/// area, then by their higher index, then by their lower one, and each cluster picks its
/// best pair in that order, so the best pair of all picks itself and every round merges at
/// least one. A cluster with no neighbour (a NaN area loses every comparison) picks itself.
///
/// Four clusters at a time, with no data-dependent branches: the part's boxes are copied
/// into one array per coordinate, each pair's area is computed once (for the lower of the
/// two, `R` arrays of areas by distance), and each cluster then takes its candidates in
/// ascending order with "the last of the cheapest" as the rule. The same operations as
/// obvhs's `Aabb::union` and `half_area`, in the same order, so the areas are the same. (On
/// one thread, in the 1M room's rounds at R = 6, with the pass that counts the merges: one
/// cluster at a time, with a branch per comparison, 50-80 ns per cluster; without the
/// branches, 39-48 ns; four at a time, 25-30 ns. The transposed copy and loading each group's
/// rows once then took the search alone from 16-17 to 13 ns per cluster.)
fn best_neighbours<const R: usize>(cur: &[Bvh2Node], s: usize, out: &mut [u32]) {
    let groups = out.len().div_ceil(4);
    // Array index t is cluster s + t - R. Areas are needed from t = 0 (the first cluster's
    // candidates below it) to past the last group.
    let t_len = (4 * groups + R).next_multiple_of(4);
    let soa_len = t_len + R;
    let mut soa = vec![f32::NAN; 6 * soa_len];
    let (mins, maxs) = soa.split_at_mut(3 * soa_len);
    // The clusters' places: t_lo..t_hi (NaN outside), four boxes at a time turned into one
    // row per coordinate.
    let (t_lo, t_hi) = (R.saturating_sub(s), (cur.len() + R - s).min(soa_len));
    let mut t = t_lo;
    while t < t_hi {
        let c = s + t - R;
        if t + 4 <= t_hi {
            let b = [0, 1, 2, 3].map(|l| cur[c + l].aabb());
            let rows = |v: [Vec3A; 4]| {
                Mat4::from_cols_array_2d(&v.map(|v| v.extend(0.0).to_array())).transpose()
            };
            let (lo, hi) = (rows(b.map(|b| b.min)), rows(b.map(|b| b.max)));
            for axis in 0..3 {
                lo.col(axis).write_to_slice(&mut mins[axis * soa_len + t..]);
                hi.col(axis).write_to_slice(&mut maxs[axis * soa_len + t..]);
            }
            t += 4;
        } else {
            let b = cur[c].aabb();
            for axis in 0..3 {
                mins[axis * soa_len + t] = b.min[axis];
                maxs[axis * soa_len + t] = b.max[axis];
            }
            t += 1;
        }
    }
    let lanes = |v: &[f32], axis: usize, t: usize| Vec4::from_slice(&v[axis * soa_len + t..]);
    // areas[(k - 1) * t_len + t]: the union of the boxes at t and t + k.
    let mut areas = vec![0.0f32; R * t_len];
    for t in (0..t_len).step_by(4) {
        let lo = [0, 1, 2].map(|axis| lanes(mins, axis, t));
        let hi = [0, 1, 2].map(|axis| lanes(maxs, axis, t));
        for k in 1..=R {
            let d = [0, 1, 2].map(|axis| {
                hi[axis].max(lanes(maxs, axis, t + k)) - lo[axis].min(lanes(mins, axis, t + k))
            });
            let area = (d[0] + d[1]) * d[2] + d[0] * d[1];
            area.write_to_slice(&mut areas[(k - 1) * t_len + t..]);
        }
    }
    for k in 1..=R {
        // Pairs with a place outside the clusters get NaN here, not from the NaN boxes: SSE's
        // `min` and `max` return their second operand when either is NaN (so a NaN box below
        // is lost), and glam's scalar fallback, `f32::min`, drops a NaN in either place.
        let below = R.saturating_sub(s).min(t_len);
        let above = (cur.len() + R).saturating_sub(s + k).clamp(below, t_len);
        let row = &mut areas[(k - 1) * t_len..k * t_len];
        row[..below].fill(f32::NAN);
        row[above..].fill(f32::NAN);
    }
    for g in 0..groups {
        let t = R + 4 * g;
        let (mut best, mut offset) = (Vec4::INFINITY, Vec4::ZERO);
        let mut take = |at: usize, k: usize, d: f32| {
            let area = Vec4::from_slice(&areas[(k - 1) * t_len + at..]);
            let better = area.cmple(best);
            best = Vec4::select(better, area, best);
            offset = Vec4::select(better, Vec4::splat(d), offset);
        };
        // Candidates in ascending order: those below, nearest last, then those above.
        for k in (1..=R).rev() {
            take(t - k, k, -(k as f32));
        }
        for k in 1..=R {
            take(t, k, k as f32);
        }
        for (l, d) in offset.to_array().into_iter().enumerate() {
            let u = 4 * g + l;
            if u < out.len() {
                out[u] = (s + u).wrapping_add_signed(d as isize) as u32;
            }
        }
    }
}

/// The first half of a round: every cluster's best neighbour (into `best`), and what the
/// round will make.
fn plan_round(cur: &[Bvh2Node], best: &mut Vec<u32>, radius: usize) -> Plan {
    // Rounds only shrink: after the first, this takes no time.
    best.resize(cur.len(), 0);
    best.par_chunks_mut(NEIGHBOUR_CHUNK)
        .enumerate()
        .for_each(|(c, out)| {
            let s = c * NEIGHBOUR_CHUNK;
            match radius {
                1 => best_neighbours::<1>(cur, s, out),
                RADIUS => best_neighbours::<RADIUS>(cur, s, out),
                _ => unreachable!("radius {radius}"),
            }
        });
    let best = &best[..];
    let chunks: Vec<std::ops::Range<usize>> = (0..cur.len())
        .step_by(CHUNK)
        .map(|s| s..(s + CHUNK).min(cur.len()))
        .collect();
    let counts: Vec<(usize, usize)> = chunks
        .par_iter()
        .map(|r| {
            r.clone()
                .fold((0, 0), |(out, pairs), i| match role(best, i) {
                    Role::Stay => (out + 1, pairs),
                    Role::Merge(_) => (out + 1, pairs + 1),
                    Role::Vanish => (out, pairs),
                })
        })
        .collect();
    let clusters: usize = counts.iter().map(|c| c.0).sum();
    let pairs: usize = counts.iter().map(|c| c.1).sum();
    assert!(
        pairs > 0,
        "a PLOC round merged nothing (a NaN in a triangle's box?)"
    );
    Plan {
        chunks,
        counts,
        clusters,
        pairs,
    }
}

/// The second half of a round: mutual pairs merge into a parent placed where the lower of
/// the two was; the others stay. Writes the next round's clusters to `next` (in curve order)
/// and the merged children to `children` (whose first node is node `base` of the tree), the
/// first pair of the curve highest. Sets the parent of the merged children's own children.
fn write_round(
    cur: &[Bvh2Node],
    best: &[u32],
    plan: &Plan,
    next: &mut [Bvh2Node],
    children: &mut [Bvh2Node],
    base: usize,
    parents: &[AtomicU32],
) {
    let place = |child: Bvh2Node, at: usize| {
        if !child.is_leaf() {
            let f = child.first_index as usize;
            // Relaxed is enough: each entry is written once, and the rayon join that ends
            // the round publishes it.
            parents[f].store(at as u32, Ordering::Relaxed);
            parents[f + 1].store(at as u32, Ordering::Relaxed);
        }
        child
    };
    let role = |i: usize| role(best, i);
    // Disjoint output slices per chunk: clusters forwards in `next`, children backwards from
    // the end of `children`.
    let (mut rest_next, mut rest_nodes) = (next, children);
    let mut below = base; // global index of rest_nodes[0]
    let mut parts = Vec::with_capacity(plan.chunks.len());
    for &(out, p) in &plan.counts {
        let (n, r) = rest_next.split_at_mut(out);
        rest_next = r;
        parts.push((n, p));
    }
    // The first chunk's children sit highest: take the node slices from the bottom, last
    // chunk first.
    let mut node_parts = Vec::with_capacity(plan.chunks.len());
    for &(_, p) in plan.counts.iter().rev() {
        let (n, r) = rest_nodes.split_at_mut(2 * p);
        node_parts.push((n, below));
        below += 2 * p;
        rest_nodes = r;
    }
    node_parts.reverse();
    let tasks: Vec<_> = plan
        .chunks
        .iter()
        .cloned()
        .zip(parts)
        .zip(node_parts)
        .map(|((range, (next_part, _)), node_part)| (range, next_part, node_part))
        .collect();
    tasks
        .into_par_iter()
        .for_each(|(range, next_part, (node_part, base))| {
            let mut out = 0;
            // Pairs of this chunk fill its slice from the top down.
            let mut slot = node_part.len();
            for i in range {
                match role(i) {
                    Role::Stay => {
                        next_part[out] = cur[i];
                        out += 1;
                    }
                    Role::Merge(j) => {
                        slot -= 2;
                        node_part[slot] = place(cur[i], base + slot);
                        node_part[slot + 1] = place(cur[j], base + slot + 1);
                        let b = cur[i].aabb().union(cur[j].aabb());
                        next_part[out] = Bvh2Node::new(b, 0, (base + slot) as u32);
                        out += 1;
                    }
                    Role::Vanish => {}
                }
            }
        });
}

/// Cluster i of a round: merges as the lower of a mutual pair, vanishes as the upper, or
/// stays.
fn role(best: &[u32], i: usize) -> Role {
    let j = best[i] as usize;
    if j == i || best[j] as usize != i {
        Role::Stay
    } else if i < j {
        Role::Merge(j)
    } else {
        Role::Vanish
    }
}

#[derive(Clone, Copy)]
enum Role {
    Stay,
    Merge(usize),
    Vanish,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::fixtures::{in_pool, room, soup};
    use bytemuck::Zeroable;
    use obvhs::{
        BvhBuildParams, bvh2::reinsertion::ReinsertionOptimizer, ploc::PlocBuilder,
        triangle::Triangle,
    };

    fn build_tris(tris: &[Triangle]) -> Bvh2 {
        build(tris.len(), |i| tris[i].aabb())
    }

    /// Surface-area cost of a binary tree: expected node visits (1 each) and triangle tests
    /// (1 each) for a ray through the root box, from the boxes alone.
    fn sah(bvh: &Bvh2) -> f64 {
        let root = f64::from(bvh.nodes[0].aabb().half_area());
        bvh.nodes
            .iter()
            .map(|n| f64::from(n.aabb().half_area()))
            .sum::<f64>()
            / root
    }

    #[test]
    fn the_tree_holds_every_triangle_once_in_boxes_that_contain_them() {
        for tris in [
            soup(1, 1),
            soup(2, 1),
            soup(3, 2),
            soup(1000, 3),
            room(30_000),
        ] {
            let bvh = build_tris(&tris);
            assert_eq!(bvh.nodes.len(), 2 * tris.len() - 1);
            // obvhs's validation: every primitive reached once, every box tight around its
            // children and triangles, children after parents.
            let r = bvh.validate(&tris, false, true);
            assert_eq!(r.discovered_primitives.len(), tris.len());
            assert_eq!(r.node_count, bvh.nodes.len());
            for (i, node) in bvh.nodes.iter().enumerate() {
                if !node.is_leaf() {
                    assert!(node.first_index as usize > i, "children after parents");
                }
            }
        }
        assert!(build_tris(&[]).nodes.is_empty());
    }

    #[test]
    fn keys_come_out_sorted_by_code_then_index() {
        let mut rng = crate::sampler::Rng::new(1, 2, 3, 4);
        // Random 63-bit codes; codes from a handful of values (many ties, broken by index);
        // and codes that all share their top 31 bits (one bucket, sorted in parallel).
        let random: Vec<u64> = (0..5000).map(|_| rng.next_u64() >> 1).collect();
        let ties: Vec<u64> = (0..3000).map(|_| (rng.next_u64() % 5) << 58).collect();
        let crowded: Vec<u64> = (0..40_000)
            .map(|_| 0x5555_5555u64 << 32 | rng.next_u64() >> 32)
            .collect();
        for codes in [
            &random[..1],
            &random[..2],
            &random[..7],
            &random,
            &ties,
            &crowded,
        ] {
            let key = |i: usize| CurveKey {
                code: codes[i],
                index: i as u32,
                zero: 0,
            };
            let mut expected: Vec<(u64, u32)> =
                (0..codes.len()).map(|i| (codes[i], i as u32)).collect();
            expected.sort();
            for threads in [1, 2, 3] {
                let mut unsorted = vec![CurveKey::zeroed(); codes.len()];
                let mut sorted = vec![CurveKey::zeroed(); codes.len()];
                in_pool(threads, || sort_keys(key, &mut unsorted, &mut sorted));
                let got: Vec<(u64, u32)> = sorted.iter().map(|k| (k.code, k.index)).collect();
                assert!(got == expected, "{} keys, {threads} threads", codes.len());
                assert!((0..codes.len()).all(|i| unsorted[i] == key(i)));
            }
        }
    }

    #[test]
    fn spread_moves_each_bit_to_every_third_place() {
        assert_eq!(spread(0b1), 0b1);
        assert_eq!(spread(0b1011), 0b1_000_001_001);
        assert_eq!(spread(0x1f_ffff), 0x1249_2492_4924_9249);
        // Bits above the 21st are dropped.
        assert_eq!(spread(1 << 21), 0);
    }

    #[test]
    fn each_cluster_picks_its_cheapest_neighbour() {
        // Every box three times in a row, so that ties occur.
        let tris = soup(3000, 4);
        let cur: Vec<Bvh2Node> = (0..tris.len())
            .map(|i| Bvh2Node::new(tris[i / 3].aabb(), 1, i as u32))
            .collect();
        for (radius, part) in [
            (1, 1),
            (1, 1000),
            (3, 7),
            (RADIUS, 1),
            (RADIUS, 2),
            (RADIUS, 999),
        ] {
            // Searched in parts of `part` clusters, the last one shorter.
            let mut best = vec![u32::MAX; cur.len()];
            for (c, out) in best.chunks_mut(part).enumerate() {
                match radius {
                    1 => best_neighbours::<1>(&cur, c * part, out),
                    3 => best_neighbours::<3>(&cur, c * part, out),
                    _ => best_neighbours::<RADIUS>(&cur, c * part, out),
                }
            }
            for i in 0..cur.len() {
                let b = best[i] as usize;
                // Written out: every neighbour in order, the last of the cheapest wins.
                let (lo, hi) = (i.saturating_sub(radius), (i + radius).min(cur.len() - 1));
                let area = |j: usize| cur[i].aabb().union(cur[j].aabb()).half_area();
                let cheapest = (lo..=hi)
                    .filter(|&j| j != i)
                    .map(area)
                    .fold(f32::INFINITY, f32::min);
                let expected = (lo..=hi).rev().find(|&j| j != i && area(j) == cheapest);
                assert_eq!(
                    Some(b),
                    expected,
                    "cluster {i}, radius {radius}, part {part}"
                );
            }
        }
    }

    #[test]
    fn the_tree_is_the_same_for_any_thread_count() {
        let tris = room(60_000);
        let one = in_pool(1, || build_tris(&tris));
        for threads in [2, 3] {
            let other = in_pool(threads, || build_tris(&tris));
            assert!(
                bytemuck::cast_slice::<_, u8>(&one.nodes)
                    == bytemuck::cast_slice::<_, u8>(&other.nodes),
                "{threads} threads"
            );
        }
    }

    #[test]
    fn parents_are_those_of_obvhs_update_parents() {
        // Two triangles: the one round pairs every cluster (the copy into `spare`).
        for (tris, threads) in [(soup(1, 2), 1), (soup(2, 2), 1), (soup(20_000, 3), 2)] {
            let tree = in_pool(threads, || build_tris(&tris));
            let mut reference = tree.clone();
            reference.parents.clear();
            reference.update_parents();
            assert!(
                tree.parents == reference.parents,
                "{} triangles, {threads} threads",
                tris.len()
            );
        }
        // Every internal node is its children's parent, on 3 threads.
        let tris = room(30_000);
        let tree = in_pool(3, || build_tris(&tris));
        for (i, node) in tree.nodes.iter().enumerate() {
            if !node.is_leaf() {
                let f = node.first_index as usize;
                assert_eq!([tree.parents[f], tree.parents[f + 1]], [i as u32; 2]);
            }
        }
        assert_eq!(tree.parents.len(), tree.nodes.len());
    }

    #[test]
    fn the_tree_is_as_good_as_obvhs_ploc() {
        // Same algorithm and search distance; the Morton grid and tie-breaks differ, so the
        // trees differ a little: alone and after obvhs's reinsertion pass (the build's next
        // step), ours cost from 5 % less to 1 % more here. (The surface-area cost does not
        // rank trees the way rays do: bvh::tests compares the work they cost rays.)
        let p = BvhBuildParams::fast_build();
        let reinserted = |mut bvh: Bvh2| {
            ReinsertionOptimizer::default().run(&mut bvh, p.reinsertion_batch_ratio, None);
            bvh
        };
        for tris in [soup(20_000, 9), room(50_000)] {
            let reference = PlocBuilder::with_capacity(tris.len()).build(
                p.ploc_search_distance,
                &tris,
                (0..tris.len() as u32).collect(),
                p.sort_precision,
                p.search_depth_threshold,
            );
            let ours = build_tris(&tris);
            let (a, b) = (sah(&ours), sah(&reference));
            let (ra, rb) = (sah(&reinserted(ours)), sah(&reinserted(reference)));
            for (what, ours, theirs) in [("alone", a, b), ("reinserted", ra, rb)] {
                assert!(
                    ours < 1.03 * theirs,
                    "{} triangles, {what}: SAH {ours:.2} against obvhs {theirs:.2}",
                    tris.len()
                );
            }
        }
    }
}
