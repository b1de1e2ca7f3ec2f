//! Where the peer binaries are: next to the executable that launches them, as
//! `cargo build --release --workspace` puts them.

use std::path::{Path, PathBuf};

use crate::LaunchError;

/// The peer binaries of a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Binaries {
    /// `swarm-sim`, the world.
    pub world: PathBuf,
    /// `net-emulator`, the radio.
    pub emulator: PathBuf,
    /// `swarm-agent`, one per drone.
    pub agent: PathBuf,
}

impl Binaries {
    /// The peer binaries next to the running executable.
    pub fn next_to_current_exe() -> Result<Self, LaunchError> {
        let exe = std::env::current_exe().map_err(LaunchError::CurrentExe)?;
        Self::next_to(&exe)
    }

    /// The peer binaries in the directory of `exe`; each must exist.
    pub fn next_to(exe: &Path) -> Result<Self, LaunchError> {
        let dir = exe.parent().unwrap_or_else(|| Path::new("."));
        let find = |name: &str| {
            let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
            if path.is_file() {
                Ok(path)
            } else {
                Err(LaunchError::MissingBinary {
                    path,
                    beside: exe.to_path_buf(),
                })
            }
        };
        Ok(Self {
            world: find("swarm-sim")?,
            emulator: find("net-emulator")?,
            agent: find("swarm-agent")?,
        })
    }
}
