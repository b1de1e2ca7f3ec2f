//! What the multi-process tests of the `swarm` package share: the repository and the
//! peer binaries built next to `swarm`.

use std::path::{Path, PathBuf};

pub fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn swarm() -> &'static str {
    env!("CARGO_BIN_EXE_swarm")
}

/// A peer binary next to `swarm`, or a panic saying how to build it.
pub fn peer_binary(name: &str) -> PathBuf {
    let dir = Path::new(swarm()).parent().expect("swarm has a directory");
    let p = dir.join(name);
    assert!(
        p.is_file(),
        "{} is missing: build the peers into the same target dir first \
         (cargo build --release --workspace --bins)",
        p.display()
    );
    p
}
