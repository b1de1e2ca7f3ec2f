//! The additional half-space (4-15) of agents whose way to the reference is free. While
//! the team travels it keeps the side ahead along `p~_int - p` as printed; once the
//! team is within `d_p` of its reference (its preferred speed drops, (2-1)) a direct
//! goal has no side ahead. Members around a reference would otherwise keep opposite
//! half-spaces and split in open space.

use geom::{Vec3, Vec4};
use regions::AvoidanceAction;
use regions::gdofcr::{AgentView, RegionComputer, RegionParams};
use regions::goal::preferred_velocity;

fn view(
    position: Vec3,
    reference: Vec3,
    centroid: Vec3,
    params: &RegionParams,
) -> AgentView<'static> {
    AgentView {
        position,
        reference,
        preferred_velocity: preferred_velocity(&centroid, &reference, params.q_max, params.d_p)
            .unwrap(),
        obstacles: &[],
        previous_action: None,
    }
}

const OFFSETS: [[f64; 2]; 4] = [[-2.25, -2.25], [2.25, -2.25], [-2.25, 2.25], [2.25, 2.25]];

#[test]
fn a_travelling_team_keeps_the_side_ahead_towards_its_reference() {
    let params = RegionParams::default();
    let reference = Vec3::new(30.0, 10.0, 5.0);
    let centroid = Vec3::new(10.0, 10.0, 5.0);
    for offset in OFFSETS {
        let p = centroid + Vec3::new(offset[0], offset[1], 0.0);
        let g = RegionComputer::new()
            .gdofcr(&view(p, reference, centroid, &params), &params)
            .unwrap();
        assert_eq!(g.goal.action, AvoidanceAction::Direct);
        let (a, b) = g.additional.expect("a travelling team has a side ahead");
        // (4-15): through the agent, facing its reference; behind it is cut.
        let u = (reference - p).normalize();
        assert!(
            (Vec3::new(a.x, a.y, a.z) + u).norm() < 1e-9,
            "{a:?} vs {u:?}"
        );
        assert!((a.dot(&Vec4::new(p.x, p.y, p.z, 0.0)) - b).abs() < 1e-9);
        let ahead = p + u;
        let behind = p - u;
        assert!(a.dot(&Vec4::new(ahead.x, ahead.y, ahead.z, 1.0)) < b);
        assert!(a.dot(&Vec4::new(behind.x, behind.y, behind.z, 1.0)) > b);
    }
}

#[test]
fn a_team_within_d_p_of_its_reference_has_no_side_ahead() {
    let params = RegionParams::default();
    let reference = Vec3::new(90.0, 10.0, 5.0);
    // A hover (millimetres off) and an arrival (0.6 m off, d_p = 1 m).
    for miss in [Vec3::new(0.003, -0.002, 0.001), Vec3::new(-0.6, 0.1, 0.0)] {
        assert!(miss.norm() < params.d_p);
        let centroid = reference + miss;
        for offset in OFFSETS.iter().chain(&[[0.0, 0.0]]) {
            let p = centroid + Vec3::new(offset[0], offset[1], 0.0);
            let g = RegionComputer::new()
                .gdofcr(&view(p, reference, centroid, &params), &params)
                .unwrap();
            assert_eq!(g.goal.action, AvoidanceAction::Direct);
            assert!(
                g.additional.is_none(),
                "{miss:?} {offset:?}: {:?}",
                g.additional
            );
        }
    }
}
