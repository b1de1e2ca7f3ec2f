//! The files a person writes: scenarios, agent files and gateway files (TOML), parsed
//! from the bytes when they are UTF-8, validated, and turned into what their readers make
//! of them (a validated file must give drones that run).

use std::path::Path;

use protocol::Agent;
use scenario::{AgentFile, Scenario, variant_setup};
use swarm_gateway::autopilot::vehicle::VehicleSession;
use swarm_gateway::bebop::session::BebopSession;
use swarm_gateway::config::{GatewayFile, VehicleConfig, parse_signing_key};
use swarm_gateway::safety::{Fence, Supervisor};

/// Variants whose drones are set up per input (a sweep has many; they differ only by
/// the values already validated).
const VARIANTS_SET_UP: usize = 2;
/// Drones set up per variant.
const DRONES_SET_UP: usize = 4;

/// `Scenario::from_toml_str`, then what a run does with the scenario: its variants, the
/// scenario of a few of them (overrides applied, worlds drawn), their drones' setups and
/// agents. After a NUL byte, the rest is a patch for [`Scenario::patched`] (what a sweep's
/// override or `--motion` applies), and the patched scenario goes the same way.
pub fn scenario_file(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let (document, patch) = match text.split_once('\0') {
        Some((d, p)) => (d, Some(p)),
        None => (text, None),
    };
    let Ok(scenario) = Scenario::from_toml_str(document) else {
        return;
    };
    run_scenario(&scenario);
    if let Some(patch) = patch.and_then(|p| p.parse::<toml::Table>().ok())
        && let Ok(patched) = scenario.patched(&patch)
    {
        run_scenario(&patched);
    }
}

fn run_scenario(scenario: &Scenario) {
    let variants = scenario.variants();
    for variant in variants.iter().take(VARIANTS_SET_UP) {
        let Ok(s) = scenario.for_variant(variant, scenario.seed) else {
            continue;
        };
        let Ok(templates) = s.template_library() else {
            continue;
        };
        for a in s.agents.iter().take(DRONES_SET_UP) {
            if let Ok(setup) = variant_setup(&s, *variant, a.id, &templates) {
                let _ = Agent::new(setup.config, setup.reference);
            }
        }
    }
}

/// `AgentFile::from_toml_str`, then the drone's setup and agent, as `swarm-agent
/// --config` builds them.
pub fn agent_file(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(file) = AgentFile::from_toml_str(text) else {
        return;
    };
    if let Ok(setup) = file.setup() {
        let _ = Agent::new(setup.config, setup.reference);
    }
}

/// `GatewayFile::from_toml_str`, then the gateway's safety core and vehicle session from
/// the validated file; and the bytes as a signing key file (`parse_signing_key`).
pub fn gateway_file(data: &[u8]) {
    let _ = parse_signing_key(data);
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(file) = GatewayFile::from_toml_str(text, Path::new("gateway.toml")) else {
        return;
    };
    let fence = match (file.geofence.min, file.geofence.max) {
        // As `GatewaySetup::load` makes it.
        (Some(min), Some(max)) => Fence {
            min: geom::Vec3::from(min) + geom::Vec3::repeat(file.geofence.margin),
            max: geom::Vec3::from(max) - geom::Vec3::repeat(file.geofence.margin),
        },
        _ => Fence {
            min: geom::Vec3::repeat(-10.0),
            max: geom::Vec3::repeat(10.0),
        },
    };
    let mut supervisor = Supervisor::new(file.safety, fence);
    match file.vehicle {
        VehicleConfig::Mavlink(mavlink) => {
            let mut session = VehicleSession::new(mavlink);
            for k in 0..3 {
                let now = f64::from(k) * 0.05;
                let command = supervisor.command(now);
                session.step(now, command, supervisor.agent_alive(now));
            }
            while session.poll_transmit().is_some() {}
        }
        VehicleConfig::Bebop(bebop) => {
            let mut session = BebopSession::new(bebop);
            session.on_connected(0.0, 1_797_465_600);
            for k in 0..3 {
                let now = f64::from(k) * 0.05;
                let command = supervisor.command(now);
                session.step(now, command, None, supervisor.agent_alive(now));
            }
            while session.poll_transmit().is_some() {}
        }
    }
}
