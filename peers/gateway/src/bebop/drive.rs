//! The Bebop gateway's loop: the discovery handshake (TCP), the ARSDK frames (UDP), the
//! safety core and the [`BebopSession`] on one ticker at the PCMD rate, channels in and
//! out as [`crate::run::drive`] has them, so the Zenoh wiring serves both.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use arsdk::discovery::{self, ConnectionRequest, MAX_RESPONSE_LEN};
use arsdk::{FlyingState, discovery::DiscoveryError};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use tracing::{info, warn};

use super::control::{Measured, yaw_of};
use super::session::{BebopSession, Phase};
use crate::config::BebopSetup;
use crate::messages::{GatewayState, LinkCounters};
use crate::run::{Input, Output, SHUTDOWN_LAND_TIMEOUT_S, on_emergency, pose_of_mocap, swarm_now};
use crate::safety::{Emergency, Supervisor};

/// State reports per second.
const STATE_RATE: f64 = 2.0;
/// The handshake's budget, and the pause before the next after a failure.
const HANDSHAKE_TIMEOUT_S: f64 = 2.0;
const HANDSHAKE_RETRY_S: f64 = 1.0;
/// A motion-capture pose older than this (local seconds) is not flown on: hover.
const MOCAP_STALE_S: f64 = 0.3;
/// What the drone's controller list shows.
const CONTROLLER_NAME: &str = "swarm-gateway";

/// Why a handshake failed.
#[derive(Debug, thiserror::Error)]
enum HandshakeError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("no answer within {HANDSHAKE_TIMEOUT_S} s")]
    Timeout,
    #[error(transparent)]
    Refused(#[from] DiscoveryError),
    #[error("{0}: no address")]
    Resolve(String),
}

/// The TCP handshake: our request, the drone's answer; the drone's c2d address.
async fn handshake(host: String, port: u16, d2c_port: u16) -> Result<SocketAddr, HandshakeError> {
    let work = async {
        let target = tokio::net::lookup_host((host.as_str(), port))
            .await?
            .next()
            .ok_or_else(|| HandshakeError::Resolve(host.clone()))?;
        let mut tcp = TcpStream::connect(target).await?;
        tcp.write_all(&ConnectionRequest::new(CONTROLLER_NAME, d2c_port).to_bytes())
            .await?;
        let mut answer = Vec::with_capacity(512);
        let mut chunk = [0u8; 512];
        loop {
            let n = tcp.read(&mut chunk).await?;
            answer.extend_from_slice(&chunk[..n]);
            if n == 0 || discovery::response_complete(&answer) || answer.len() > MAX_RESPONSE_LEN {
                break;
            }
        }
        let response = discovery::parse_response(&answer)?;
        // `parse_response` refuses an answer without a port.
        let c2d = response.c2d_port.unwrap_or_default();
        Ok(SocketAddr::new(target.ip(), c2d))
    };
    tokio::time::timeout(Duration::from_secs_f64(HANDSHAKE_TIMEOUT_S), work)
        .await
        .map_err(|_| HandshakeError::Timeout)?
}

fn unix_now() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0)
}

/// Our UDP socket for the drone's frames, on `vehicle.d2c_port` (0: any free port).
pub async fn bind_d2c(port: u16) -> std::io::Result<UdpSocket> {
    UdpSocket::bind(("0.0.0.0", port)).await
}

/// Runs the Bebop until `Input::Shutdown` (or the inputs close) and it is on the
/// ground. `socket` receives the drone's frames (see [`bind_d2c`]); its port is the one
/// announced in the handshake. Returns the last state report.
pub async fn drive_bebop(
    setup: BebopSetup,
    socket: UdpSocket,
    mut inputs: mpsc::Receiver<Input>,
    outputs: mpsc::Sender<Output>,
) -> GatewayState {
    let start = Instant::now();
    let local = |start: Instant| start.elapsed().as_secs_f64();
    let mut supervisor = Supervisor::new(setup.safety, setup.fence);
    let mut session = BebopSession::new(setup.bebop.clone());
    let d2c_port = socket.local_addr().map(|a| a.port()).unwrap_or_default();
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / setup.bebop.pcmd_rate));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut buf = vec![0u8; 65536];
    let mut drone: Option<SocketAddr> = None;
    let mut discovering: Option<JoinHandle<Result<SocketAddr, HandshakeError>>> = None;
    let mut next_handshake_at = 0.0;
    let mut mocap: Option<(Measured, f64)> = None;
    let mut rejected_zenoh = 0u64;
    let mut foreign_datagrams = 0u64;
    let mut last_state = f64::NEG_INFINITY;
    let mut last_shown = None;
    let mut stopping_since: Option<f64> = None;
    let mut inputs_open = true;
    info!(d2c_port, address = %setup.bebop.address, "bebop gateway");
    loop {
        tokio::select! {
            done = async {
                match discovering.as_mut() {
                    Some(task) => task.await,
                    None => std::future::pending().await,
                }
            }, if discovering.is_some() => {
                discovering = None;
                let now = local(start);
                match done {
                    Ok(Ok(addr)) => {
                        info!(%addr, "bebop connected");
                        drone = Some(addr);
                        session.on_connected(now, unix_now());
                    }
                    Ok(Err(e)) => {
                        tracing::debug!(error = %e, "bebop handshake");
                        next_handshake_at = now + HANDSHAKE_RETRY_S;
                    }
                    Err(e) => {
                        warn!(error = %e, "bebop handshake task");
                        next_handshake_at = now + HANDSHAKE_RETRY_S;
                    }
                }
            },
            r = socket.recv_from(&mut buf) => match r {
                Ok((n, from)) => {
                    if drone.is_some_and(|d| d.ip() == from.ip()) {
                        session.handle_datagram(local(start), &buf[..n]);
                    } else {
                        foreign_datagrams += 1;
                    }
                }
                Err(e) => tracing::debug!(error = %e, "bebop link"),
            },
            input = inputs.recv(), if inputs_open => match input {
                Some(Input::Setpoint(s)) => supervisor.on_setpoint(local(start), s),
                Some(Input::Emergency(e)) => on_emergency(&mut supervisor, e),
                Some(Input::Mocap(m)) => {
                    if m.is_finite() {
                        let pose = pose_of_mocap(supervisor.pose(), &m);
                        supervisor.on_pose(pose);
                        let _ = outputs.try_send(Output::Pose(pose));
                        let measured = Measured { position: m.position, velocity: pose.velocity, yaw: yaw_of(m.attitude) };
                        mocap = Some((measured, local(start)));
                    } else {
                        rejected_zenoh += 1;
                    }
                }
                Some(Input::Rejected) => rejected_zenoh += 1,
                Some(Input::Shutdown) | None => {
                    inputs_open = false;
                    stopping_since = Some(local(start));
                    if session.airborne() {
                        info!("stopping: landing the drone first");
                        supervisor.on_emergency(Emergency::Land);
                    }
                }
            },
            _ = ticker.tick() => {
                let now = local(start);
                if session.needs_discovery() && discovering.is_none() && now >= next_handshake_at {
                    let (host, port) = (setup.bebop.address.clone(), setup.bebop.discovery_port);
                    discovering = Some(tokio::spawn(handshake(host, port, d2c_port)));
                }
                if session.ready() {
                    supervisor.on_ready(now);
                }
                let command = supervisor.command(now);
                let fresh = mocap.as_ref().filter(|(_, at)| now - at <= MOCAP_STALE_S).map(|(m, _)| m);
                session.step(now, command, fresh, supervisor.agent_alive(now));
                if let Some(addr) = drone {
                    while let Some(datagram) = session.poll_transmit() {
                        if let Err(e) = socket.send_to(&datagram, addr).await {
                            tracing::debug!(error = %e, "bebop link send");
                        }
                    }
                }
                // At the state rate, and at once when the phase or the link changes.
                let shown = (session.phase(), session.link_up(now));
                if now - last_state >= 1.0 / STATE_RATE || last_shown != Some(shown) {
                    last_state = now;
                    last_shown = Some(shown);
                    let state = state_report(&setup, &session, &supervisor, foreign_datagrams, rejected_zenoh, swarm_now(setup.epoch_unix_s, start, now), now);
                    let _ = outputs.try_send(Output::State(Box::new(state)));
                }
                if let Some(since) = stopping_since {
                    let down = !session.airborne()
                        || matches!(session.phase(), Phase::Landed | Phase::MotorsCut) && !matches!(session.state().flying, Some(FlyingState::Landing));
                    if down || now - since > SHUTDOWN_LAND_TIMEOUT_S || !session.link_up(now) {
                        return state_report(&setup, &session, &supervisor, foreign_datagrams, rejected_zenoh, swarm_now(setup.epoch_unix_s, start, now), now);
                    }
                }
            }
        }
    }
}

/// MAVLink's `MAV_LANDED_STATE` for a Bebop flying state, so that state reports read
/// alike for both kinds of vehicle.
fn landed_state(f: Option<FlyingState>) -> u8 {
    match f {
        Some(FlyingState::Landed | FlyingState::Emergency) => 1,
        Some(FlyingState::Hovering | FlyingState::Flying) => 2,
        Some(FlyingState::TakingOff | FlyingState::UserTakeOff | FlyingState::MotorRamping) => 3,
        Some(FlyingState::Landing | FlyingState::EmergencyLanding) => 4,
        Some(FlyingState::Other(_)) | None => 0,
    }
}

#[allow(clippy::too_many_arguments)]
fn state_report(
    setup: &BebopSetup,
    session: &BebopSession,
    supervisor: &Supervisor,
    foreign_datagrams: u64,
    rejected_zenoh: u64,
    time: f64,
    now: f64,
) -> GatewayState {
    let n = session.network_counters();
    let c = &session.counters;
    let counters = LinkCounters {
        frames_in: n.frames_in,
        frames_out: n.frames_out,
        unknown_message: c.unknown,
        // Datagrams from another address than the drone's count as malformed too.
        malformed: n.bad_frames + c.malformed + foreign_datagrams,
        garbage_bytes: n.garbage_bytes,
        reconnects: c.handshakes.saturating_sub(1),
        rejected_setpoints: supervisor.rejected_setpoints,
        rejected_zenoh,
        ..LinkCounters::default()
    };
    let s = session.state();
    GatewayState {
        time,
        agent: setup.agent,
        link_up: session.link_up(now),
        stack: Some("bebop".into()),
        phase: session.phase().name().into(),
        safety: supervisor.mode(),
        armed: session.airborne(),
        landed_state: landed_state(s.flying),
        battery_voltage: None,
        battery_remaining: s.battery_percent.map(|p| p.min(100) as i8),
        setpoint_age: supervisor.setpoint_age(now),
        counters,
    }
}
