//! Where each node of a batch lives in the flat node arrays that the kernels read
//! (`x`, and the per-node scratch `diag`, `rhs`, `sinv`, `z`, `d`).
//!
//! Every kernel indexes node `j` of a curve as `offset + j * stride` (the `Curve` record,
//! `GpuCurve`), so one set of kernels serves two layouts:
//!
//! - [`Layout::contiguous`]: curves one after another in batch order (`stride = 1`), the
//!   layout of the CPU ports and of small batches.
//! - [`Layout::grouped`]: curves sorted by `(J, steps)` into **groups** of up to `W`
//!   curves with equal `J` (the groups then dealt out across workgroups, see there),
//!   interleaved node-major inside the group: node `j` of lane `l`
//!   of a group of `k` curves at `base + j k + l` (`stride = k`). With one invocation per
//!   curve in device order, the `W` lanes of a subgroup then read and write `W`
//!   consecutive elements at every node (coalesced on a GPU; no 4 KiB cache-set aliasing on
//!   lavapipe, whose 8 lanes sit exactly J x 16 bytes apart in the contiguous layout at
//!   J = 256), and curves that take the same number of steps sit side by side, so a
//!   subgroup's lanes finish together. `W` follows the adapter's subgroup size.
//!
//! Device curve `d` is batch curve [`Layout::order`]`[d]`; results go back in batch
//! (`curve_id`) order through it.

/// The node layout of a batch.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Device curve `d` is batch curve `order[d]`.
    pub order: Vec<usize>,
    /// Per device curve: index of node 0 and the distance between its nodes.
    pub offset: Vec<usize>,
    pub stride: Vec<usize>,
    /// Per device curve: its node count.
    pub nodes: Vec<usize>,
    /// Group boundaries in device curves: group `g` is curves `groups[g]..groups[g + 1]`
    /// (a group's nodes are contiguous, so the batch may be split between groups).
    pub groups: Vec<usize>,
}

impl Layout {
    /// Curves in batch order, one after another (`stride = 1`, every curve its own group).
    pub fn contiguous(nodes: &[usize]) -> Layout {
        let mut offset = Vec::with_capacity(nodes.len());
        let mut at = 0;
        for &n in nodes {
            offset.push(at);
            at += n;
        }
        Layout {
            order: (0..nodes.len()).collect(),
            offset,
            stride: vec![1; nodes.len()],
            nodes: nodes.to_vec(),
            groups: (0..=nodes.len()).collect(),
        }
    }

    /// Curves sorted by `(nodes, steps, batch index)` into groups of at most `width` curves
    /// with equal node counts, interleaved node-major inside each group, and of at most
    /// `max_group_nodes` nodes (one curve at least). `width = 1` is the contiguous layout.
    ///
    /// The groups are then dealt out so that every block of `groups_per_block` consecutive
    /// groups (one workgroup of invocations) takes groups from across the sorted list:
    /// a device that splits a dispatch into contiguous ranges of workgroups per thread
    /// (lavapipe) gets the same mix of J on every thread, while each group (one subgroup of
    /// lanes) stays uniform. Full groups come first, so that every group of `width` starts
    /// at a multiple of `width`; the few partial groups (one per J at most) come last.
    pub fn grouped(
        nodes: &[usize],
        steps: &[u64],
        width: usize,
        max_group_nodes: usize,
        groups_per_block: usize,
    ) -> Layout {
        if width <= 1 {
            return Layout::contiguous(nodes);
        }
        let mut sorted: Vec<usize> = (0..nodes.len()).collect();
        sorted.sort_by_key(|&i| (nodes[i], steps.get(i).copied().unwrap_or(0), i));
        // Groups as ranges of `sorted`.
        let mut full = Vec::new();
        let mut partial = Vec::new();
        let mut d = 0;
        while d < sorted.len() {
            let n = nodes[sorted[d]];
            let cap = width.min(max_group_nodes / n.max(1)).max(1);
            let mut end = d + 1;
            while end < sorted.len() && end - d < cap && nodes[sorted[end]] == n {
                end += 1;
            }
            if end - d == width {
                full.push(d..end);
            } else {
                partial.push(d..end);
            }
            d = end;
        }
        // Deal: sorted group g goes to position by (g mod K, g div K), K = blocks.
        let blocks = full.len().div_ceil(groups_per_block.max(1)).max(1);
        let mut dealt: Vec<usize> = (0..full.len()).collect();
        dealt.sort_by_key(|&g| (g % blocks, g / blocks));
        let ranges = dealt.into_iter().map(|g| full[g].clone()).chain(partial);
        let mut order = Vec::with_capacity(nodes.len());
        let mut offset = Vec::with_capacity(nodes.len());
        let mut stride = Vec::with_capacity(nodes.len());
        let mut groups = vec![0];
        let mut base = 0;
        for r in ranges {
            let k = r.len();
            let n = nodes[sorted[r.start]];
            for (lane, &i) in sorted[r].iter().enumerate() {
                order.push(i);
                offset.push(base + lane);
                stride.push(k);
            }
            base += k * n;
            groups.push(order.len());
        }
        let sorted_nodes = order.iter().map(|&i| nodes[i]).collect();
        Layout {
            order,
            offset,
            stride,
            nodes: sorted_nodes,
            groups,
        }
    }

    /// Device curves.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// Flat index of node `j` of device curve `d`.
    #[inline]
    pub fn index(&self, d: usize, j: usize) -> usize {
        self.offset[d] + j * self.stride[d]
    }

    /// First node index of the device curves `from..`, where `from` is a group boundary
    /// (`groups`): lane 0 of a group sits at the group's base, so this is its offset, or
    /// the node count of the batch at the end. O(1): the engine asks it for every group.
    pub fn first_node(&self, from: usize) -> usize {
        match self.offset.get(from) {
            Some(&o) => o,
            None => self.nodes.iter().sum(),
        }
    }

    /// The flat array of `values` (in batch order, curve after curve, `offsets` as in a
    /// `Batch`) laid out here.
    pub fn scatter<V: Copy + Default>(&self, offsets: &[u32], values: &[V]) -> Vec<V> {
        let total: usize = self.nodes.iter().sum();
        let mut out = vec![V::default(); total];
        for (d, &i) in self.order.iter().enumerate() {
            let src = &values[offsets[i] as usize..offsets[i + 1] as usize];
            for (j, v) in src.iter().enumerate() {
                out[self.index(d, j)] = *v;
            }
        }
        out
    }

    /// The inverse of [`Self::scatter`]: `flat` (laid out here) back in batch order into
    /// `values`.
    pub fn gather<V: Copy>(&self, offsets: &[u32], flat: &[V], values: &mut [V]) {
        for (d, &i) in self.order.iter().enumerate() {
            let dst = &mut values[offsets[i] as usize..offsets[i + 1] as usize];
            for (j, v) in dst.iter_mut().enumerate() {
                *v = flat[self.index(d, j)];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grouped_layout_is_a_permutation_of_the_nodes() {
        let nodes = [5, 3, 5, 5, 7, 3, 5, 5, 5, 5, 5, 4];
        let steps = [9, 1, 2, 9, 1, 1, 2, 3, 4, 5, 6, 1];
        for width in [1, 2, 4, 8, 64] {
            let l = Layout::grouped(&nodes, &steps, width, usize::MAX, 2);
            let total: usize = nodes.iter().sum();
            let mut seen = vec![false; total];
            for d in 0..l.len() {
                assert_eq!(l.nodes[d], nodes[l.order[d]]);
                for j in 0..l.nodes[d] {
                    let k = l.index(d, j);
                    assert!(!seen[k], "width {width}: node {k} twice");
                    seen[k] = true;
                }
            }
            assert!(seen.iter().all(|s| *s), "width {width}");
            // Groups: equal J, at most `width` curves, nodes contiguous and node-major.
            for g in l.groups.windows(2) {
                let (a, b) = (g[0], g[1]);
                assert!(b - a <= width && b > a);
                let base = l.first_node(a);
                for d in a..b {
                    assert_eq!(l.nodes[d], l.nodes[a]);
                    assert_eq!((l.offset[d], l.stride[d]), (base + d - a, b - a));
                }
            }
            // Inside a group sorted by (J, steps); full groups W-aligned and before the
            // partial ones (width 1 is the contiguous layout, in batch order).
            let mut seen_partial = false;
            for g in l.groups.windows(2) {
                let key = |d: usize| (nodes[l.order[d]], steps[l.order[d]]);
                assert!((g[0] + 1..g[1]).all(|d| key(d - 1) <= key(d)));
                if g[1] - g[0] == width {
                    assert!(!seen_partial && g[0] % width == 0, "width {width}: {g:?}");
                } else {
                    seen_partial = true;
                }
            }
            // scatter then gather is the identity.
            let mut offsets = vec![0u32];
            for n in nodes {
                offsets.push(offsets.last().unwrap() + n as u32);
            }
            let values: Vec<u32> = (0..total as u32).collect();
            let flat = l.scatter(&offsets, &values);
            let mut back = vec![0; total];
            l.gather(&offsets, &flat, &mut back);
            assert_eq!(back, values);
        }
        assert_eq!(
            Layout::grouped(&nodes, &steps, 1, usize::MAX, 8),
            Layout::contiguous(&nodes)
        );
        // A node limit shrinks the groups, never below one curve.
        let l = Layout::grouped(&nodes, &steps, 8, 11, 8);
        assert!(
            l.groups
                .windows(2)
                .all(|g| (g[1] - g[0]) * l.nodes[g[0]] <= 11 || g[1] - g[0] == 1)
        );
    }
}
