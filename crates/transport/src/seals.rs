//! A closed swarm's seals, made from its credentials directory (`swarm keys`, crate
//! `access`): each agent's own key seals what it sends, and the roster's agent keys open
//! what the others sent. Every peer that reads radio frames or setpoints builds its
//! opener here, so that all of them believe the same senders under the same rules.

use std::path::Path;

use access::{AccessError, Identity, Keyring};
use protocol::AgentId;
use seal::{Channel, Freshness, Opener, RateLimit, Sealer};

use crate::shell::Seals;

/// The agents' keys of the roster, by agent id.
fn agent_keys(keyring: &Keyring) -> Vec<(AgentId, ed25519_dalek::VerifyingKey)> {
    keyring
        .iter()
        .filter_map(|(who, key)| match who {
            Identity::Agent(id) => Some((*id, *key)),
            _ => None,
        })
        .collect()
}

/// Opens `channel`'s frames from every agent of the roster in `dir`.
pub fn opener(dir: &Path, swarm: u32, channel: Channel) -> Result<Opener, AccessError> {
    let keyring = Keyring::load(dir)?;
    Ok(Opener::new(
        swarm,
        channel,
        agent_keys(&keyring),
        Freshness::default(),
        RateLimit::default(),
    ))
}

/// Agent `agent`'s seals: its signing key, and an opener of the others' radio frames.
pub fn agent_seals(dir: &Path, swarm: u32, agent: AgentId) -> Result<Seals, AccessError> {
    let key = access::load_signing_key(dir, &Identity::Agent(agent))?;
    Ok(Seals {
        sealer: Sealer::new(swarm, agent, seal::boot_from_system_clock(), key),
        radio: opener(dir, swarm, Channel::Radio)?,
        swarm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_agents_seals_open_at_another_agent_and_nowhere_else() {
        let swarm = access::Swarm::new(9, &[0, 1, 2], &[]).unwrap();
        let creds = access::TempCredentials::new(&swarm).unwrap();
        let mut a0 = agent_seals(creds.path(), 9, 0).unwrap();
        let mut a1 = agent_seals(creds.path(), 9, 1).unwrap();
        let frame = a0.sealer.seal(Channel::Radio, 1.0, b"round").unwrap();
        assert_eq!(a1.radio.open(&frame, 1.0, None).unwrap().payload, b"round");
        // Another swarm's opener, and a setpoint opener, refuse it.
        let mut other = opener(creds.path(), 10, Channel::Radio).unwrap();
        assert!(other.open(&frame, 1.0, None).is_err());
        let mut setpoints = opener(creds.path(), 9, Channel::Setpoint).unwrap();
        assert!(setpoints.open(&frame, 1.0, None).is_err());
        // A directory without the agent's key is a typed error.
        assert!(agent_seals(creds.path(), 9, 7).is_err());
    }
}
