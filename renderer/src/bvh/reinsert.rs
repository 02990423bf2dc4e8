//! The reinsertion pass of the BVH build (Meister and Bittner, "Parallel Reinsertion for
//! Bounding Volume Hierarchy Optimization"), with its search on all cores.
//!
//! Each batch takes the nodes with the largest boxes, finds for each one the place in the tree
//! where moving it saves the most surface area, then makes the moves, largest saving first,
//! skipping those that touch a node an earlier move of the batch changed. obvhs runs the
//! search on one core (or, with its `parallel` feature, sorts the moves in an order that
//! depends on the thread count). Here the search, which reads the tree and changes nothing,
//! runs on all cores, and everything else is obvhs's serial pass, so the tree is the one
//! obvhs's `ReinsertionOptimizer` makes, node for node, whatever the thread count.

use obvhs::bvh2::{
    Bvh2,
    node::Bvh2Node,
    reinsertion::{Reinsertion, find_reinsertion, reinsert_node},
};
use rayon::prelude::*;
use rdst::{RadixKey, RadixSort};

/// Reinserts nodes of `bvh` in obvhs's batches: `batch_ratio` times the node count, then
/// 1/3, 1/5, ... 1/31 of that; equal to
/// `ReinsertionOptimizer::default().run(bvh, batch_ratio, None)`.
pub(super) fn reinsert(bvh: &mut Bvh2, batch_ratio: f32) {
    if bvh.nodes.is_empty() || bvh.nodes[0].is_leaf() || batch_ratio <= 0.0 {
        return;
    }
    // PLOC fills the parents map as it builds (see `ploc::build`); other trees get obvhs's.
    bvh.init_parents_if_uninit();
    bvh.children_are_ordered_after_parents = false;
    let mut touched = vec![false; bvh.nodes.len()];
    let mut candidates = Vec::new();
    for n in (1..32).step_by(2) {
        let ratio = 1.0 / n as f32;
        let batch = (((bvh.nodes.len() as f32 * batch_ratio) * ratio) as usize).max(1);
        let node_count = bvh.nodes.len().min(batch + 1);

        // The candidates: of the first 2 node_count nodes (obvhs's shortcut for the largest
        // boxes), the node_count - 1 largest.
        candidates.clear();
        candidates.extend(
            bvh.nodes
                .iter()
                .take(node_count * 2)
                .enumerate()
                .skip(1)
                .map(|(i, node)| Candidate {
                    area: node.aabb().half_area(),
                    node: i as u32,
                }),
        );
        candidates.radix_sort_unstable();
        let tree = &*bvh;
        let mut moves: Vec<Reinsertion> = candidates[..node_count - 1]
            .par_iter()
            .map(|c| find_reinsertion(tree, c.node as usize))
            .collect();
        moves.retain(|m| m.area_diff > 0.0);
        moves.sort_unstable_by(|a, b| b.area_diff.partial_cmp(&a.area_diff).unwrap());

        touched.fill(false);
        for m in &moves {
            let (from, to) = (m.from as usize, m.to as usize);
            let changed = [
                to,
                from,
                Bvh2Node::get_sibling_id(from),
                bvh.parents[to] as usize,
                bvh.parents[from] as usize,
            ];
            if changed.iter().any(|&i| touched[i]) {
                continue;
            }
            for i in changed {
                touched[i] = true;
            }
            reinsert_node(bvh, from, to);
        }
    }
}

/// A node that may be moved, ordered largest box first.
#[derive(Clone, Copy)]
struct Candidate {
    node: u32,
    area: f32,
}

impl RadixKey for Candidate {
    const LEVELS: usize = 4;

    fn get_level(&self, level: usize) -> u8 {
        (-self.area).get_level(level)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::fixtures::{in_pool, room, soup};
    use obvhs::{BvhBuildParams, bvh2::reinsertion::ReinsertionOptimizer, triangle::Triangle};

    fn assert_same(tris: &[Triangle], ratio: f32) {
        let tree = crate::bvh::ploc::build(tris.len(), |i| tris[i].aabb());
        // obvhs computes its own parents map; ours uses the one PLOC filled.
        let mut reference = tree.clone();
        reference.parents.clear();
        ReinsertionOptimizer::default().run(&mut reference, ratio, None);
        for threads in [1, 2, 3] {
            let mut ours = tree.clone();
            in_pool(threads, || reinsert(&mut ours, ratio));
            assert!(
                bytemuck::cast_slice::<_, u8>(&ours.nodes)
                    == bytemuck::cast_slice::<_, u8>(&reference.nodes),
                "{} triangles, ratio {ratio}, {threads} threads",
                tris.len()
            );
            assert_eq!(ours.parents, reference.parents);
        }
        // The pass did move nodes (and the comparison above was not of two untouched trees).
        assert!(
            bytemuck::cast_slice::<_, u8>(&tree.nodes)
                != bytemuck::cast_slice::<_, u8>(&reference.nodes)
        );
    }

    #[test]
    fn the_pass_equals_obvhs_node_for_node() {
        let ratio = BvhBuildParams::fast_build().reinsertion_batch_ratio;
        assert_same(&soup(5_000, 3), ratio);
        assert_same(&room(40_000), ratio);
        assert_same(&soup(2_000, 5), 0.3);
    }
}
