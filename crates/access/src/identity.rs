//! Who a peer is: the common name of its certificate.

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

/// One process of the swarm, as named by the common name (CN) of its certificate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Identity {
    /// One drone's agent (`agent-<id>`), by its `protocol::AgentId`.
    Agent(u32),
    /// The simulated world, or the ground truth of a real one (`world`).
    World,
    /// The radio emulator (`emulator`).
    Emulator,
    /// The hardware gateway of one drone (`gateway-<id>`), by its agent's id.
    Gateway(u32),
    /// The ground station: references, emergencies, fault injection, monitoring
    /// (`operator`).
    Operator,
}

/// A string that names no identity.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{text:?} is not an identity (agent-<n>, world, emulator, gateway-<n>, operator)")]
pub struct IdentityError {
    pub text: String,
}

impl fmt::Display for Identity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Identity::Agent(id) => write!(f, "agent-{id}"),
            Identity::World => f.write_str("world"),
            Identity::Emulator => f.write_str("emulator"),
            Identity::Gateway(id) => write!(f, "gateway-{id}"),
            Identity::Operator => f.write_str("operator"),
        }
    }
}

impl FromStr for Identity {
    type Err = IdentityError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let bad = || IdentityError { text: text.into() };
        // The number must read back exactly as written ("agent-03" and "agent-+3" would
        // name agent 3 under a second common name).
        let number = |n: &str| -> Result<u32, IdentityError> {
            let id: u32 = n.parse().map_err(|_| bad())?;
            if id.to_string() == n {
                Ok(id)
            } else {
                Err(bad())
            }
        };
        match text {
            "world" => Ok(Identity::World),
            "emulator" => Ok(Identity::Emulator),
            "operator" => Ok(Identity::Operator),
            _ => {
                if let Some(n) = text.strip_prefix("agent-") {
                    number(n).map(Identity::Agent)
                } else if let Some(n) = text.strip_prefix("gateway-") {
                    number(n).map(Identity::Gateway)
                } else {
                    Err(bad())
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identities_format_as_common_names_and_parse_back() {
        for (who, cn) in [
            (Identity::Agent(3), "agent-3"),
            (Identity::Agent(0), "agent-0"),
            (Identity::Agent(u32::MAX), "agent-4294967295"),
            (Identity::World, "world"),
            (Identity::Emulator, "emulator"),
            (Identity::Gateway(12), "gateway-12"),
            (Identity::Operator, "operator"),
        ] {
            assert_eq!(who.to_string(), cn);
            assert_eq!(cn.parse::<Identity>(), Ok(who));
        }
    }

    #[test]
    fn strings_that_name_no_identity_are_typed_errors() {
        for text in [
            "",
            "agent",
            "agent-",
            "agent-x",
            "agent--1",
            "agent-+3",
            "agent-03",
            "agent-4294967296",
            "Agent-3",
            "gateway",
            "gateway-1.5",
            "worlds",
            " world",
            "operator\n",
            "agent-3/../world",
        ] {
            let err = text.parse::<Identity>().unwrap_err();
            assert_eq!(err.text, text);
        }
    }
}
