//! Assignment of robots to formation slots (thesis 4-5-1, (4-21)): the permutation
//! minimising the sum of squared distances from each robot to its slot.
//!
//! Exact, by the shortest-augmenting-path Hungarian method (Kuhn-Munkres with
//! potentials, the `O(n^3)` form of Jonker and Volgenant without their initialisation
//! heuristics). Robots are first sorted by id, so the listing order never matters.
//!
//! **Tie rule.** Among the assignments that use only edges that are tight under the
//! optimal dual potentials (reduced cost `c_ij - u_i - v_j <= eps`, with `eps = 1e-12`
//! times the largest cost), the result is the lexicographically smallest sequence of
//! slot indices, robots taken in increasing id order. Every optimal assignment uses
//! only tight edges, so with exact ties (symmetric formations, integer coordinates)
//! this is the lexicographically smallest optimal assignment; each such assignment is
//! within `n eps` of the optimum. The rule is enforced by a greedy pass over the
//! equality subgraph: robot by robot, the smallest slot for which an alternating cycle
//! through the fixed choices' complement exists.

use nalgebra::Vector3;

use crate::FormationError;

/// A robot of the team: its id (the canonical order) and position `p_i`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Robot {
    pub id: u64,
    pub position: Vector3<f64>,
}

/// One robot's slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotAssignment {
    pub robot: u64,
    pub slot: usize,
    /// `||p_i - r_slot||^2`.
    pub distance_squared: f64,
}

/// Reusable buffers for [`Assigner::assign`].
#[derive(Debug, Clone, Default)]
pub struct Assigner {
    order: Vec<usize>,
    cost: Vec<f64>,
    u: Vec<f64>,
    v: Vec<f64>,
    owner: Vec<usize>,
    way: Vec<usize>,
    min_v: Vec<f64>,
    used: Vec<bool>,
    slot_of: Vec<usize>,
    fixed_slot: Vec<bool>,
    seen: Vec<bool>,
    parent: Vec<usize>,
    stack: Vec<usize>,
    out: Vec<SlotAssignment>,
    total: f64,
}

const NONE: usize = usize::MAX;

impl Assigner {
    pub fn new() -> Self {
        Self::default()
    }

    /// The sum of squared distances of the last assignment.
    pub fn total_cost(&self) -> f64 {
        self.total
    }

    /// Assigns `robots` to `slots` by (4-21); the result is sorted by robot id.
    pub fn assign(
        &mut self,
        robots: &[Robot],
        slots: &[Vector3<f64>],
    ) -> Result<&[SlotAssignment], FormationError> {
        let n = robots.len();
        if slots.len() != n {
            return Err(FormationError::AssignmentSize {
                robots: n,
                slots: slots.len(),
            });
        }
        for r in robots {
            for &v in r.position.iter() {
                if !v.is_finite() {
                    return Err(FormationError::NonFinite {
                        what: "robot position",
                        value: v,
                    });
                }
            }
        }
        for s in slots {
            for &v in s.iter() {
                if !v.is_finite() {
                    return Err(FormationError::NonFinite {
                        what: "slot position",
                        value: v,
                    });
                }
            }
        }
        self.order.clear();
        self.order.extend(0..n);
        self.order.sort_by_key(|&i| robots[i].id);
        for w in self.order.windows(2) {
            if robots[w[0]].id == robots[w[1]].id {
                return Err(FormationError::DuplicateRobot(robots[w[0]].id));
            }
        }
        self.cost.clear();
        let mut max_cost: f64 = 0.0;
        for &i in &self.order {
            for s in slots {
                let c = (robots[i].position - s).norm_squared();
                max_cost = max_cost.max(c);
                self.cost.push(c);
            }
        }
        self.hungarian(n);
        self.lexicographic_ties(n, 1e-12 * max_cost.max(f64::MIN_POSITIVE));
        self.out.clear();
        self.total = 0.0;
        for (row, &i) in self.order.iter().enumerate() {
            let slot = self.slot_of[row];
            let d = self.cost[row * n + slot];
            self.total += d;
            self.out.push(SlotAssignment {
                robot: robots[i].id,
                slot,
                distance_squared: d,
            });
        }
        Ok(&self.out)
    }

    /// Shortest augmenting paths with potentials (1-based rows and columns, 0 is the
    /// virtual start). Leaves `u`, `v` optimal duals and `slot_of` an optimal matching.
    fn hungarian(&mut self, n: usize) {
        let reset = |v: &mut Vec<f64>, x: f64| {
            v.clear();
            v.resize(n + 1, x);
        };
        reset(&mut self.u, 0.0);
        reset(&mut self.v, 0.0);
        reset(&mut self.min_v, f64::INFINITY);
        self.owner.clear();
        self.owner.resize(n + 1, 0);
        self.way.clear();
        self.way.resize(n + 1, 0);
        self.used.clear();
        self.used.resize(n + 1, false);
        for i in 1..=n {
            self.owner[0] = i;
            let mut j0 = 0;
            self.min_v.iter_mut().for_each(|m| *m = f64::INFINITY);
            self.used.iter_mut().for_each(|u| *u = false);
            loop {
                self.used[j0] = true;
                let i0 = self.owner[j0];
                let mut delta = f64::INFINITY;
                let mut j1 = 0;
                for j in 1..=n {
                    if !self.used[j] {
                        let cur = self.cost[(i0 - 1) * n + (j - 1)] - self.u[i0] - self.v[j];
                        if cur < self.min_v[j] {
                            self.min_v[j] = cur;
                            self.way[j] = j0;
                        }
                        if self.min_v[j] < delta {
                            delta = self.min_v[j];
                            j1 = j;
                        }
                    }
                }
                for j in 0..=n {
                    if self.used[j] {
                        self.u[self.owner[j]] += delta;
                        self.v[j] -= delta;
                    } else {
                        self.min_v[j] -= delta;
                    }
                }
                j0 = j1;
                if self.owner[j0] == 0 {
                    break;
                }
            }
            loop {
                let j1 = self.way[j0];
                self.owner[j0] = self.owner[j1];
                j0 = j1;
                if j0 == 0 {
                    break;
                }
            }
        }
        self.slot_of.clear();
        self.slot_of.resize(n, 0);
        for j in 1..=n {
            self.slot_of[self.owner[j] - 1] = j - 1;
        }
    }

    fn tight(&self, n: usize, row: usize, slot: usize, eps: f64) -> bool {
        self.cost[row * n + slot] - self.u[row + 1] - self.v[slot + 1] <= eps
    }

    /// Moves the matching to the lexicographically smallest perfect matching of the
    /// tight-edge graph (see the module's tie rule).
    fn lexicographic_ties(&mut self, n: usize, eps: f64) {
        // owner of each slot, 0-based rows.
        self.owner.clear();
        self.owner.resize(n, NONE);
        for (row, &s) in self.slot_of.iter().enumerate() {
            self.owner[s] = row;
        }
        self.fixed_slot.clear();
        self.fixed_slot.resize(n, false);
        for row in 0..n {
            let current = self.slot_of[row];
            for slot in 0..current {
                if self.fixed_slot[slot] || !self.tight(n, row, slot, eps) {
                    continue;
                }
                // Row takes `slot`; its owner must reach `current` by an alternating
                // path over tight edges among the rows and slots not yet fixed.
                if self.reroute(n, row, slot, current, eps) {
                    break;
                }
            }
            self.fixed_slot[self.slot_of[row]] = true;
        }
    }

    /// Searches an alternating path from `owner[slot]` to the slot `target` that `row`
    /// frees; on success applies the cycle and gives `slot` to `row`.
    fn reroute(&mut self, n: usize, row: usize, slot: usize, target: usize, eps: f64) -> bool {
        let start = self.owner[slot];
        self.seen.clear();
        self.seen.resize(n, false);
        self.parent.clear();
        self.parent.resize(n, NONE);
        self.seen[slot] = true;
        self.stack.clear();
        self.stack.push(start);
        // Depth-first over rows, lowest slot first; `parent[s]` is the row reaching slot s.
        let mut found = false;
        while let Some(r) = self.stack.pop() {
            for s in 0..n {
                if self.seen[s]
                    || self.fixed_slot[s]
                    || s == self.slot_of[r]
                    || !self.tight(n, r, s, eps)
                {
                    continue;
                }
                self.seen[s] = true;
                self.parent[s] = r;
                if s == target {
                    found = true;
                    break;
                }
                self.stack.push(self.owner[s]);
            }
            if found {
                break;
            }
        }
        if !found {
            return false;
        }
        // Walk back from target: each row on the path takes the slot that reached it.
        let mut s = target;
        while s != slot {
            let r = self.parent[s];
            let prev = self.slot_of[r];
            self.slot_of[r] = s;
            self.owner[s] = r;
            s = prev;
        }
        self.slot_of[row] = slot;
        self.owner[slot] = row;
        true
    }
}
