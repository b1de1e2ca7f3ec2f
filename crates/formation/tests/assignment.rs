//! The slot assignment (4-21) against brute force over all permutations, against the
//! assignment LP solved by clarabel for larger teams, its tie rule and its invariance
//! to the order in which robots are listed.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};
use formation::{Assigner, FormationError, Robot};
use nalgebra::Vector3;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn permutations(n: usize) -> Vec<Vec<usize>> {
    // Lexicographic order (Heap's algorithm would not be).
    let mut out = Vec::new();
    let mut p: Vec<usize> = (0..n).collect();
    loop {
        out.push(p.clone());
        let Some(i) = (0..n.saturating_sub(1)).rev().find(|&i| p[i] < p[i + 1]) else {
            break;
        };
        let j = (i + 1..n).rev().find(|&j| p[j] > p[i]).unwrap();
        p.swap(i, j);
        p[i + 1..].reverse();
    }
    out
}

/// The optimum over all permutations, robots in id order, and the lexicographically
/// smallest permutation attaining it exactly.
fn brute_force(robots: &[Robot], slots: &[Vector3<f64>]) -> (f64, Vec<usize>) {
    let mut sorted = robots.to_vec();
    sorted.sort_by_key(|r| r.id);
    let mut best = (f64::INFINITY, Vec::new());
    for p in permutations(robots.len()) {
        let c: f64 = sorted
            .iter()
            .zip(&p)
            .map(|(r, &s)| (r.position - slots[s]).norm_squared())
            .sum();
        if c < best.0 {
            best = (c, p);
        }
    }
    best
}

fn random_team(rng: &mut ChaCha8Rng, n: usize, integer: bool) -> (Vec<Robot>, Vec<Vector3<f64>>) {
    let coord = |rng: &mut ChaCha8Rng| {
        if integer {
            rng.random_range(0..3) as f64
        } else {
            rng.random_range(-5.0..5.0)
        }
    };
    let mut ids: Vec<u64> = (0..n as u64).map(|k| k * 13 + 5).collect();
    ids.shuffle(rng);
    let robots = ids
        .into_iter()
        .map(|id| Robot {
            id,
            position: Vector3::new(coord(rng), coord(rng), coord(rng)),
        })
        .collect();
    let slots = (0..n)
        .map(|_| Vector3::new(coord(rng), coord(rng), coord(rng)))
        .collect();
    (robots, slots)
}

#[test]
fn assignment_equals_brute_force_for_teams_up_to_8() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut assigner = Assigner::new();
    for n in 1..=8 {
        for case in 0..if n < 8 { 30 } else { 4 } {
            let (robots, slots) = random_team(&mut rng, n, false);
            let (best, perm) = brute_force(&robots, &slots);
            let got: Vec<usize> = assigner
                .assign(&robots, &slots)
                .unwrap()
                .iter()
                .map(|a| a.slot)
                .collect();
            assert!(
                (assigner.total_cost() - best).abs() <= 1e-9 * (1.0 + best),
                "n {n} case {case}"
            );
            assert_eq!(got, perm, "n {n} case {case}");
        }
    }
}

#[test]
fn exact_ties_resolve_to_the_lexicographically_smallest_optimal_assignment() {
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let mut assigner = Assigner::new();
    for n in 2..=7 {
        for case in 0..40 {
            // Integer coordinates in {0, 1, 2}: squared distances and their sums are exact.
            let (robots, slots) = random_team(&mut rng, n, true);
            let (best, perm) = brute_force(&robots, &slots);
            let got: Vec<usize> = assigner
                .assign(&robots, &slots)
                .unwrap()
                .iter()
                .map(|a| a.slot)
                .collect();
            assert_eq!(assigner.total_cost(), best, "n {n} case {case}");
            assert_eq!(got, perm, "n {n} case {case}");
        }
    }
    // All robots at the centre of a square: every assignment is optimal, the identity wins.
    let robots: Vec<Robot> = [9, 3, 7, 1]
        .iter()
        .map(|&id| Robot {
            id,
            position: Vector3::zeros(),
        })
        .collect();
    let slots =
        [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)].map(|(x, y)| Vector3::new(x, y, 0.0));
    let got = assigner.assign(&robots, &slots).unwrap();
    assert_eq!(
        got.iter().map(|a| (a.robot, a.slot)).collect::<Vec<_>>(),
        [(1, 0), (3, 1), (7, 2), (9, 3)]
    );
}

#[test]
fn assignment_is_invariant_to_the_order_robots_are_listed_in() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let mut assigner = Assigner::new();
    for n in [3, 8, 16, 64] {
        let (mut robots, slots) = random_team(&mut rng, n, n == 8);
        let first = assigner.assign(&robots, &slots).unwrap().to_vec();
        assert!(first.windows(2).all(|w| w[0].robot < w[1].robot));
        for _ in 0..5 {
            robots.shuffle(&mut rng);
            assert_eq!(
                assigner.assign(&robots, &slots).unwrap(),
                first.as_slice(),
                "n {n}"
            );
        }
    }
}

/// The assignment LP (integral) solved by clarabel: its optimal value.
fn lp_optimum(robots: &[Robot], slots: &[Vector3<f64>]) -> f64 {
    let n = robots.len();
    let cost: Vec<f64> = (0..n * n)
        .map(|k| (robots[k / n].position - slots[k % n]).norm_squared())
        .collect();
    // Variables x_ij (column-major k = i n + j); rows: n row sums, n column sums, n^2 x >= 0.
    let (mut colptr, mut rowval, mut nzval) = (vec![0], Vec::new(), Vec::new());
    for k in 0..n * n {
        let (i, j) = (k / n, k % n);
        rowval.extend([i, n + j, 2 * n + k]);
        nzval.extend([1.0, 1.0, -1.0]);
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(2 * n + n * n, n * n, colptr, rowval, nzval);
    let mut b = vec![1.0; 2 * n];
    b.extend(std::iter::repeat_n(0.0, n * n));
    let p = CscMatrix::zeros((n * n, n * n));
    let cones = [ZeroConeT(2 * n), NonnegativeConeT(n * n)];
    let settings = DefaultSettings {
        verbose: false,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&p, &cost, &a, &b, &cones, settings).unwrap();
    solver.solve();
    assert_eq!(solver.solution.status, SolverStatus::Solved);
    solver.solution.obj_val
}

#[test]
fn large_team_assignment_matches_the_assignment_lp() {
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    let mut assigner = Assigner::new();
    for n in [16, 32, 64] {
        let (robots, slots) = random_team(&mut rng, n, false);
        assigner.assign(&robots, &slots).unwrap();
        let lp = lp_optimum(&robots, &slots);
        assert!(
            (assigner.total_cost() - lp).abs() <= 1e-6 * (1.0 + lp),
            "n {n}: {} vs {lp}",
            assigner.total_cost()
        );
    }
}

#[test]
fn bad_teams_are_typed_errors() {
    let mut assigner = Assigner::new();
    let r = |id| Robot {
        id,
        position: Vector3::zeros(),
    };
    let slots = [Vector3::zeros(), Vector3::x()];
    assert_eq!(
        assigner.assign(&[r(1), r(1)], &slots).unwrap_err(),
        FormationError::DuplicateRobot(1)
    );
    assert!(matches!(
        assigner.assign(&[r(1)], &slots),
        Err(FormationError::AssignmentSize {
            robots: 1,
            slots: 2
        })
    ));
    let nan = Robot {
        id: 2,
        position: Vector3::new(f64::NAN, 0.0, 0.0),
    };
    assert!(matches!(
        assigner.assign(&[r(1), nan], &slots),
        Err(FormationError::NonFinite { .. })
    ));
    assert!(assigner.assign(&[], &[]).unwrap().is_empty());
}
