//! The Bebop's outer loop, on the motion-capture pose, as bebop_autonomy's users fly it:
//! the Bebop takes attitude (roll, pitch as percent of its max tilt), climb rate (gaz)
//! and yaw rate; the gateway closes the position and velocity loops itself.
//!
//! - Wanted velocity (ENU): the safety core's clamped velocity plus `position_gain`
//!   times the position error.
//! - Horizontal: acceleration `velocity_gain * (wanted - measured)`, turned into the
//!   body frame by the mocap yaw, and into tilt `atan(a / g)`: forward is pitch nose
//!   down (positive), left is roll left (negative).
//! - Vertical: gaz is the wanted vertical velocity over the max vertical speed.
//! - Yaw: a rate `yaw_gain * error` towards the heading, clockwise positive for PCMD.

use arsdk::Pcmd;
use geom::Vec3;

use crate::config::BebopConfig;
use crate::frames::wrap_angle;

const GRAVITY: f64 = 9.81;

/// The measured state the loop closes on (swarm frame, ENU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    pub position: Vec3,
    pub velocity: Vec3,
    /// ENU yaw of the body's forward axis (rad, counter-clockwise from east).
    pub yaw: f64,
}

/// The PCMD that flies towards `position` at `velocity` (feed-forward), facing `heading`.
pub fn track(
    config: &BebopConfig,
    position: Vec3,
    velocity: Vec3,
    heading: f64,
    measured: &Measured,
) -> Pcmd {
    let wanted = velocity + config.position_gain * (position - measured.position);
    let accel = config.velocity_gain * (wanted - measured.velocity);
    let (sin, cos) = measured.yaw.sin_cos();
    let forward = cos * accel.x + sin * accel.y;
    let left = -sin * accel.x + cos * accel.y;
    let tilt = |a: f64| (a / GRAVITY).atan().to_degrees() / config.max_tilt_deg;
    let yaw_rate_ccw = config.yaw_gain * wrap_angle(heading - measured.yaw);
    Pcmd {
        flag: 1,
        roll: percent(-tilt(left)),
        pitch: percent(tilt(forward)),
        yaw: percent(-yaw_rate_ccw.to_degrees() / config.max_yaw_rate_deg),
        gaz: percent(wanted.z / config.max_vertical_speed),
        timestamp: 0,
    }
}

/// Hover: the Bebop holds its position on its own sensors while the flag is 0.
pub fn hover() -> Pcmd {
    Pcmd::default()
}

/// A fraction as PCMD's whole percent in [-100, 100] (NaN: 0).
fn percent(fraction: f64) -> i8 {
    let p = (fraction * 100.0).round();
    if p.is_nan() {
        0
    } else {
        p.clamp(-100.0, 100.0) as i8
    }
}

/// The ENU yaw of a FLU body attitude `[w, x, y, z]`.
pub fn yaw_of(attitude: [f64; 4]) -> f64 {
    let [w, x, y, z] = attitude;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

#[cfg(test)]
mod tests {
    use std::f64::consts::FRAC_PI_2;

    use super::*;

    fn at_rest(yaw: f64) -> Measured {
        Measured {
            position: Vec3::new(1.0, 1.0, 1.0),
            velocity: Vec3::zeros(),
            yaw,
        }
    }

    #[test]
    fn east_is_forward_when_facing_east_and_right_when_facing_north() {
        let c = BebopConfig::default();
        let p = Vec3::new(1.0, 1.0, 1.0);
        let east = Vec3::new(0.5, 0.0, 0.0);
        let facing_east = track(&c, p, east, 0.0, &at_rest(0.0));
        assert!(
            facing_east.pitch > 0 && facing_east.roll == 0,
            "{facing_east:?}"
        );
        let facing_north = track(&c, p, east, FRAC_PI_2, &at_rest(FRAC_PI_2));
        assert!(
            facing_north.roll > 0 && facing_north.pitch == 0,
            "{facing_north:?}"
        );
        // atan(2 * 0.5 / 9.81) = 5.8 degrees of 10: 58 %.
        assert_eq!(facing_east.pitch, 58);
        let up = track(&c, p, Vec3::new(0.0, 0.0, 0.5), 0.0, &at_rest(0.0));
        assert_eq!((up.gaz, up.pitch, up.roll), (50, 0, 0));
    }

    #[test]
    fn position_errors_pull_and_yaw_turns_the_short_way() {
        let c = BebopConfig::default();
        // 0.3 m west of the reference: pushed east; facing 0.5 rad left of the heading
        // (counter-clockwise), so it turns clockwise: positive yaw.
        let m = Measured {
            position: Vec3::new(0.7, 1.0, 1.0),
            velocity: Vec3::zeros(),
            yaw: 0.5,
        };
        let cmd = track(&c, Vec3::new(1.0, 1.0, 1.0), Vec3::zeros(), 0.0, &m);
        assert!(cmd.pitch > 0 && cmd.roll > 0, "{cmd:?}");
        assert!(cmd.yaw > 0, "{cmd:?}");
        let across = Measured { yaw: 3.0, ..m };
        assert!(track(&c, m.position, Vec3::zeros(), -3.0, &across).yaw < 0);
        let fast = track(&c, m.position, Vec3::new(0.0, 0.0, -50.0), 0.0, &m);
        assert_eq!(fast.gaz, -100);
    }

    #[test]
    fn the_yaw_of_a_quaternion() {
        let half = 0.3f64;
        assert!((yaw_of([half.cos(), 0.0, 0.0, half.sin()]) - 0.6).abs() < 1e-12);
    }
}
