//! The per-sample trace of a run: position, velocity, target and team of every agent.

use std::io::{self, Write};

use geom::Vec3;
use protocol::AgentId;

/// One agent at one sample time.
#[derive(Debug, Clone, PartialEq)]
pub struct TraceRow {
    pub time: f64,
    pub agent: AgentId,
    /// The agent's own view of its team.
    pub team: u64,
    pub position: Vec3,
    pub velocity: Vec3,
    /// The latest target; `None` before the first.
    pub target: Option<Vec3>,
    /// `Target::in_region` of the latest target.
    pub in_region: Option<bool>,
    pub crashed: bool,
}

/// The CSV header of [`write_csv`].
pub const CSV_HEADER: &str =
    "time,agent,team,x,y,z,vx,vy,vz,target_x,target_y,target_z,in_region,crashed";

/// Writes `rows` as CSV (header first; an absent target gives empty cells). Numbers are
/// printed with Rust's shortest round-trip formatting, so equal runs give equal files.
pub fn write_csv(rows: &[TraceRow], out: &mut impl Write) -> io::Result<()> {
    writeln!(out, "{CSV_HEADER}")?;
    for r in rows {
        write!(
            out,
            "{},{},{},{},{},{},{},{},{},",
            r.time,
            r.agent,
            r.team,
            r.position.x,
            r.position.y,
            r.position.z,
            r.velocity.x,
            r.velocity.y,
            r.velocity.z
        )?;
        match r.target {
            Some(t) => write!(out, "{},{},{},", t.x, t.y, t.z)?,
            None => write!(out, ",,,")?,
        }
        match r.in_region {
            Some(b) => write!(out, "{b},")?,
            None => write!(out, ",")?,
        }
        writeln!(out, "{}", r.crashed)?;
    }
    Ok(())
}
