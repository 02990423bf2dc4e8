//! The binary-to-8-wide collapse of the BVH build, on all cores.
//!
//! obvhs builds a binary tree (PLOC), then turns it into compressed 8-wide nodes (CWBVH,
//! Ylitie, Karras and Laine 2017) in one serial pass, which was half of the 1M room's build.
//! [`collapse`] makes the same tree, node for node and byte for byte (a test compares it with
//! obvhs's `bvh2_to_cwbvh`), in two passes that run on all cores and give the same result
//! whatever the thread count:
//!
//! 1. **Cost table**, bottom-up: for every binary node `n` and every `i` in 0..7, the cheapest
//!    way (by SAH) to represent `n`'s subtree as at most `i + 1` 8-wide children: one leaf, one
//!    internal node, or split between `n`'s two children. Each node's entries depend only on
//!    its children's costs, so the two halves of a subtree are filled in parallel.
//! 2. **Emission**, top-down: each 8-wide node takes the children its entry chose, ordered by
//!    ray octant, with their boxes quantised to 8 bits. Subtrees near the root are emitted in
//!    parallel into their own vectors and spliced in depth-first order, as the serial pass
//!    lays them out.

use std::sync::atomic::{AtomicU64, Ordering};

use glam::{UVec3, Vec3A, Vec4};
use obvhs::{
    bvh2::{Bvh2, node::Bvh2Node},
    cwbvh::{CwBvh, node::CwBvhNode},
};
use rayon::prelude::*;

/// +inf in lane i of `ONE_LANE[i]`, -inf in the others.
const ONE_LANE: [Vec4; 4] = {
    const I: f32 = f32::INFINITY;
    [
        Vec4::new(I, -I, -I, -I),
        Vec4::new(-I, I, -I, -I),
        Vec4::new(-I, -I, I, -I),
        Vec4::new(-I, -I, -I, I),
    ]
};
/// SAH cost of intersecting one primitive, relative to one node (1.0).
const PRIM_COST: f32 = 0.3;
/// Child boxes are quantised to 8 bits per plane: 255 steps of a power of two.
const STEPS: f32 = 255.0;
/// Binary depth down to which the cost table's two halves run in parallel (4096 tasks).
const PARALLEL_COST_DEPTH: u32 = 12;
/// 8-wide depth down to which subtrees are emitted in parallel (up to 512 parts).
const PARALLEL_EMIT_DEPTH: u32 = 3;

/// What a cost-table entry chose for a subtree.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Kind {
    /// One 8-wide leaf holding all of the subtree's primitives.
    Leaf = 0,
    /// One 8-wide internal node.
    Internal = 1,
    /// Split between the binary node's two children, `left` entries for one and `right` for
    /// the other.
    Distribute = 2,
}

/// What one cost-table entry chose: the table keeps only this, one byte per entry, 7 entries
/// (a `u64`) per binary node. The costs themselves travel up the recursion that fills it.
#[derive(Clone, Copy, Debug)]
struct Choice {
    kind: Kind,
    /// Entry (0..7) of the binary left child to use (for `Internal` at i = 0 and
    /// `Distribute`).
    left: u8,
    /// Entry of the binary right child to use.
    right: u8,
}

impl Choice {
    /// Bits 0-1 the kind, 2-4 `left`, 5-7 `right`.
    fn pack(self) -> u8 {
        self.kind as u8 | self.left << 2 | self.right << 5
    }

    fn unpack(bits: u8) -> Self {
        let kind = match bits & 3 {
            0 => Kind::Leaf,
            1 => Kind::Internal,
            _ => Kind::Distribute,
        };
        Choice {
            kind,
            left: bits >> 2 & 7,
            right: bits >> 5,
        }
    }
}

/// The binary nodes chosen as one 8-wide node's children, or the internal ones among them.
#[derive(Default)]
struct Children {
    len: usize,
    nodes: [u32; 8],
}

impl Children {
    fn push(&mut self, n: u32) {
        self.nodes[self.len] = n;
        self.len += 1;
    }

    fn as_slice(&self) -> &[u32] {
        &self.nodes[..self.len]
    }
}

/// Collapses `bvh2` (leaves of one primitive each, as PLOC builds them) into a CWBVH with at
/// most `max_leaf` (1..=3) primitives per leaf; equal to obvhs's
/// `bvh2_to_cwbvh(bvh2, max_leaf, true, false)`.
///
/// # Panics
/// If a leaf of `bvh2` holds more than one primitive.
pub(super) fn collapse(bvh2: &Bvh2, max_leaf: u32) -> CwBvh {
    if bvh2.nodes.is_empty() {
        return CwBvh::default();
    }
    let c = Collapser {
        nodes: &bvh2.nodes,
        prim_index: &bvh2.primitive_indices,
        // Zeroed pages come from the OS untouched; the threads that fill them fault them in.
        table: bytemuck::zeroed_vec(bvh2.nodes.len() / 2 + 1),
        max_leaf: max_leaf.clamp(1, 3),
    };
    c.fill_costs(0, 0);
    let (nodes, prims) = c.part(0, 0).assemble();
    CwBvh {
        nodes,
        primitive_indices: prims,
        total_aabb: *bvh2.nodes[0].aabb(),
        exact_node_aabbs: None,
        uses_spatial_splits: bvh2.uses_spatial_splits,
    }
}

struct Collapser<'a> {
    nodes: &'a [Bvh2Node],
    prim_index: &'a [u32],
    /// Byte `i` of `table[f / 2]`: the packed [`Choice`] for the internal binary node whose
    /// children are at `f` and `f + 1`, and at most `i + 1` children. Each pair of children
    /// has one parent, so `f / 2` numbers the internal nodes with no gaps and no repeats, and
    /// leaves take no room. (8 bytes per node: with the costs beside the choices, 56 bytes,
    /// the cost pass over the 1M room took 40 % longer.)
    table: Vec<AtomicU64>,
    max_leaf: u32,
}

/// A collapsed subtree: `nodes[0]` is its root, then its descendants; child and primitive
/// indices count from the start of these two vectors.
struct Emitted {
    nodes: Vec<CwBvhNode>,
    prims: Vec<u32>,
}

/// A collapsed subtree, in pieces collapsed in parallel, put together once at the end (see
/// [`Part::assemble`]).
enum Part {
    Emitted(Emitted),
    /// A root (its children from index 1, its primitives from 0) and the parts of its
    /// internal children, in slot order.
    Split {
        root: CwBvhNode,
        prims: Vec<u32>,
        children: Vec<Part>,
    },
}

impl Collapser<'_> {
    /// Entry `i` of binary node `n`. Leaves are not stored: all their entries are "one leaf".
    fn choice(&self, n: usize, i: usize) -> Choice {
        let node = &self.nodes[n];
        if node.is_leaf() {
            return Choice {
                kind: Kind::Leaf,
                left: 0,
                right: 0,
            };
        }
        // Relaxed is enough: every entry is written before the rayon join that publishes it
        // to the reader.
        let entries = self.table[node.first_index as usize / 2].load(Ordering::Relaxed);
        Choice::unpack((entries >> (8 * i)) as u8)
    }

    /// Asks the CPU to start loading the two children of `n`, if any, and with `entries`
    /// their cost-table entries. (The trees are too big for the caches and are walked in an
    /// order unrelated to their layout: the collapse spends much of its time waiting on
    /// these loads. Started early, the cost pass over the 1M room took 30 % less time.)
    #[inline(always)]
    fn prefetch_children(&self, n: usize, entries: bool) {
        let node = &self.nodes[n];
        if node.is_leaf() {
            return;
        }
        let f = node.first_index as usize;
        prefetch(&self.nodes[f..f + 2]);
        if entries {
            prefetch(std::slice::from_ref(&self.table[f / 2]));
        }
    }

    /// Fills the cost-table entries of `n`'s subtree; returns the costs of `n`'s 7 entries and
    /// the subtree's primitive count.
    fn fill_costs(&self, n: usize, depth: u32) -> ([f32; 7], u32) {
        let node = &self.nodes[n];
        if node.is_leaf() {
            assert_eq!(
                node.prim_count, 1,
                "the collapse needs one primitive per binary leaf"
            );
            return ([node.aabb().half_area() * PRIM_COST; 7], 1);
        }
        let area = node.aabb().half_area();
        let (a, b) = (node.first_index as usize, node.first_index as usize + 1);
        for child in [a, b] {
            self.prefetch_children(child, false);
        }
        let ((ca, pa), (cb, pb)) = if depth < PARALLEL_COST_DEPTH {
            rayon::join(
                || self.fill_costs(a, depth + 1),
                || self.fill_costs(b, depth + 1),
            )
        } else {
            (self.fill_costs(a, depth + 1), self.fill_costs(b, depth + 1))
        };
        let prims = pa + pb;

        // A leaf's entries are all the same, and an internal node's never increase with i
        // (nor, rounded the same way, does a sum with them), so with a leaf as the left child
        // the first k of each minimum below is k = 0: the loops shrink to it. (Half of the
        // rooms' binary nodes have a leaf on the left.)
        let left_leaf = pa == 1;

        // i = 0: one child, a leaf or an internal node whose children split 7 ways at most.
        // (Costs are finite: PLOC refuses boxes with a NaN.)
        let mut best = f32::INFINITY;
        let (mut left, mut right) = (0, 6);
        for k in 0..if left_leaf { 1 } else { 7 } {
            let c = ca[k] + cb[6 - k];
            if c < best {
                (best, left, right) = (c, k as u8, 6 - k as u8);
            }
        }
        let as_internal = best + area;
        let as_leaf = if prims <= self.max_leaf {
            prims as f32 * area * PRIM_COST
        } else {
            f32::INFINITY
        };
        let mut chosen = [Choice {
            kind: Kind::Internal,
            left,
            right,
        }; 7];
        let mut cost = [as_internal; 7];
        if as_leaf < as_internal {
            cost[0] = as_leaf;
            chosen[0].kind = Kind::Leaf;
        }
        // i > 0: up to i + 1 children, shared between a and b, or as many as for i - 1.
        for i in 1..7 {
            chosen[i] = chosen[i - 1];
            cost[i] = cost[i - 1];
            for k in 0..if left_leaf { 1 } else { i } {
                let c = ca[k] + cb[i - 1 - k];
                if c < cost[i] {
                    cost[i] = c;
                    chosen[i] = Choice {
                        kind: Kind::Distribute,
                        left: k as u8,
                        right: (i - 1 - k) as u8,
                    };
                }
            }
        }
        let packed = chosen
            .iter()
            .enumerate()
            .fold(0u64, |bits, (i, c)| bits | u64::from(c.pack()) << (8 * i));
        self.table[node.first_index as usize / 2].store(packed, Ordering::Relaxed);
        (cost, prims)
    }

    /// The binary nodes that become the 8-wide children of `n` under entry `i`, appended to
    /// `out` left to right.
    fn gather(&self, n: usize, i: usize, out: &mut Children) {
        let node = &self.nodes[n];
        if node.is_leaf() {
            out.push(n as u32);
            return;
        }
        let c = self.choice(n, i);
        let a = node.first_index as usize;
        self.prefetch_children(a, true);
        self.prefetch_children(a + 1, true);
        for (child, entry) in [(a, c.left), (a + 1, c.right)] {
            if self.choice(child, entry as usize).kind == Kind::Distribute {
                self.gather(child, entry as usize, out);
            } else {
                out.push(child as u32);
            }
        }
    }

    /// Appends the primitives of `n`'s subtree, depth first; returns how many.
    fn push_prims(&self, n: usize, prims: &mut Vec<u32>) -> u32 {
        let node = &self.nodes[n];
        if node.is_leaf() {
            prims.push(self.prim_index[node.first_index as usize]);
            return 1;
        }
        self.push_prims(node.first_index as usize, prims)
            + self.push_prims(node.first_index as usize + 1, prims)
    }

    /// The 8-wide node of binary node `n`, its internal children at `child_base` onwards.
    /// Appends its leaves' primitives to `prims`; returns the node and its internal children
    /// (binary node indices) in slot order.
    fn node(&self, n: usize, child_base: u32, prims: &mut Vec<u32>) -> (CwBvhNode, Children) {
        let aabb = self.nodes[n].aabb();
        let mut children = Children::default();
        self.gather(n, 0, &mut children);
        let slots = self.by_octant(n, children.as_slice());

        // Each axis gets a power-of-two step that makes 255 steps cover the box.
        let step = ((aabb.max - aabb.min).max(Vec3A::splat(1e-20)) * (1.0 / STEPS))
            .log2()
            .ceil()
            .exp2();
        let inv_step = 1.0 / step;
        let exponent = UVec3::new(
            step.x.to_bits() >> 23,
            step.y.to_bits() >> 23,
            step.z.to_bits() >> 23,
        );
        let mut out = CwBvhNode {
            p: aabb.min.into(),
            e: [exponent.x as u8, exponent.y as u8, exponent.z as u8],
            child_base_idx: child_base,
            primitive_base_idx: prims.len() as u32,
            ..CwBvhNode::default()
        };
        let mut internal = Children::default();
        let mut leaf_prims = 0u32;
        for (slot, child) in slots.iter().enumerate() {
            let Some(child) = *child else { continue };
            let b = self.nodes[child as usize].aabb();
            let lo = ((b.min - aabb.min) * inv_step)
                .floor()
                .clamp(Vec3A::ZERO, Vec3A::splat(STEPS));
            let hi = ((b.max - aabb.min) * inv_step)
                .ceil()
                .clamp(Vec3A::ZERO, Vec3A::splat(STEPS));
            out.child_min_x[slot] = lo.x as u8;
            out.child_min_y[slot] = lo.y as u8;
            out.child_min_z[slot] = lo.z as u8;
            out.child_max_x[slot] = hi.x as u8;
            out.child_max_y[slot] = hi.y as u8;
            out.child_max_z[slot] = hi.z as u8;
            match self.choice(child as usize, 0).kind {
                Kind::Leaf => {
                    let count = self.push_prims(child as usize, prims);
                    // Low 5 bits: first primitive, from primitive_base_idx; high 3: the count
                    // in unary.
                    let unary = [0, 0b0010_0000, 0b0110_0000, 0b1110_0000][count as usize];
                    out.child_meta[slot] = leaf_prims as u8 | unary;
                    leaf_prims += count;
                }
                Kind::Internal => {
                    out.imask |= 1 << slot;
                    out.child_meta[slot] = (24 + slot as u8) | 0b0010_0000;
                    internal.push(child);
                }
                Kind::Distribute => unreachable!("entry 0 is a leaf or an internal node"),
            }
        }
        (out, internal)
    }

    /// Places `children` (binary nodes under `n`) in the 8 slots so that a slot's index, XORed
    /// with a ray's octant, visits them roughly near to far: greedily, the child and slot whose
    /// direction best matches the child's offset from `n`'s centre first.
    fn by_octant(&self, n: usize, children: &[u32]) -> [Option<u32>; 8] {
        let centre = self.nodes[n].aabb().center();
        // Slot s's direction has -1 in x, y, z where s has bit 4, 2, 1; slots 0-3, then 4-7.
        let sign_y = Vec4::new(1.0, 1.0, -1.0, -1.0);
        let sign_z = Vec4::new(1.0, -1.0, 1.0, -1.0);
        // rows[c]: how far child c lies in each slot's direction, lower first: the dot
        // product as glam's `Vec3A::dot` computes it, (x + y) + z. Absent and taken children
        // score +inf.
        let mut rows = [[Vec4::INFINITY; 2]; 8];
        for (row, &child) in rows.iter_mut().zip(children) {
            let o = self.nodes[child as usize].aabb().center() - centre;
            let yz = sign_y * o.y;
            let z = sign_z * o.z;
            *row = [(Vec4::splat(o.x) + yz) + z, (Vec4::splat(-o.x) + yz) + z];
        }
        // Taken slots: +inf in their lane, -inf in the others (applied with `max`).
        let mut taken = [Vec4::NEG_INFINITY; 2];
        let mut slots = [None; 8];
        for _ in 0..children.len() {
            // The lowest score, the first (child, then slot) on ties. The rows are only
            // read here and replaced whole: single scores written and read back four at a
            // time stalled each read on the write before it (the collapse took 77.5 ms
            // against 70.2 ms now).
            let masked = |c: usize| [rows[c][0].max(taken[0]), rows[c][1].max(taken[1])];
            let mut per_slot = [Vec4::INFINITY; 2];
            for c in 0..children.len() {
                let row = masked(c);
                per_slot = [per_slot[0].min(row[0]), per_slot[1].min(row[1])];
            }
            let lowest = per_slot[0].min(per_slot[1]).min_element();
            if !(lowest < f32::MAX) {
                break;
            }
            let at = Vec4::splat(lowest);
            let (c, s) = (0..children.len())
                .find_map(|c| {
                    let row = masked(c);
                    let hits = row[0].cmpeq(at).bitmask() | row[1].cmpeq(at).bitmask() << 4;
                    (hits != 0).then(|| (c, hits.trailing_zeros() as usize))
                })
                .expect("the lowest score is in a row");
            slots[s] = Some(children[c]);
            rows[c] = [Vec4::INFINITY; 2];
            taken[s / 4] = taken[s / 4].max(ONE_LANE[s % 4]);
        }
        slots
    }

    /// Emits `n`'s subtree depth first into `part`, its 8-wide node at `part.nodes[at]`.
    fn emit(&self, at: usize, n: usize, part: &mut Emitted) {
        let base = part.nodes.len();
        let (node, internal) = self.node(n, base as u32, &mut part.prims);
        part.nodes.resize(base + internal.len, CwBvhNode::default());
        part.nodes[at] = node;
        for &child in internal.as_slice() {
            self.prefetch_children(child as usize, true);
        }
        for (j, &child) in internal.as_slice().iter().enumerate() {
            self.emit(base + j, child as usize, part);
        }
    }

    /// Collapses `n`'s subtree (8-wide depth `depth`), splitting it between threads near the
    /// root.
    fn part(&self, n: usize, depth: u32) -> Part {
        if depth >= PARALLEL_EMIT_DEPTH {
            let mut part = Emitted {
                nodes: vec![CwBvhNode::default()],
                prims: Vec::new(),
            };
            self.emit(0, n, &mut part);
            return Part::Emitted(part);
        }
        let mut prims = Vec::new();
        let (root, internal) = self.node(n, 1, &mut prims);
        let children = internal
            .as_slice()
            .par_iter()
            .map(|&child| self.part(child as usize, depth + 1))
            .collect();
        Part::Split {
            root,
            prims,
            children,
        }
    }
}

impl Part {
    /// 8-wide nodes and primitives in the part.
    fn counts(&self) -> (usize, usize) {
        match self {
            Part::Emitted(e) => (e.nodes.len(), e.prims.len()),
            Part::Split {
                prims, children, ..
            } => children.iter().fold((1, prims.len()), |(n, p), c| {
                let (cn, cp) = c.counts();
                (n + cn, p + cp)
            }),
        }
    }

    /// The part's nodes and primitives in the serial layout, copied once and in parallel:
    /// a node, its internal children, then each child's descendants in slot order;
    /// primitives, a node's leaves, then each child's subtree. (Splicing the parts level by
    /// level copied the 1M room's nodes three times, the last copy on one thread.)
    fn assemble(self) -> (Vec<CwBvhNode>, Vec<u32>) {
        let (n, p) = self.counts();
        let mut nodes: Vec<CwBvhNode> = bytemuck::zeroed_vec(n);
        let mut prims: Vec<u32> = bytemuck::zeroed_vec(p);
        let (root, below) = nodes.split_first_mut().expect("a part has a root");
        self.place(root, below, 1, &mut prims, 0);
        (nodes, prims)
    }

    /// Writes the part's root to `root` and its descendants to `below`, which starts at node
    /// `first` of the whole tree; its primitives to `prims`, which starts at primitive
    /// `first_prim`.
    fn place(
        self,
        root: &mut CwBvhNode,
        below: &mut [CwBvhNode],
        first: usize,
        prims: &mut [u32],
        first_prim: usize,
    ) {
        // Local child index c >= 1 is node first + c - 1; local primitive q is first_prim + q.
        let shift = |mut node: CwBvhNode| {
            node.child_base_idx += first as u32 - 1;
            node.primitive_base_idx += first_prim as u32;
            node
        };
        match self {
            Part::Emitted(e) => {
                *root = shift(e.nodes[0]);
                below
                    .par_chunks_mut(1 << 12)
                    .zip(e.nodes[1..].par_chunks(1 << 12))
                    .for_each(|(to, from)| {
                        for (t, &f) in to.iter_mut().zip(from) {
                            *t = shift(f);
                        }
                    });
                prims.copy_from_slice(&e.prims);
            }
            Part::Split {
                root: node,
                prims: own,
                children,
            } => {
                *root = shift(node);
                let (own_to, mut prims_rest) = prims.split_at_mut(own.len());
                own_to.copy_from_slice(&own);
                let (roots, mut rest) = below.split_at_mut(children.len());
                let (mut next, mut next_prim) = (first + children.len(), first_prim + own.len());
                let mut places = Vec::with_capacity(children.len());
                for (child, root) in children.into_iter().zip(roots) {
                    let (n, p) = child.counts();
                    let (b, r) = std::mem::take(&mut rest).split_at_mut(n - 1);
                    let (q, pr) = std::mem::take(&mut prims_rest).split_at_mut(p);
                    places.push((child, root, b, next, q, next_prim));
                    (rest, prims_rest) = (r, pr);
                    (next, next_prim) = (next + n - 1, next_prim + p);
                }
                places
                    .into_par_iter()
                    .for_each(|(child, root, b, at, q, at_prim)| {
                        child.place(root, b, at, q, at_prim)
                    });
            }
        }
    }
}

/// Asks the CPU to start loading the cache lines of `data` (on x86-64; elsewhere nothing).
#[inline(always)]
fn prefetch<T>(data: &[T]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        let (bytes, len) = (data.as_ptr().cast::<u8>(), std::mem::size_of_val(data));
        for offset in (0..len).step_by(64).chain([len.saturating_sub(1)]) {
            // SAFETY: the offsets stay inside `data`, and a prefetch never faults.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(bytes.add(offset).cast()) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = data;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::fixtures::{in_pool, room, soup};
    use obvhs::{
        bvh2::reinsertion::ReinsertionOptimizer, cwbvh::bvh2_to_cwbvh::bvh2_to_cwbvh,
        ploc::PlocBuilder, triangle::Triangle,
    };

    fn bvh2_of(tris: &[Triangle]) -> Bvh2 {
        let p = obvhs::BvhBuildParams::fast_build();
        let mut bvh2 = PlocBuilder::with_capacity(tris.len()).build(
            p.ploc_search_distance,
            tris,
            (0..tris.len() as u32).collect(),
            p.sort_precision,
            p.search_depth_threshold,
        );
        ReinsertionOptimizer::default().run(&mut bvh2, p.reinsertion_batch_ratio, None);
        bvh2
    }

    fn assert_same(tris: &[Triangle], threads: usize) {
        assert_same_leaves(tris, threads, 3);
    }

    fn assert_same_leaves(tris: &[Triangle], threads: usize, max_leaf: u32) {
        let bvh2 = bvh2_of(tris);
        let reference = bvh2_to_cwbvh(&bvh2, max_leaf, true, false);
        let ours = in_pool(threads, || collapse(&bvh2, max_leaf));
        assert_eq!(
            ours.nodes.len(),
            reference.nodes.len(),
            "{} triangles, {max_leaf} per leaf",
            tris.len()
        );
        for (i, (a, b)) in ours.nodes.iter().zip(&reference.nodes).enumerate() {
            assert!(
                a == b,
                "node {i} of {} triangles, {max_leaf} per leaf: {a:?} != {b:?}",
                tris.len()
            );
        }
        assert_eq!(ours.primitive_indices, reference.primitive_indices);
        assert_eq!(ours.total_aabb, reference.total_aabb);
    }

    #[test]
    fn the_collapse_equals_obvhs_node_for_node() {
        for n in [1, 2, 3, 4, 9, 100] {
            assert_same(&soup(n, 7), 2);
        }
        assert_same(&soup(30_000, 7), 1);
        assert_same(&soup(30_000, 7), 2);
        assert_same(&room(40_000), 2);
        // Fewer primitives per leaf: more internal nodes, other choices.
        for max_leaf in [1, 2] {
            assert_same_leaves(&soup(5_000, 7), 2, max_leaf);
            assert_same_leaves(&room(20_000), 2, max_leaf);
        }
    }

    #[test]
    fn an_empty_tree_collapses_to_an_empty_one() {
        let empty = collapse(&Bvh2::default(), 3);
        assert!(empty.nodes.is_empty() && empty.primitive_indices.is_empty());
    }
}
