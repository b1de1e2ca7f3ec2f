//! The async driver of one drone: Zenoh subscriptions into the [`Shell`], its
//! publications out, and the shared clock. Everything the drone decides is in the
//! `onboard` core; everything it decodes is in the shell; this is the I/O.
//!
//! - Radio: in [`RadioMode::Emulated`] only what the emulator delivers on its own
//!   `radio/<id>/in`, in [`RadioMode::Direct`] (hardware) every other agent's
//!   `radio/*/out`, the real radio deciding who hears what (and the core's software
//!   range filter, on by default there, holding it to `r_C`).
//! - The world: its own and the neighbours' poses (`world/pose/*`), its sensed obstacles
//!   (`world/sensed/<id>`), reference updates on `ref/all` and `ref/<its team>`.
//! - Out: `radio/<id>/out`, `cmd/<id>/setpoint` and `telemetry/<id>` at the planner
//!   rate; the liveliness token `alive/<id>` while it runs.
//! - Time from a [`ClockSource`]: the simulator's `world/clock` (simulated seconds,
//!   possibly scaled against wall time, interpolated between samples), or system time
//!   counted from the swarm's epoch in integer nanoseconds, so that the schedule's
//!   float times stay small and exact enough (see [`scenario::MAX_SWARM_TIME_S`]).

use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use onboard::{Onboard, OnboardConfig, OnboardError};
use protocol::{Agent, Time};
use scenario::AgentSetup;
use thiserror::Error;
use tracing::{Instrument, debug, info, info_span, warn};
use zenoh::Session;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;

use crate::keys::Keys;
use crate::lockstep::AgentWindows;
use crate::messages::{self, Clock, WindowDone};
use crate::shell::{DriverStats, Publication, RadioMode, Seals, Shell};

/// Where the shared time comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockSource {
    /// The simulator's `world/clock`; nothing happens before its first sample.
    World,
    /// System time (synchronised by the platform), as seconds since the swarm's epoch
    /// (whole Unix seconds, the same on every drone).
    System { epoch_unix_s: u64 },
    /// The emulator's windows of shared time, in lockstep with the world and every other
    /// agent ([`crate::lockstep`]); emulated radio only.
    Lockstep,
}

/// How the driver runs.
#[derive(Debug, Clone)]
pub struct DriverConfig {
    pub keys: Keys,
    pub radio: RadioMode,
    pub clock: ClockSource,
    pub onboard: OnboardConfig,
}

impl DriverConfig {
    /// The driver of the drone set up by `setup`: on the system clock a planner step does
    /// not wait for poses (motion capture streams them); in direct mode the software
    /// range filter holds the radio to `r_C` unless `range_filter` is false.
    pub fn from_setup(
        setup: &AgentSetup,
        radio: RadioMode,
        clock: ClockSource,
        range_filter: bool,
    ) -> Self {
        let mut onboard = OnboardConfig::new(setup.planner, setup.planner_rate, setup.slow_radius);
        // On the system clock a step does not wait for poses (motion capture streams
        // them); in lockstep every pose of an instant is handed over at once.
        if matches!(clock, ClockSource::System { .. } | ClockSource::Lockstep) {
            onboard.pose_wait = 0.0;
        }
        if radio == RadioMode::Direct && range_filter {
            onboard.range_filter = Some(setup.radio_range);
        }
        Self {
            keys: Keys::new(setup.config.swarm_id),
            radio,
            clock,
            onboard,
        }
    }
}

#[derive(Debug, Error)]
pub enum DriverError {
    #[error("onboard software")]
    Onboard(#[source] OnboardError),
    #[error(
        "the system clock is {swarm_time_s:.0} s from the swarm's epoch {epoch_unix_s}: it must \
         be between 0 and {max:.0} s (set a recent epoch, the same on every drone)",
        max = scenario::MAX_SWARM_TIME_S
    )]
    ClockEpoch {
        epoch_unix_s: u64,
        swarm_time_s: f64,
    },
    #[error("declaring {what} on {key}")]
    Declare {
        what: &'static str,
        key: String,
        #[source]
        source: zenoh::Error,
    },
    #[error("the subscription to {0} closed")]
    SubscriptionClosed(String),
    #[error("lockstep needs the emulated radio: the real radio keeps no shared windows")]
    LockstepDirect,
}

/// Wall time a granted lockstep window waits for the samples it counts before it runs
/// with what is in (less than the emulator's stall, so that the swarm goes on).
const LOCKSTEP_WAIT: Duration = Duration::from_secs(5);

/// Ticks in a row at one wake-up of the loop, at most.
const MAX_TICKS_PER_WAKE: usize = 4096;

/// Seconds since `epoch_unix_s` of the Unix time `unix_ns`, from integer nanoseconds.
pub fn swarm_time(unix_ns: i128, epoch_unix_s: u64) -> f64 {
    let since = unix_ns - i128::from(epoch_unix_s) * 1_000_000_000;
    // Whole seconds and the nanoseconds apart, so that the float is as exact as it can be.
    (since.div_euclid(1_000_000_000) as f64) + (since.rem_euclid(1_000_000_000) as f64) * 1e-9
}

fn unix_ns() -> i128 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128)
}

/// Runs one drone's onboard core on a Zenoh session (module doc).
pub struct Driver {
    shell: Shell,
    config: DriverConfig,
    shared: Arc<Mutex<DriverStats>>,
}

impl Driver {
    pub fn new(agent: Agent, config: DriverConfig) -> Result<Self, DriverError> {
        let core = Onboard::new(agent, config.onboard.clone()).map_err(DriverError::Onboard)?;
        Ok(Self {
            shell: Shell::new(core, config.keys.clone(), config.radio),
            config,
            shared: Arc::new(Mutex::new(DriverStats::default())),
        })
    }

    /// Seals every broadcast and setpoint, and believes only sealed radio messages of the
    /// swarm's members (see [`crate::shell`]).
    pub fn with_seals(mut self, seals: Seals) -> Self {
        self.shell.set_seals(seals);
        self
    }

    /// The driver's counters, updated as it runs.
    pub fn stats_handle(&self) -> Arc<Mutex<DriverStats>> {
        Arc::clone(&self.shared)
    }

    /// Runs until `shutdown` completes (or a subscription closes, which means the session
    /// closed); returns the final counters. The liveliness token is withdrawn on return.
    pub async fn run(
        self,
        session: &Session,
        shutdown: impl Future<Output = ()>,
    ) -> Result<DriverStats, DriverError> {
        let span = info_span!("agent", agent = self.shell.id());
        self.run_inner(session, shutdown).instrument(span).await
    }

    async fn run_inner(
        mut self,
        session: &Session,
        shutdown: impl Future<Output = ()>,
    ) -> Result<DriverStats, DriverError> {
        if self.config.clock == ClockSource::Lockstep {
            return self.run_lockstep(session, shutdown).await;
        }
        let id = self.shell.id();
        let mut clock = ClockState::new(self.config.clock);
        if let ClockSource::System { epoch_unix_s } = self.config.clock {
            let t = swarm_time(unix_ns(), epoch_unix_s);
            if !(0.0..=scenario::MAX_SWARM_TIME_S).contains(&t) {
                return Err(DriverError::ClockEpoch {
                    epoch_unix_s,
                    swarm_time_s: t,
                });
            }
        }
        let keys = self.config.keys.clone();
        let radio_key = match self.config.radio {
            RadioMode::Emulated => keys.radio_in(id),
            RadioMode::Direct => keys.radio_out_all(),
        };
        let radio_sub = subscribe(session, radio_key).await?;
        let pose_sub = subscribe(session, keys.pose_all()).await?;
        let sensed_sub = subscribe(session, keys.sensed(id)).await?;
        let ref_sub = subscribe(session, keys.reference_all()).await?;
        // Lockstep runs its own loop (`run_lockstep`) on the emulator's windows.
        let clock_sub = match self.config.clock {
            ClockSource::World => Some(subscribe(session, keys.clock()).await?),
            ClockSource::System { .. } | ClockSource::Lockstep => None,
        };
        let io = Io {
            radio_out: publish(session, keys.radio_out(id), true).await?,
            setpoint: publish(session, keys.setpoint(id), true).await?,
            telemetry: publish(session, keys.telemetry(id), false).await?,
        };
        let token = declare_alive(session, keys.alive(id)).await?;
        info!(radio = ?self.config.radio, clock = ?self.config.clock, "agent running");

        let shell = &mut self.shell;
        let mut outbox = Vec::new();
        tokio::pin!(shutdown);
        let result = loop {
            let sleep = time_to(&mut clock, shell.poll_timeout());
            tokio::select! {
                biased;
                () = &mut shutdown => break Ok(()),
                s = recv_opt(clock_sub.as_ref()) => match s {
                    Ok(s) => clock.on_sample(&s, shell),
                    Err(()) => break Err(DriverError::SubscriptionClosed(keys.clock())),
                },
                s = radio_sub.recv_async() => match s {
                    Ok(s) => shell.on_radio(s.key_expr().as_str(), &s.payload().to_bytes(), clock.now()),
                    Err(_) => break Err(DriverError::SubscriptionClosed(radio_sub.key_expr().to_string())),
                },
                s = pose_sub.recv_async() => match s {
                    Ok(s) => shell.on_pose(s.key_expr().as_str(), &s.payload().to_bytes(), clock.now()),
                    Err(_) => break Err(DriverError::SubscriptionClosed(keys.pose_all())),
                },
                s = sensed_sub.recv_async() => match s {
                    Ok(s) => shell.on_sensed(&s.payload().to_bytes(), clock.now()),
                    Err(_) => break Err(DriverError::SubscriptionClosed(keys.sensed(id))),
                },
                s = ref_sub.recv_async() => match s {
                    Ok(s) => shell.on_reference(s.key_expr().as_str(), &s.payload().to_bytes(), clock.now()),
                    Err(_) => break Err(DriverError::SubscriptionClosed(keys.reference_all())),
                },
                () = tokio::time::sleep(sleep) => {}
            }
            // What the input produced goes out first (a setpoint before the agent's
            // work on its wake-ups), then one tick at a time, each published at once.
            shell.take_outbox(&mut outbox);
            io.put_all(&mut outbox, shell).await;
            if let Some(now) = clock.now() {
                // The bound only guards against a core asking for one instant forever.
                for _ in 0..MAX_TICKS_PER_WAKE {
                    if !shell.tick_if_due(now) {
                        break;
                    }
                    shell.take_outbox(&mut outbox);
                    io.put_all(&mut outbox, shell).await;
                }
            }
            publish_stats(&self.shared, shell);
        };
        finish(token, &self.shared, shell, result).await
    }
}

impl Driver {
    /// The driver in lockstep ([`crate::lockstep`]): inputs are held until the
    /// emulator grants a window and everything of it is in; the window then runs at once
    /// and its publications go out, each radio frame stamped with its time, before the
    /// answer on `sync/<id>/done`.
    async fn run_lockstep(
        mut self,
        session: &Session,
        shutdown: impl Future<Output = ()>,
    ) -> Result<DriverStats, DriverError> {
        if self.config.radio != RadioMode::Emulated {
            return Err(DriverError::LockstepDirect);
        }
        let id = self.shell.id();
        let keys = self.config.keys.clone();
        let radio_sub = subscribe(session, keys.radio_in(id)).await?;
        let pose_sub = subscribe(session, keys.pose_all()).await?;
        let sensed_sub = subscribe(session, keys.sensed(id)).await?;
        let ref_sub = subscribe(session, keys.reference_all()).await?;
        let grant_sub = subscribe(session, keys.sync_window()).await?;
        // Nothing of lockstep may be lost: a window waits for every sample it counts.
        let io = Io {
            radio_out: publish_blocking(session, keys.radio_out(id)).await?,
            setpoint: publish_blocking(session, keys.setpoint(id)).await?,
            telemetry: publish(session, keys.telemetry(id), false).await?,
        };
        let done = publish_blocking(session, keys.sync_done(id)).await?;
        let token = declare_alive(session, keys.alive(id)).await?;
        info!(clock = ?self.config.clock, "agent running in lockstep");

        let shell = &mut self.shell;
        shell.record_wakes();
        let mut windows = AgentWindows::new(id, keys.radio_in(id));
        let mut out = Vec::new();
        let mut broadcasts: u64 = 0;
        let mut pending_since: Option<Instant> = None;
        tokio::pin!(shutdown);
        let result = loop {
            let give_up = pending_since.map(|at| at + LOCKSTEP_WAIT);
            tokio::select! {
                biased;
                () = &mut shutdown => break Ok(()),
                () = sleep_until_opt(give_up) => {
                    warn!(shortfall = ?windows.shortfall(), "lockstep: running a window without all its samples (have, granted: poses, sensed, deliveries)");
                    shell.drop_input("lockstep", "incomplete_window");
                    windows.force();
                }
                s = grant_sub.recv_async() => match s {
                    Ok(s) => {
                        if let Err(e) = windows.on_grant(&s.payload().to_bytes()) {
                            shell.drop_input("sync", e.reason());
                        }
                    }
                    Err(_) => break Err(DriverError::SubscriptionClosed(keys.sync_window())),
                },
                s = radio_sub.recv_async() => match s {
                    Ok(s) => {
                        let time = s.attachment().and_then(|a| messages::time_of_attachment(&a.to_bytes()));
                        if !windows.on_delivery(time, s.payload().to_bytes().into_owned()) {
                            shell.drop_input("radio", "no_time");
                        }
                    }
                    Err(_) => break Err(DriverError::SubscriptionClosed(keys.radio_in(id))),
                },
                s = pose_sub.recv_async() => match s {
                    Ok(s) => windows.on_pose(s.key_expr().as_str(), s.payload().to_bytes().into_owned()),
                    Err(_) => break Err(DriverError::SubscriptionClosed(keys.pose_all())),
                },
                s = sensed_sub.recv_async() => match s {
                    Ok(s) => windows.on_sensed(s.payload().to_bytes().into_owned()),
                    Err(_) => break Err(DriverError::SubscriptionClosed(keys.sensed(id))),
                },
                s = ref_sub.recv_async() => match s {
                    Ok(s) => windows.on_reference(s.key_expr().as_str(), s.payload().to_bytes().into_owned()),
                    Err(_) => break Err(DriverError::SubscriptionClosed(keys.reference_all())),
                },
            }
            let Some(run) = windows.run_window(shell, &mut out) else {
                if windows.pending() {
                    pending_since.get_or_insert_with(Instant::now);
                }
                continue;
            };
            pending_since = None;
            for (publication, at) in out.drain(..) {
                if io.put_stamped(publication, at, shell).await {
                    broadcasts += 1;
                }
            }
            let answer = WindowDone {
                until: run.until,
                broadcasts,
                next_wake: run.next_wake,
            };
            if let Err(e) = done.put(messages::encode(&answer)).await {
                shell.publish_failed();
                warn!(error = %e, "publishing the end of a window");
            }
            publish_stats(&self.shared, shell);
        };
        finish(token, &self.shared, shell, result).await
    }
}

/// The liveliness token `alive/<id>`, held while the driver runs.
async fn declare_alive(session: &Session, key: String) -> Result<LivelinessToken, DriverError> {
    session
        .liveliness()
        .declare_token(key.clone())
        .await
        .map_err(|source| DriverError::Declare {
            what: "liveliness token",
            key,
            source,
        })
}

/// Withdraws the token and returns the final counters (or the error the loop ended on).
async fn finish(
    token: LivelinessToken,
    shared: &Mutex<DriverStats>,
    shell: &mut Shell,
    result: Result<(), DriverError>,
) -> Result<DriverStats, DriverError> {
    if let Err(e) = token.undeclare().await {
        debug!(error = %e, "withdrawing the liveliness token");
    }
    publish_stats(shared, shell);
    let stats = shell.stats().clone();
    info!(?stats, "agent stopped");
    result.map(|()| stats)
}

fn publish_stats(shared: &Mutex<DriverStats>, shell: &mut Shell) {
    let stats = shell.stats();
    // A poisoned lock only means a reader panicked; the counters are still valid.
    let mut guard = shared.lock().unwrap_or_else(|e| e.into_inner());
    guard.clone_from(stats);
}

/// Wall time until the shared-clock time `deadline`, at most 100 ms (then the loop looks
/// again: clock samples may have changed the scale).
fn time_to(clock: &mut ClockState, deadline: Option<Time>) -> Duration {
    const IDLE: Duration = Duration::from_millis(100);
    let (Some(now), Some(deadline)) = (clock.now(), deadline) else {
        return IDLE;
    };
    let wall = (deadline - now).max(0.0) / clock.scale();
    Duration::from_secs_f64(wall.min(IDLE.as_secs_f64()))
}

async fn subscribe(
    session: &Session,
    key: String,
) -> Result<Subscriber<FifoChannelHandler<Sample>>, DriverError> {
    session
        .declare_subscriber(key.clone())
        .await
        .map_err(|source| DriverError::Declare {
            what: "subscriber",
            key,
            source,
        })
}

async fn publish(
    session: &Session,
    key: String,
    express: bool,
) -> Result<Publisher<'static>, DriverError> {
    declare_publisher(session, key, express, CongestionControl::Drop).await
}

/// Sleeps until `at`; never completes without it (a `select!` arm for an optional
/// deadline).
pub async fn sleep_until_opt(at: Option<Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at.into()).await,
        None => std::future::pending().await,
    }
}

/// An express publisher that waits for room instead of dropping under congestion
/// (lockstep counts every sample).
async fn publish_blocking(
    session: &Session,
    key: String,
) -> Result<Publisher<'static>, DriverError> {
    declare_publisher(session, key, true, CongestionControl::Block).await
}

async fn declare_publisher(
    session: &Session,
    key: String,
    express: bool,
    congestion: CongestionControl,
) -> Result<Publisher<'static>, DriverError> {
    session
        .declare_publisher(key.clone())
        .express(express)
        .congestion_control(congestion)
        .await
        .map_err(|source| DriverError::Declare {
            what: "publisher",
            key,
            source,
        })
}

/// The next sample of an optional subscription; never completes without one.
async fn recv_opt(sub: Option<&Subscriber<FifoChannelHandler<Sample>>>) -> Result<Sample, ()> {
    match sub {
        Some(s) => s.recv_async().await.map_err(|_| ()),
        None => std::future::pending().await,
    }
}

struct Io {
    radio_out: Publisher<'static>,
    setpoint: Publisher<'static>,
    telemetry: Publisher<'static>,
}

impl Io {
    /// Puts one publication made at shared time `at`, a radio frame with `at` attached;
    /// true if it was a radio frame that went out.
    async fn put_stamped(&self, publication: Publication, at: Time, shell: &mut Shell) -> bool {
        let result = match publication {
            Publication::Radio(b) => {
                let sent = self
                    .radio_out
                    .put(b)
                    .attachment(messages::time_attachment(at).to_vec())
                    .await;
                if let Err(e) = &sent {
                    warn!(error = %e, "publishing a radio message");
                }
                return match sent {
                    Ok(()) => true,
                    Err(_) => {
                        shell.publish_failed();
                        false
                    }
                };
            }
            Publication::Setpoint(b) => self.setpoint.put(b).await,
            Publication::Telemetry(b) => self.telemetry.put(b).await,
        };
        if let Err(e) = result {
            shell.publish_failed();
            warn!(error = %e, "publishing a setpoint or telemetry");
        }
        false
    }

    /// Puts everything in `outbox`, in order, and leaves it empty.
    async fn put_all(&self, outbox: &mut Vec<Publication>, shell: &mut Shell) {
        for publication in outbox.drain(..) {
            let (publisher, bytes, what) = match publication {
                Publication::Radio(b) => (&self.radio_out, b, "a radio message"),
                Publication::Setpoint(b) => (&self.setpoint, b, "the setpoint"),
                Publication::Telemetry(b) => (&self.telemetry, b, "telemetry"),
            };
            if let Err(e) = publisher.put(bytes).await {
                shell.publish_failed();
                warn!(error = %e, "publishing {what}");
            }
        }
    }
}

/// The shared time as the driver sees it.
#[derive(Debug)]
struct ClockState {
    source: ClockSource,
    /// The last `world/clock` sample, when it arrived.
    anchor: Option<(Clock, Instant)>,
    /// Time never runs backwards for the agent.
    last: Time,
}

impl ClockState {
    fn new(source: ClockSource) -> Self {
        Self {
            source,
            anchor: None,
            last: f64::NEG_INFINITY,
        }
    }

    fn now(&mut self) -> Option<Time> {
        let t = match self.source {
            ClockSource::System { epoch_unix_s } => swarm_time(unix_ns(), epoch_unix_s),
            ClockSource::World | ClockSource::Lockstep => {
                let (clock, at) = self.anchor?;
                clock.time + clock.scale * at.elapsed().as_secs_f64()
            }
        };
        self.last = self.last.max(t);
        Some(self.last)
    }

    /// Shared-clock seconds per wall second.
    fn scale(&self) -> f64 {
        self.anchor.map_or(1.0, |(c, _)| c.scale)
    }

    fn on_sample(&mut self, sample: &Sample, shell: &mut Shell) {
        let bytes = sample.payload().to_bytes();
        match messages::decode::<Clock>(&bytes).and_then(|c| c.check().map(|()| c)) {
            Ok(clock) => {
                if clock.time + 1.0 < self.last {
                    warn!(
                        time = clock.time,
                        last = self.last,
                        "world clock went back; holding time until it catches up"
                    );
                }
                self.anchor = Some((clock, Instant::now()));
            }
            Err(e) => shell.drop_input("clock", e.reason()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn swarm_time_counts_from_the_epoch_in_whole_nanoseconds() {
        let epoch = 1_797_638_400; // 2026-12-17
        let ns = i128::from(epoch) * 1_000_000_000 + 3_600 * 1_000_000_000 + 250_000_000;
        assert_eq!(swarm_time(ns, epoch), 3600.25);
        assert_eq!(swarm_time(i128::from(epoch) * 1_000_000_000, epoch), 0.0);
        assert!(swarm_time(ns - 7_200 * 1_000_000_000, epoch) < 0.0);
    }
}
