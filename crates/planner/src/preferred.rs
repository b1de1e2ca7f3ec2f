use geom::Vec3;

/// Preferred velocity toward `target`, thesis (2-1):
/// `q_pref = q_max min(1, |r - p| / d_p) (r - p) / |r - p|`, with `q_max = max_speed` and
/// `d_p = slow_radius`. Outside `slow_radius` the agent flies at `max_speed`; inside it
/// slows proportionally to the distance, with gain `max_speed / slow_radius` (1/s when
/// `slow_radius = max_speed x 1 s`). A non-positive or non-finite `slow_radius` means
/// exactly that: gain 1/s, capped at `max_speed`.
///
/// Non-finite inputs or a non-positive `max_speed` give zero (hover).
pub fn preferred_velocity_to(
    position: Vec3,
    target: Vec3,
    max_speed: f64,
    slow_radius: f64,
) -> Vec3 {
    let offset = target - position;
    let distance = offset.norm();
    if !(distance.is_finite() && max_speed.is_finite() && max_speed > 0.0) || distance == 0.0 {
        return Vec3::zeros();
    }
    let slow_radius = if slow_radius.is_finite() && slow_radius > 0.0 {
        slow_radius
    } else {
        max_speed * 1.0
    };
    let speed = max_speed * (distance / slow_radius).min(1.0);
    offset * (speed / distance)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_speed_outside_and_proportional_inside_the_slow_radius() {
        let p = Vec3::zeros();
        let v = preferred_velocity_to(p, Vec3::new(10.0, 0.0, 0.0), 2.0, 2.0);
        assert!((v - Vec3::new(2.0, 0.0, 0.0)).norm() < 1e-12);
        let v = preferred_velocity_to(p, Vec3::new(0.0, 0.5, 0.0), 2.0, 2.0);
        assert!((v - Vec3::new(0.0, 0.5, 0.0)).norm() < 1e-12, "gain 1/s");
        let v = preferred_velocity_to(p, Vec3::new(0.0, 0.0, 0.5), 2.0, 0.0);
        assert!(
            (v - Vec3::new(0.0, 0.0, 0.5)).norm() < 1e-12,
            "default gain 1/s"
        );
        assert_eq!(preferred_velocity_to(p, p, 2.0, 2.0), Vec3::zeros());
        let nan = Vec3::new(f64::NAN, 0.0, 0.0);
        assert_eq!(preferred_velocity_to(nan, p, 2.0, 2.0), Vec3::zeros());
    }
}
