//! The team's communication graph `G_k` (thesis 2-1-1), learnt by flooding the members'
//! neighbour lists, and its diameter `d_G`: the number of rounds a flood needs
//! (Alg. 1, 4, 8).

use std::collections::{BTreeMap, VecDeque};

use crate::api::AgentId;

/// Undirected graph on `nodes` (sorted) with an edge wherever either end lists the
/// other (a link that works one way still carries the flood that way, and lists lag).
#[derive(Debug, Clone, Default)]
pub struct CommGraph {
    nodes: Vec<AgentId>,
    adj: Vec<Vec<usize>>,
}

impl CommGraph {
    /// The graph on `nodes` from `lists` (agent -> sorted neighbour list).
    pub fn new(nodes: &[AgentId], lists: &BTreeMap<AgentId, Vec<AgentId>>) -> Self {
        let mut nodes = nodes.to_vec();
        nodes.sort_unstable();
        nodes.dedup();
        let mut adj = vec![Vec::new(); nodes.len()];
        for (i, a) in nodes.iter().enumerate() {
            if let Some(list) = lists.get(a) {
                for b in list {
                    if let Ok(j) = nodes.binary_search(b)
                        && i != j
                    {
                        adj[i].push(j);
                        adj[j].push(i);
                    }
                }
            }
        }
        for v in &mut adj {
            v.sort_unstable();
            v.dedup();
        }
        Self { nodes, adj }
    }

    fn bfs(&self, from: usize, dist: &mut Vec<usize>, queue: &mut VecDeque<usize>) {
        dist.clear();
        dist.resize(self.nodes.len(), usize::MAX);
        queue.clear();
        dist[from] = 0;
        queue.push_back(from);
        while let Some(u) = queue.pop_front() {
            for &v in &self.adj[u] {
                if dist[v] == usize::MAX {
                    dist[v] = dist[u] + 1;
                    queue.push_back(v);
                }
            }
        }
    }

    /// The members of the connected component of `me` (sorted); empty if `me` is not a
    /// node.
    pub fn component_of(&self, me: AgentId) -> Vec<AgentId> {
        let Ok(i) = self.nodes.binary_search(&me) else {
            return Vec::new();
        };
        let mut dist = Vec::new();
        let mut queue = VecDeque::new();
        self.bfs(i, &mut dist, &mut queue);
        self.nodes
            .iter()
            .zip(&dist)
            .filter(|(_, d)| **d != usize::MAX)
            .map(|(a, _)| *a)
            .collect()
    }

    /// The diameter `d_G` of the component of `me`: the longest shortest path. 0 for a
    /// single node or when `me` is not a node.
    pub fn diameter_of_component(&self, me: AgentId) -> u32 {
        let Ok(i) = self.nodes.binary_search(&me) else {
            return 0;
        };
        let mut dist = Vec::new();
        let mut queue = VecDeque::new();
        self.bfs(i, &mut dist, &mut queue);
        let members: Vec<usize> = (0..self.nodes.len())
            .filter(|&k| dist[k] != usize::MAX)
            .collect();
        let mut diameter = 0;
        for &s in &members {
            self.bfs(s, &mut dist, &mut queue);
            for &k in &members {
                if dist[k] != usize::MAX {
                    diameter = diameter.max(dist[k]);
                }
            }
        }
        u32::try_from(diameter).unwrap_or(u32::MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chain_has_diameter_n_minus_one_and_cut_chain_two_components() {
        let mut lists = BTreeMap::new();
        lists.insert(1, vec![2]);
        lists.insert(2, vec![1, 3]);
        lists.insert(3, vec![4]);
        let g = CommGraph::new(&[1, 2, 3, 4], &lists);
        assert_eq!(g.diameter_of_component(1), 3);
        assert_eq!(g.component_of(4), vec![1, 2, 3, 4]);
        lists.insert(2, vec![1]);
        let g = CommGraph::new(&[1, 2, 3, 4], &lists);
        assert_eq!(g.component_of(1), vec![1, 2]);
        assert_eq!(g.component_of(4), vec![3, 4]);
        assert_eq!(g.diameter_of_component(3), 1);
        assert_eq!(g.diameter_of_component(9), 0);
    }
}
