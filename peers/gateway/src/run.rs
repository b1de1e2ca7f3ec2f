//! The gateway's loop: the vehicle link, the safety core and the vehicle session on one
//! ticker at the setpoint rate ([`drive`], channels in and out, no Zenoh), and the Zenoh
//! wiring around it ([`run`]). A Bebop has its own loop on the same channels
//! ([`drive_bebop`], [`run_bebop`]).
//!
//! On shutdown (SIGTERM, Ctrl-C) a flying vehicle is landed first: the loop goes on
//! until it is on the ground (at most [`SHUTDOWN_LAND_TIMEOUT_S`]); a second signal
//! ends it at once.

use std::future::Future;
use std::time::Instant;

use thiserror::Error;
use tokio::sync::mpsc;
use tracing::{info, warn};
use transport::keys::Keys;
use transport::messages::{self, Pose, Setpoint};

use crate::autopilot::codec::Codec;
use crate::autopilot::link::{Framing, Link};
use crate::autopilot::vehicle::{Phase, VehicleEvent, VehicleSession};
pub use crate::bebop::drive_bebop;
use crate::config::{
    BebopSetup, GatewaySetup, MocapConfig, MocapForward, MocapSource, VehicleSetup, parse_url,
};
use crate::messages::{GatewayState, MocapPose};
use crate::natnet_source;
use crate::safety::{Emergency, SafetyMode, Supervisor};

pub const SHUTDOWN_LAND_TIMEOUT_S: f64 = 30.0;
/// How long a shutdown waits, once landed, for the autopilot to disarm itself.
pub const DISARM_GRACE_S: f64 = 5.0;
/// State reports per second.
const STATE_RATE: f64 = 2.0;

/// What reaches the loop from the swarm.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    Setpoint(Setpoint),
    Emergency(Emergency),
    Mocap(MocapPose),
    /// A sample that did not decode (counted).
    Rejected,
    /// Land, then stop.
    Shutdown,
}

/// What the loop gives the swarm.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    Pose(Pose),
    State(Box<GatewayState>),
}

#[derive(Debug, Error)]
pub enum GatewayError {
    #[error("vehicle link {url}")]
    Link {
        url: String,
        #[source]
        source: std::io::Error,
    },
    #[error("vehicle url {url}: {reason}")]
    Url { url: String, reason: &'static str },
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Session(#[from] transport::SessionError),
    #[error(transparent)]
    Mocap(#[from] natnet_source::NatNetSourceError),
}

fn decode_setpoint(bytes: &[u8]) -> Input {
    match messages::decode::<Setpoint>(bytes) {
        Ok(s) => Input::Setpoint(s),
        Err(_) => Input::Rejected,
    }
}

/// The pose of a motion-capture sample, its velocity the difference from the previous
/// pose (a motion-capture system streams positions only); the previous velocity when the
/// samples are too close or too far apart in time to differentiate.
pub(crate) fn pose_of_mocap(previous: Option<&Pose>, m: &MocapPose) -> Pose {
    let velocity = previous
        .map(|p| {
            let dt = m.time - p.time;
            if dt > 1e-3 && dt < 0.5 {
                (m.position - p.position) / dt
            } else {
                p.velocity
            }
        })
        .unwrap_or_else(geom::Vec3::zeros);
    Pose {
        time: m.time,
        position: m.position,
        velocity,
    }
}

/// An operator's emergency command into the safety core, logged when it changes the mode.
pub(crate) fn on_emergency(supervisor: &mut Supervisor, e: Emergency) {
    let before = supervisor.mode();
    supervisor.on_emergency(e);
    if supervisor.mode() != before {
        warn!(?e, "emergency");
    }
}

/// The swarm's time of a local instant: seconds since the epoch when there is one, the
/// gateway's own seconds otherwise.
pub(crate) fn swarm_now(epoch: Option<u64>, start: Instant, local: f64) -> f64 {
    match epoch {
        Some(e) => {
            let ns = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos() as i128)
                .unwrap_or(0);
            transport::swarm_time(ns, e)
        }
        None => local.max(start.elapsed().as_secs_f64()),
    }
}

/// Runs the vehicle until `Input::Shutdown` (or the inputs close) and it is on the ground.
/// Returns the last state report.
pub async fn drive(
    setup: GatewaySetup,
    link: Link,
    mut inputs: mpsc::Receiver<Input>,
    outputs: mpsc::Sender<Output>,
) -> GatewayState {
    let mut link = link;
    let start = Instant::now();
    let local = |start: Instant| start.elapsed().as_secs_f64();
    let mut supervisor = Supervisor::new(setup.safety, setup.fence);
    let mut session = VehicleSession::new(setup.mavlink.clone());
    let mut codec = Codec::new(
        setup.mavlink.system_id,
        setup.mavlink.component_id,
        setup.signing_key,
    );
    let mocap_is_pose = !matches!(setup.mocap.source, MocapSource::None);
    let mut ticker = tokio::time::interval(std::time::Duration::from_secs_f64(
        1.0 / setup.mavlink.setpoint_rate,
    ));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut buf = vec![0u8; 65536];
    let mut rejected_zenoh = 0u64;
    let mut last_state = f64::NEG_INFINITY;
    let mut stopping_since: Option<f64> = None;
    let mut landed_since: Option<f64> = None;
    let mut inputs_open = true;
    loop {
        tokio::select! {
            r = link.recv(&mut buf) => match r {
                Ok(n) => {
                    codec.push(&buf[..n]);
                    let now = local(start);
                    while let Some(frame) = codec.next_frame() {
                        let Ok((header, message)) = frame else { continue };
                        if let Some(VehicleEvent::Position { position, velocity }) = session.handle(now, header, &message) {
                            let pose = Pose { time: swarm_now(setup.epoch_unix_s, start, now), position, velocity };
                            if !mocap_is_pose {
                                supervisor.on_pose(pose);
                                let _ = outputs.try_send(Output::Pose(pose));
                            }
                        }
                    }
                    if link.framing() == Framing::Datagram {
                        codec.discard_partial();
                    }
                }
                Err(e) => tracing::debug!(error = %e, "vehicle link"),
            },
            input = inputs.recv(), if inputs_open => match input {
                Some(Input::Setpoint(s)) => supervisor.on_setpoint(local(start), s),
                Some(Input::Emergency(e)) => on_emergency(&mut supervisor, e),
                Some(Input::Mocap(m)) => {
                    let now = local(start);
                    if m.is_finite() {
                        let pose = pose_of_mocap(supervisor.pose(), &m);
                        supervisor.on_pose(pose);
                        let _ = outputs.try_send(Output::Pose(pose));
                        match setup.mocap.forward {
                            MocapForward::None => {}
                            MocapForward::VisionPositionEstimate => session.forward_mocap(now, &m, false),
                            MocapForward::Odometry => session.forward_mocap(now, &m, true),
                        }
                    } else {
                        rejected_zenoh += 1;
                    }
                }
                Some(Input::Rejected) => rejected_zenoh += 1,
                Some(Input::Shutdown) | None => {
                    inputs_open = false;
                    stopping_since = Some(local(start));
                    if session.state().armed || matches!(session.phase(), Phase::Climbing | Phase::Flying | Phase::TakingOff) {
                        info!("stopping: landing the vehicle first");
                        supervisor.on_emergency(Emergency::Land);
                    }
                }
            },
            _ = ticker.tick() => {
                let now = local(start);
                link.maintain().await;
                if session.ready() {
                    supervisor.on_ready(now);
                }
                let command = supervisor.command(now);
                session.step(now, command, supervisor.agent_alive(now));
                while let Some(m) = session.poll_transmit() {
                    let bytes = codec.encode(&m);
                    if let Err(e) = link.send(bytes).await {
                        tracing::debug!(error = %e, "vehicle link send");
                    }
                }
                if now - last_state >= 1.0 / STATE_RATE {
                    last_state = now;
                    let state = state_report(&setup, &session, &supervisor, &codec, &link, rejected_zenoh, swarm_now(setup.epoch_unix_s, start, now), now);
                    let _ = outputs.try_send(Output::State(Box::new(state)));
                }
                if let Some(since) = stopping_since {
                    // Landed is on the ground; down is disarmed too (PX4 disarms 2 s after
                    // touching down), or landed for DISARM_GRACE_S on a stack that waits.
                    let armed = session.state().armed;
                    if *session.phase() != Phase::Landed {
                        landed_since = None;
                    } else if landed_since.is_none() {
                        landed_since = Some(now);
                    }
                    let landed_long = landed_since.is_some_and(|t| now - t > DISARM_GRACE_S);
                    let down = !armed && !matches!(session.phase(), Phase::Landing)
                        || *session.phase() == Phase::Landed && (!armed || landed_long)
                        || matches!(session.phase(), Phase::WaitingForHeartbeat | Phase::WaitingForAgent | Phase::Failed(_));
                    if down || now - since > SHUTDOWN_LAND_TIMEOUT_S || !session.link_up(now) {
                        return state_report(&setup, &session, &supervisor, &codec, &link, rejected_zenoh, swarm_now(setup.epoch_unix_s, start, now), now);
                    }
                }
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn state_report(
    setup: &GatewaySetup,
    session: &VehicleSession,
    supervisor: &Supervisor,
    codec: &Codec,
    link: &Link,
    rejected_zenoh: u64,
    time: f64,
    now: f64,
) -> GatewayState {
    let mut counters = codec.counters.clone();
    counters.reconnects = link.reconnects();
    counters.rejected_setpoints = supervisor.rejected_setpoints;
    counters.rejected_zenoh = rejected_zenoh;
    let s = session.state();
    GatewayState {
        time,
        agent: setup.agent,
        link_up: session.link_up(now),
        stack: session.stack().map(|s| s.name().to_string()),
        phase: session.phase().name(),
        safety: supervisor.mode(),
        armed: s.armed,
        landed_state: s.landed_state,
        battery_voltage: s.battery_voltage,
        battery_remaining: s.battery_remaining,
        setpoint_age: supervisor.setpoint_age(now),
        counters,
    }
}

/// The gateway as a Zenoh peer until `shutdown` resolves (and the vehicle has landed).
pub async fn run(
    setup: GatewaySetup,
    session: &zenoh::Session,
    shutdown: impl Future<Output = ()>,
) -> Result<GatewayState, GatewayError> {
    run_sealed(setup, session, None, shutdown).await
}

/// [`run`], in a closed swarm: the vehicle is flown only by setpoints sealed by its own
/// agent, fresh and new (crate `seal`, on the swarm's clock); the others are rejected
/// and counted as the undecodable ones are.
pub async fn run_sealed(
    setup: GatewaySetup,
    session: &zenoh::Session,
    setpoint_opener: Option<seal::Opener>,
    shutdown: impl Future<Output = ()>,
) -> Result<GatewayState, GatewayError> {
    let url = setup.mavlink.url.clone();
    let parsed = parse_url(&url).map_err(|reason| GatewayError::Url {
        url: url.clone(),
        reason,
    })?;
    let link = Link::open(&parsed)
        .await
        .map_err(|source| GatewayError::Link {
            url: url.clone(),
            source,
        })?;
    info!(agent = setup.agent, url = %url, local = ?link.local_addr(), "gateway running");
    let wiring = Wiring {
        agent: setup.agent,
        swarm_id: setup.swarm_id,
        epoch_unix_s: setup.epoch_unix_s,
        mocap: setup.mocap.clone(),
    };
    serve(
        wiring,
        session,
        setpoint_opener,
        shutdown,
        move |rx, out_tx| tokio::spawn(drive(setup, link, rx, out_tx)),
    )
    .await
}

/// [`run_sealed`] or [`run_bebop_sealed`], as the gateway file's vehicle is.
pub async fn run_vehicle_sealed(
    setup: VehicleSetup,
    session: &zenoh::Session,
    setpoint_opener: Option<seal::Opener>,
    shutdown: impl Future<Output = ()>,
) -> Result<GatewayState, GatewayError> {
    match setup {
        VehicleSetup::Mavlink(s) => run_sealed(s, session, setpoint_opener, shutdown).await,
        VehicleSetup::Bebop(s) => run_bebop_sealed(s, session, setpoint_opener, shutdown).await,
    }
}

/// [`run`] for a Bebop ([`drive_bebop`]).
pub async fn run_bebop(
    setup: BebopSetup,
    session: &zenoh::Session,
    shutdown: impl Future<Output = ()>,
) -> Result<GatewayState, GatewayError> {
    run_bebop_sealed(setup, session, None, shutdown).await
}

/// [`run_sealed`] for a Bebop ([`drive_bebop`]).
pub async fn run_bebop_sealed(
    setup: BebopSetup,
    session: &zenoh::Session,
    setpoint_opener: Option<seal::Opener>,
    shutdown: impl Future<Output = ()>,
) -> Result<GatewayState, GatewayError> {
    let port = setup.bebop.d2c_port;
    let socket = crate::bebop::bind_d2c(port)
        .await
        .map_err(|source| GatewayError::Link {
            url: format!("udp:0.0.0.0:{port}"),
            source,
        })?;
    info!(agent = setup.agent, address = %setup.bebop.address, local = ?socket.local_addr(), "gateway running");
    let wiring = Wiring {
        agent: setup.agent,
        swarm_id: setup.swarm_id,
        epoch_unix_s: setup.epoch_unix_s,
        mocap: setup.mocap.clone(),
    };
    serve(
        wiring,
        session,
        setpoint_opener,
        shutdown,
        move |rx, out_tx| tokio::spawn(drive_bebop(setup, socket, rx, out_tx)),
    )
    .await
}

/// What the Zenoh side needs of a setup, whatever the vehicle.
struct Wiring {
    agent: protocol::AgentId,
    swarm_id: u32,
    epoch_unix_s: Option<u64>,
    mocap: MocapConfig,
}

/// The Zenoh subscriptions and publications around a vehicle loop started by `start`
/// (given the loop's input and output channels), until `shutdown` and the landing.
async fn serve(
    setup: Wiring,
    session: &zenoh::Session,
    setpoint_opener: Option<seal::Opener>,
    shutdown: impl Future<Output = ()>,
    start: impl FnOnce(
        mpsc::Receiver<Input>,
        mpsc::Sender<Output>,
    ) -> tokio::task::JoinHandle<GatewayState>,
) -> Result<GatewayState, GatewayError> {
    let keys = Keys::new(setup.swarm_id);
    let agent = setup.agent;
    let zerr = |e: zenoh::Error| GatewayError::Zenoh(e.to_string());
    let (tx, rx) = mpsc::channel::<Input>(256);
    let (out_tx, mut out_rx) = mpsc::channel::<Output>(256);

    let t = tx.clone();
    let opener = setpoint_opener.map(std::sync::Mutex::new);
    let (epoch, started) = (setup.epoch_unix_s, Instant::now());
    let _setpoints = session
        .declare_subscriber(keys.setpoint(agent))
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            let now = swarm_now(epoch, started, started.elapsed().as_secs_f64());
            // A poisoned lock only means another callback panicked.
            let mut opener = opener
                .as_ref()
                .map(|o| o.lock().unwrap_or_else(|e| e.into_inner()));
            let input = match seal::open_if_sealed(opener.as_deref_mut(), &bytes, now, Some(agent))
            {
                Ok(setpoint) => decode_setpoint(setpoint),
                Err(e) => {
                    tracing::debug!(error = %e, "sealed setpoint refused");
                    Input::Rejected
                }
            };
            let _ = t.try_send(input);
        })
        .await
        .map_err(zerr)?;
    let mut emergency_subs = Vec::new();
    for key in [keys.emergency(agent), keys.emergency_all()] {
        let t = tx.clone();
        emergency_subs.push(
            session
                .declare_subscriber(key)
                .callback(move |sample| {
                    let input = match messages::decode::<Emergency>(&sample.payload().to_bytes()) {
                        Ok(e) => Input::Emergency(e),
                        Err(_) => Input::Rejected,
                    };
                    // An emergency must not be lost to a full queue: wait for room.
                    let t = t.clone();
                    tokio::spawn(async move {
                        let _ = t.send(input).await;
                    });
                })
                .await
                .map_err(zerr)?,
        );
    }
    let mut natnet = None;
    let mut forward = None;
    let _mocap = match &setup.mocap.source {
        MocapSource::Zenoh { key } => {
            let t = tx.clone();
            let key = key.clone().unwrap_or_else(|| keys.mocap(agent));
            Some(
                session
                    .declare_subscriber(key)
                    .callback(move |sample| {
                        let input =
                            match messages::decode::<MocapPose>(&sample.payload().to_bytes()) {
                                Ok(m) => Input::Mocap(m),
                                Err(_) => Input::Rejected,
                            };
                        let _ = t.try_send(input);
                    })
                    .await
                    .map_err(zerr)?,
            )
        }
        MocapSource::Natnet(config) => {
            // The receiver task ends when its socket setup fails (an error for the
            // whole gateway, below) or when the forwarding task drops its channel.
            let (pose_tx, mut pose_rx) = mpsc::channel::<MocapPose>(64);
            let clock = move || swarm_now(epoch, started, started.elapsed().as_secs_f64());
            natnet = Some(tokio::spawn(natnet_source::run(
                config.clone(),
                clock,
                pose_tx,
                natnet_source::NatNetStatus::default(),
            )));
            let t = tx.clone();
            forward = Some(tokio::spawn(async move {
                while let Some(pose) = pose_rx.recv().await {
                    if t.send(Input::Mocap(pose)).await.is_err() {
                        break;
                    }
                }
            }));
            None
        }
        MocapSource::None => None,
    };
    let pose_pub = session
        .declare_publisher(keys.pose(agent))
        .await
        .map_err(zerr)?;
    let state_pub = session
        .declare_publisher(keys.gateway_state(agent))
        .await
        .map_err(zerr)?;
    let driver = start(rx, out_tx);
    tokio::pin!(shutdown);
    let mut stopping = false;
    loop {
        tokio::select! {
            out = out_rx.recv() => match out {
                Some(Output::Pose(p)) => {
                    let _ = pose_pub.put(messages::encode(&p)).await;
                }
                Some(Output::State(s)) => {
                    let _ = state_pub.put(messages::encode(&*s)).await;
                }
                None => break,
            },
            r = async { natnet.as_mut().unwrap().await }, if natnet.is_some() => {
                natnet = None;
                match r {
                    Ok(Err(e)) => {
                        // No pose without the stream: the vehicle never leaves the
                        // ground, or lands (the watchdog); stop with the reason.
                        let _ = tx.send(Input::Shutdown).await;
                        if let Some(f) = forward.take() {
                            f.abort();
                        }
                        let _ = driver.await;
                        return Err(GatewayError::Mocap(e));
                    }
                    Ok(Ok(())) => {}
                    Err(e) => warn!(error = %e, "natnet receiver task"),
                }
            }
            () = &mut shutdown, if !stopping => {
                stopping = true;
                let _ = tx.send(Input::Shutdown).await;
                let t = tx.clone();
                tokio::spawn(async move {
                    transport::shutdown_signal().await;
                    warn!("second signal: stopping without waiting for the landing");
                    drop(t);
                    std::process::exit(130);
                });
            }
        }
    }
    if let Some(f) = forward {
        f.abort();
    }
    if let Some(n) = natnet {
        n.abort();
    }
    let state = driver
        .await
        .map_err(|e| GatewayError::Zenoh(format!("gateway task: {e}")))?;
    if state.safety != SafetyMode::NotReady {
        info!(phase = %state.phase, "vehicle left");
    }
    Ok(state)
}
