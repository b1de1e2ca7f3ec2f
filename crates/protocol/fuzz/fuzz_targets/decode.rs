//! Arbitrary bytes into the wire decoder and into an agent: neither may panic.
//!
//! Run from `crates/protocol`: `cargo +nightly fuzz run decode`.

#![no_main]

use geom::Vec3;
use libfuzzer_sys::fuzz_target;
use protocol::{Agent, AgentConfig, Input, Reference, wire};

fuzz_target!(|data: &[u8]| {
    let _ = wire::decode(data, 0);
    let reference = Reference::Fixed {
        position: Vec3::new(14.0, 8.0, 6.0),
    };
    let Ok(mut agent) = Agent::new(AgentConfig::with_defaults(2, vec![1, 2, 3]), reference) else {
        return;
    };
    agent.handle(Input::Tick { now: 0.0 });
    agent.handle(Input::Message { now: 0.01, bytes: data });
    agent.handle(Input::Tick { now: 1.5 });
    while agent.poll_output().is_some() {}
});
