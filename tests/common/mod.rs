//! What the multi-process tests of the `swarm` package share: the repository and the
//! peer binaries built next to `swarm`, and a guard that stops the processes a test
//! started.

// Each test binary compiles this module and uses part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

pub fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn swarm() -> &'static str {
    env!("CARGO_BIN_EXE_swarm")
}

/// A fresh, empty directory for one test's files: `swarm-<suite>-<name>-<pid>` in the
/// system's temporary directory (what a run of the same process left there is removed).
pub fn tempdir(suite: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("swarm-{suite}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// A file's text, or a panic naming the file.
pub fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every text of an SVG, as a reader sees it (panics on a document that is not XML).
pub fn svg_texts(svg: &str) -> std::collections::BTreeSet<String> {
    let doc = roxmltree::Document::parse(svg).expect("well-formed SVG");
    doc.descendants()
        .filter(|n| n.has_tag_name("text"))
        .filter_map(|n| n.text().map(|t| t.trim().to_string()))
        .collect()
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

/// Processes of a test, stopped on drop (also when the test fails): SIGTERM first, so
/// that each stops its own children and writes what it writes at the end, then SIGKILL
/// after 5 s.
#[derive(Default)]
pub struct Children(pub Vec<std::process::Child>);

impl Children {
    /// Starts `cmd`; its pid.
    pub fn spawn(&mut self, cmd: &mut std::process::Command) -> u32 {
        let child = cmd.spawn().expect("spawn");
        let pid = child.id();
        self.0.push(child);
        pid
    }

    /// Waits for the first child to exit (the one the others serve), within `limit`.
    pub fn wait_first(&mut self, limit: std::time::Duration) -> std::process::ExitStatus {
        let start = std::time::Instant::now();
        loop {
            if let Some(s) = self.0[0].try_wait().expect("try_wait") {
                return s;
            }
            assert!(
                start.elapsed() < limit,
                "the first process did not end in {limit:?}"
            );
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }

    pub fn terminate(&mut self) {
        for c in &mut self.0 {
            if c.try_wait().ok().flatten().is_none() {
                let _ = std::process::Command::new("kill")
                    .args(["-TERM", &c.id().to_string()])
                    .status();
            }
        }
        for c in &mut self.0 {
            let until = std::time::Instant::now() + std::time::Duration::from_secs(5);
            while c.try_wait().ok().flatten().is_none() && std::time::Instant::now() < until {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.terminate();
    }
}
