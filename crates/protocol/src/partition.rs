//! Splitting by the intersection graph (thesis 4-3-1): the adjacency `A_a` assembled
//! from the members' upper-triangle rows (Alg. 5, (4-17)), the `split` flag, and the
//! bipartition that minimises the cut intersection sizes.
//!
//! **Avoidance actions.** The regions stand in for the members' intended paths (3-1):
//! a team should split where its members would go round an obstacle in different ways.
//! An empty intersection between two members that take the same action (both direct,
//! say, on either side of a column that neither has to avoid) is geometry, not a
//! different way: it sets the flag only where the team's common region counts as empty
//! by the same measure, the split's other purpose (4-3: the formation needs a non-empty
//! `P^k`). When the members' actions fall into exactly two classes, the split follows
//! them, so that each new team shares its action (as in the thesis's runs, 5-1-1);
//! otherwise the graph decides as below.
//!
//! **Bipartition.** If the graph of non-empty intersections is disconnected, a cut of
//! size zero exists: its components are dealt into two groups, largest first (ties by
//! lowest id), each into the currently smaller group (ties to the first), which keeps
//! the groups balanced. Otherwise the spectral bipartition \[53\] of the thesis: the
//! Fiedler vector of the weighted Laplacian `L = D - A` (entries scaled by the largest,
//! so that the result does not depend on units), split by sign. Determinism rules: the
//! eigenvalues are sorted with a total order, the Fiedler vector's sign is fixed so that
//! the lowest-id member's entry is positive (or the first non-zero entry when it is
//! zero), and entries within `1e-12` of zero join the lowest id's group. If the sign
//! split leaves a side empty, the members are split at the median of the Fiedler
//! vector (ties by id). Same matrix, same groups, bit for bit.

use nalgebra::{DMatrix, SymmetricEigen};

use regions::goal::AvoidanceAction;

use crate::api::AgentId;

/// The symmetric intersection-size matrix of a team, members sorted by id, with each
/// member's avoidance action.
#[derive(Debug, Clone)]
pub struct IntersectionGraph {
    pub members: Vec<AgentId>,
    /// `A_a = A_{i,a} + A_{i,a}^T` (4-17), zero diagonal.
    pub sizes: DMatrix<f64>,
    /// The action each member's region was grown with, in `members`' order; `None`
    /// where not known, which counts as different from every action.
    pub actions: Vec<Option<AvoidanceAction>>,
}

impl IntersectionGraph {
    /// `split` of Alg. 5 for pairs whose avoidance actions differ (module doc): whether
    /// such a pair's intersection is empty (size at most `threshold`).
    pub fn split_flag(&self, threshold: f64) -> bool {
        self.empty_pair(threshold, true)
    }

    /// `split` of Alg. 5 as printed: whether any pair's intersection is empty.
    pub fn any_empty(&self, threshold: f64) -> bool {
        self.empty_pair(threshold, false)
    }

    fn empty_pair(&self, threshold: f64, differing_actions: bool) -> bool {
        let n = self.members.len();
        (0..n).any(|i| {
            (i + 1..n).any(|j| {
                self.sizes[(i, j)] <= threshold && !(differing_actions && self.same_action(i, j))
            })
        })
    }

    fn same_action(&self, i: usize, j: usize) -> bool {
        match (self.actions.get(i), self.actions.get(j)) {
            (Some(Some(a)), Some(Some(b))) => a == b,
            _ => false,
        }
    }

    /// The members grouped by action, if every action is known and there are exactly
    /// two of them.
    fn action_classes(&self) -> Option<[Vec<usize>; 2]> {
        let n = self.members.len();
        if self.actions.len() != n {
            return None;
        }
        let first = self.actions.first().copied().flatten()?;
        let mut other = None;
        let mut groups: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
        for (i, a) in self.actions.iter().enumerate() {
            let a = (*a)?;
            if a == first {
                groups[0].push(i);
            } else if other.is_none_or(|o| o == a) {
                other = Some(a);
                groups[1].push(i);
            } else {
                return None;
            }
        }
        (!groups[1].is_empty()).then_some(groups)
    }

    /// The two groups (each sorted), the one holding the lowest id first.
    pub fn bipartition(&self, threshold: f64) -> [Vec<AgentId>; 2] {
        let n = self.members.len();
        if n < 2 {
            return [self.members.clone(), Vec::new()];
        }
        if let Some(groups) = self.action_classes() {
            return self.ids(groups);
        }
        let edge = |i: usize, j: usize| self.sizes[(i, j)] > threshold;
        // Components of the non-empty intersections.
        let mut comp = vec![usize::MAX; n];
        let mut components: Vec<Vec<usize>> = Vec::new();
        for s in 0..n {
            if comp[s] != usize::MAX {
                continue;
            }
            let c = components.len();
            let mut stack = vec![s];
            comp[s] = c;
            let mut members = Vec::new();
            while let Some(u) = stack.pop() {
                members.push(u);
                for (v, cv) in comp.iter_mut().enumerate() {
                    if v != u && *cv == usize::MAX && edge(u, v) {
                        *cv = c;
                        stack.push(v);
                    }
                }
            }
            members.sort_unstable();
            components.push(members);
        }
        let groups: [Vec<usize>; 2] = if components.len() > 1 {
            deal_components(components)
        } else {
            self.spectral()
        };
        self.ids(groups)
    }

    /// Indices to sorted ids, the group holding the lowest id first.
    fn ids(&self, groups: [Vec<usize>; 2]) -> [Vec<AgentId>; 2] {
        let mut out = groups.map(|g| {
            let mut ids: Vec<AgentId> = g.iter().map(|&i| self.members[i]).collect();
            ids.sort_unstable();
            ids
        });
        if out[1].first() < out[0].first() && !out[1].is_empty() {
            out.swap(0, 1);
        }
        out
    }

    /// Sign split of the Fiedler vector (module doc). Requires `n >= 2`.
    fn spectral(&self) -> [Vec<usize>; 2] {
        let n = self.members.len();
        let max = self
            .sizes
            .iter()
            .copied()
            .fold(0.0_f64, |m, v| if v.is_finite() { m.max(v) } else { m });
        let scale = if max > 0.0 { 1.0 / max } else { 1.0 };
        let mut lap = DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    let w = self.sizes[(i, j)] * scale;
                    lap[(i, j)] = -w;
                    lap[(i, i)] += w;
                }
            }
        }
        let eig = SymmetricEigen::new(lap);
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| {
            eig.eigenvalues[a]
                .total_cmp(&eig.eigenvalues[b])
                .then(a.cmp(&b))
        });
        let k = order[1];
        let mut f: Vec<f64> = (0..n).map(|i| eig.eigenvectors[(i, k)]).collect();
        const ZERO: f64 = 1e-12;
        let pivot = f.iter().copied().find(|v| v.abs() > ZERO).unwrap_or(1.0);
        if pivot < 0.0 {
            for v in &mut f {
                *v = -*v;
            }
        }
        let mut a = Vec::new();
        let mut b = Vec::new();
        for (i, &v) in f.iter().enumerate() {
            if v >= -ZERO {
                a.push(i);
            } else {
                b.push(i);
            }
        }
        if a.is_empty() || b.is_empty() {
            let mut idx: Vec<usize> = (0..n).collect();
            idx.sort_by(|&x, &y| f[y].total_cmp(&f[x]).then(x.cmp(&y)));
            let half = n.div_ceil(2);
            a = idx[..half].to_vec();
            b = idx[half..].to_vec();
            a.sort_unstable();
            b.sort_unstable();
        }
        [a, b]
    }
}

/// Deals components into two groups, largest first (ties by lowest member), each to
/// the smaller group (ties to the first).
fn deal_components(mut components: Vec<Vec<usize>>) -> [Vec<usize>; 2] {
    components.sort_by(|x, y| y.len().cmp(&x.len()).then(x[0].cmp(&y[0])));
    let mut groups: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
    for c in components {
        let g = usize::from(groups[1].len() < groups[0].len());
        groups[g].extend(c);
    }
    for g in &mut groups {
        g.sort_unstable();
    }
    groups
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph(members: &[AgentId], entries: &[(usize, usize, f64)]) -> IntersectionGraph {
        let n = members.len();
        let mut sizes = DMatrix::zeros(n, n);
        for &(i, j, v) in entries {
            sizes[(i, j)] = v;
            sizes[(j, i)] = v;
        }
        IntersectionGraph {
            members: members.to_vec(),
            sizes,
            actions: vec![None; n],
        }
    }

    #[test]
    fn an_empty_pair_with_the_same_action_does_not_split() {
        use AvoidanceAction::{Direct, Left, Right};
        // Members 1 and 2 do not intersect, but both fly direct: no split.
        let mut g = graph(&[1, 2, 3], &[(0, 2, 1.0), (1, 2, 1.0)]);
        g.actions = vec![Some(Direct), Some(Direct), Some(Direct)];
        assert!(!g.split_flag(0.0));
        // The same pair with different actions splits.
        g.actions = vec![Some(Left), Some(Right), Some(Left)];
        assert!(g.split_flag(0.0));
        // An unknown action counts as different.
        g.actions = vec![Some(Direct), None, Some(Direct)];
        assert!(g.split_flag(0.0));
    }

    #[test]
    fn two_action_classes_split_along_the_actions() {
        use AvoidanceAction::{Direct, Left, Right};
        // The graph alone would cut {1, 3} from {2, 4} (only 1-3 and 2-4 intersect);
        // the actions say 1, 2 go left and 3, 4 right, and the split follows them.
        let mut g = graph(&[1, 2, 3, 4], &[(0, 2, 2.0), (1, 3, 2.0)]);
        assert_eq!(g.bipartition(0.0), [vec![1, 3], vec![2, 4]]);
        g.actions = vec![Some(Left), Some(Left), Some(Right), Some(Right)];
        assert!(g.split_flag(0.0));
        assert_eq!(g.bipartition(0.0), [vec![1, 2], vec![3, 4]]);
        // Three classes: the graph decides.
        g.actions = vec![Some(Left), Some(Direct), Some(Right), Some(Right)];
        assert_eq!(g.bipartition(0.0), [vec![1, 3], vec![2, 4]]);
    }

    #[test]
    fn left_and_right_pairs_split_along_the_empty_cut() {
        // (5-1) of the thesis: only (1,4) and (2,3) intersect.
        let g = graph(&[1, 2, 3, 4], &[(0, 3, 2.0), (1, 2, 3.0)]);
        assert!(g.split_flag(0.0));
        assert_eq!(g.bipartition(0.0), [vec![1, 4], vec![2, 3]]);
    }

    #[test]
    fn connected_graph_is_cut_at_its_weak_link() {
        // Two cliques joined by a thin edge, one empty pair to trigger the split.
        let g = graph(
            &[10, 11, 12, 13, 14, 15],
            &[
                (0, 1, 5.0),
                (0, 2, 5.0),
                (1, 2, 5.0),
                (3, 4, 5.0),
                (3, 5, 5.0),
                (4, 5, 5.0),
                (2, 3, 0.1),
            ],
        );
        assert!(g.split_flag(0.0));
        assert_eq!(g.bipartition(0.0), [vec![10, 11, 12], vec![13, 14, 15]]);
        // Deterministic: the same input gives the same output.
        assert_eq!(g.bipartition(0.0), g.bipartition(0.0));
    }

    #[test]
    fn full_graph_has_no_split_and_singletons_are_dealt_evenly() {
        let g = graph(&[1, 2, 3], &[(0, 1, 1.0), (0, 2, 1.0), (1, 2, 1.0)]);
        assert!(!g.split_flag(0.0));
        let g = graph(&[1, 2, 3], &[]);
        assert_eq!(g.bipartition(0.0), [vec![1, 3], vec![2]]);
        let g = graph(&[7, 9], &[]);
        assert_eq!(g.bipartition(0.0), [vec![7], vec![9]]);
    }
}
