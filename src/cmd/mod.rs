//! One module per subcommand.

pub mod bench;
pub mod bench_formation;
pub mod fault;
pub mod formation;
pub mod keys;
pub mod progress;
pub mod region;
pub mod report;
pub mod run;
pub mod scale;
pub mod tables;
pub mod zenoh_run;

use std::io::Write;

/// Prints `text` and a newline on stdout. A closed pipe (`swarm ... | head`) ends the
/// output quietly instead of panicking as `println!` would.
pub fn print_stdout(text: &str) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}").and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}
