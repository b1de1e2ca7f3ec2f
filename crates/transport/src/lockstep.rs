//! Lockstep: the world, the radio emulator and every agent advance the shared clock
//! together, so that neither compute time nor the host's load changes what the swarm
//! decides. It is the mode for experiments with processes on one host; the real-time
//! mode is the one that flies.
//!
//! The world steps its motion only when the emulator has run the step
//! ([`StepGrant`](crate::messages::StepGrant), [`StepDone`](crate::messages::StepDone)).
//! The emulator runs a step as windows of shared time `[from, until)` no longer than
//! the radio's smallest latency: a frame sent inside a window cannot arrive inside it,
//! so every delivery of a window is known when it opens. For each window it publishes
//! the window's deliveries, each stamped with its delivery time, then the
//! [`WindowGrant`](crate::messages::WindowGrant); each agent, once it holds the step's
//! world samples and its deliveries (counted, so that no ordering between publishers is
//! assumed), runs the window as the embedded simulation runs a step: the world's
//! samples at `from`, then every delivery and requested wake-up before `until` in time
//! order (a delivery before a wake-up at the same time), each at its own time, and
//! answers with a [`WindowDone`](crate::messages::WindowDone) that counts its broadcasts
//! (each stamped with its sending time). The emulator closes the window when every
//! agent has answered and each one's broadcasts are in, puts them on the air in time
//! order (ties by sender), and opens the next window at the next delivery or wake-up.
//!
//! [`AgentWindows`] is the agent's side, without I/O.

use std::collections::VecDeque;

use onboard::Stopwatch;
use protocol::{AgentId, Time};

use crate::messages::{self, MessageError, WindowGrant};
use crate::shell::{Publication, Shell};

/// A world sample held for the next window.
#[derive(Debug)]
enum WorldSample {
    Pose { key: String, bytes: Vec<u8> },
    Sensed(Vec<u8>),
    Reference { key: String, bytes: Vec<u8> },
}

/// What an agent did in a window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowRun {
    pub until: Time,
    /// The earliest wake-up the core has asked for, after the window.
    pub next_wake: Option<Time>,
}

/// One agent's side of lockstep (module doc): it holds the inputs that arrive between
/// windows and runs a window through the agent's [`Shell`] once all of it is in.
#[derive(Debug)]
pub struct AgentWindows {
    id: AgentId,
    radio_key: String,
    grant: Option<WindowGrant>,
    deliveries: VecDeque<(Time, Vec<u8>)>,
    /// Samples on `radio/<id>/in` so far, with or without a time.
    delivered: u64,
    world: Vec<WorldSample>,
    poses: u64,
    sensed: u64,
    /// The end of the last window run.
    now: Option<Time>,
    /// Run the pending window with what is in ([`AgentWindows::force`]).
    forced: bool,
}

impl AgentWindows {
    /// The side of agent `id`, whose deliveries come on `radio_key`.
    pub fn new(id: AgentId, radio_key: String) -> Self {
        Self {
            id,
            radio_key,
            grant: None,
            deliveries: VecDeque::new(),
            delivered: 0,
            world: Vec::new(),
            poses: 0,
            sensed: 0,
            now: None,
            forced: false,
        }
    }

    /// The end of the last window run: the agent's shared time.
    pub fn now(&self) -> Option<Time> {
        self.now
    }

    /// A sample on `sync/window`. A grant for a window already run is ignored.
    pub fn on_grant(&mut self, bytes: &[u8]) -> Result<(), MessageError> {
        let grant = messages::decode::<WindowGrant>(bytes)?;
        grant.check()?;
        if self.now.is_none_or(|now| grant.until > now) {
            self.grant = Some(grant);
        }
        Ok(())
    }

    /// A sample on `radio/<id>/in` with the delivery time of its attachment; false (and
    /// not kept) if it had none, which only a peer outside lockstep sends.
    pub fn on_delivery(&mut self, time: Option<Time>, bytes: Vec<u8>) -> bool {
        self.delivered += 1;
        match time {
            Some(t) => {
                self.deliveries.push_back((t, bytes));
                true
            }
            None => false,
        }
    }

    /// A sample on `world/pose/*`.
    pub fn on_pose(&mut self, key: &str, bytes: Vec<u8>) {
        self.poses += 1;
        self.world.push(WorldSample::Pose {
            key: key.to_string(),
            bytes,
        });
    }

    /// A sample on `world/sensed/<id>`.
    pub fn on_sensed(&mut self, bytes: Vec<u8>) {
        self.sensed += 1;
        self.world.push(WorldSample::Sensed(bytes));
    }

    /// A sample on `ref/*`: taken at the start of the next window.
    pub fn on_reference(&mut self, key: &str, bytes: Vec<u8>) {
        self.world.push(WorldSample::Reference {
            key: key.to_string(),
            bytes,
        });
    }

    /// Whether a granted window can run: the step's world samples and the agent's
    /// deliveries are in (or it was forced).
    pub fn ready(&self) -> bool {
        self.grant.as_ref().is_some_and(|g| {
            self.forced
                || (self.poses >= g.poses
                    && self.sensed >= g.sensed
                    && self.delivered >= g.deliveries_to(self.id))
        })
    }

    /// Whether a window is granted and not run yet.
    pub fn pending(&self) -> bool {
        self.grant.is_some()
    }

    /// What the pending window still waits for: (have, granted) of the poses, the
    /// sensed samples and the deliveries.
    pub fn shortfall(&self) -> Option<[(u64, u64); 3]> {
        let g = self.grant.as_ref()?;
        Some([
            (self.poses, g.poses),
            (self.sensed, g.sensed),
            (self.delivered, g.deliveries_to(self.id)),
        ])
    }

    /// Runs the pending window with what is in: a sample it counts was lost, and the
    /// swarm must not wait for it forever. The counts catch up with the next grants.
    pub fn force(&mut self) {
        self.forced = self.grant.is_some();
    }

    /// Runs the granted window if it is [`ready`](Self::ready) (module doc); what the
    /// shell publishes goes to `out` with the time it was produced at.
    pub fn run_window<S: Stopwatch>(
        &mut self,
        shell: &mut Shell<S>,
        out: &mut Vec<(Publication, Time)>,
    ) -> Option<WindowRun> {
        if !self.ready() {
            return None;
        }
        let grant = self.grant.take()?;
        self.forced = false;
        let from = self.now.map_or(grant.from, |now| grant.from.max(now));
        // What the drone senses, then every pose at once (as the embedded simulation
        // hands an instant over), then references.
        // Taken and put back, emptied, so that its room is reused from one window to the
        // next.
        let mut world = std::mem::take(&mut self.world);
        for sample in &world {
            if let WorldSample::Sensed(bytes) = sample {
                shell.on_sensed(bytes, Some(from));
                collect(shell, from, out);
            }
        }
        let poses = world.iter().filter_map(|sample| match sample {
            WorldSample::Pose { key, bytes } => Some((key.as_str(), bytes.as_slice())),
            _ => None,
        });
        shell.on_poses(poses, Some(from));
        collect(shell, from, out);
        for sample in &world {
            if let WorldSample::Reference { key, bytes } = sample {
                shell.on_reference(key, bytes, Some(from));
                collect(shell, from, out);
            }
        }
        world.clear();
        self.world = world;
        loop {
            let delivery = self
                .deliveries
                .front()
                .map(|(t, _)| *t)
                .filter(|&t| t < grant.until);
            let wake = shell.next_wake().filter(|&t| t < grant.until);
            let now = match (delivery, wake) {
                (None, None) => break,
                (Some(d), w) if w.is_none_or(|w| d <= w) => {
                    let Some((_, bytes)) = self.deliveries.pop_front() else {
                        break;
                    };
                    let now = d.max(from);
                    shell.on_radio(&self.radio_key, &bytes, Some(now));
                    now
                }
                _ => match shell.tick_next_wake(from) {
                    Some(now) => now,
                    None => break,
                },
            };
            collect(shell, now, out);
        }
        self.now = Some(grant.until);
        Some(WindowRun {
            until: grant.until,
            next_wake: shell.next_wake(),
        })
    }
}

fn collect<S: Stopwatch>(shell: &mut Shell<S>, now: Time, out: &mut Vec<(Publication, Time)>) {
    out.extend(shell.outbox().map(|p| (p, now)));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::keys::Keys;
    use crate::messages::{Pose, Sensed, WindowGrant};
    use crate::shell::RadioMode;
    use geom::Vec3;
    use onboard::{Onboard, OnboardConfig};
    use protocol::Agent;

    fn scenario() -> scenario::Scenario {
        scenario::Scenario::from_toml_str(include_str!(
            "../../../configs/scenarios/thesis-static.toml"
        ))
        .expect("scenario")
    }

    fn shell(id: AgentId) -> Shell {
        let scenario = scenario();
        let setup = scenario::agent_setup(&scenario, 0, id).expect("setup");
        let onboard = OnboardConfig::new(setup.planner, setup.planner_rate, setup.slow_radius);
        let agent = Agent::new(setup.config, setup.reference).expect("agent");
        let core = Onboard::new(agent, onboard).expect("core");
        let mut shell = Shell::new(core, Keys::new(scenario.swarm_id), RadioMode::Emulated);
        shell.record_wakes();
        shell
    }

    fn grant(from: Time, until: Time, poses: u64, sensed: u64, deliveries: u64) -> Vec<u8> {
        messages::encode(&WindowGrant {
            from,
            until,
            poses,
            sensed,
            deliveries: vec![(0, deliveries)],
        })
    }

    fn pose(t: Time, x: f64) -> Vec<u8> {
        messages::encode(&Pose {
            time: t,
            position: Vec3::new(x, 8.0, 6.0),
            velocity: Vec3::zeros(),
        })
    }

    #[test]
    fn a_window_waits_for_its_samples_then_plans_and_keeps_time_order() {
        let keys = Keys::new(scenario().swarm_id);
        let mut shell = shell(0);
        let mut windows = AgentWindows::new(0, keys.radio_in(0));
        let mut out = Vec::new();
        windows
            .on_grant(&grant(0.0, 0.002, 2, 1, 0))
            .expect("grant");
        assert!(!windows.ready(), "no samples yet");
        assert_eq!(windows.run_window(&mut shell, &mut out), None);
        windows.on_pose(&keys.pose(0), pose(0.0, 2.0));
        windows.on_sensed(messages::encode(&Sensed {
            time: 0.0,
            obstacles: Vec::new(),
        }));
        assert!(!windows.ready(), "one pose of two");
        windows.on_pose(&keys.pose(1), pose(0.0, 3.5));
        assert!(windows.ready());
        let run = windows.run_window(&mut shell, &mut out).expect("ran");
        assert_eq!(run.until, 0.002);
        assert_eq!(windows.now(), Some(0.002));
        // The instant's planner step: its setpoint, at the window's start.
        assert!(
            out.iter()
                .any(|(p, t)| matches!(p, Publication::Setpoint(_)) && *t == 0.0),
            "{out:?}"
        );
        // Everything it published is stamped within the window, in time order.
        assert!(out.windows(2).all(|w| w[0].1 <= w[1].1));
        assert!(out.iter().all(|(_, t)| (0.0..0.002).contains(t)));
        // Its wake-ups are after the window, or it would have ticked them.
        assert!(run.next_wake.is_none_or(|t| t >= 0.002), "{run:?}");

        // A grant for a window already run is ignored; a delivery without a time is
        // counted but not kept.
        windows
            .on_grant(&grant(0.0, 0.002, 2, 1, 0))
            .expect("grant");
        assert!(!windows.ready());
        assert!(!windows.on_delivery(None, vec![1, 2, 3]));
        windows
            .on_grant(&grant(0.002, 0.004, 2, 1, 2))
            .expect("grant");
        assert!(!windows.ready(), "one delivery of two");
        assert!(windows.on_delivery(Some(0.003), vec![0xff]));
        assert!(windows.ready());
        out.clear();
        windows.run_window(&mut shell, &mut out).expect("ran");
        assert!(out.iter().all(|(_, t)| (0.002..0.004).contains(t)));
        assert!(windows.on_grant(&[0, 1]).is_err());
    }
}
