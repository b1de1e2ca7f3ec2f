//! CPU time of the processes of a run, from their readings ([`swarm_sim::cpu`]) when the
//! world's clock started and at the end: per process, per kind and in total, in seconds
//! and in cores.

use std::collections::BTreeMap;

use serde::Serialize;
use swarm_sim::cpu::CpuTimes;

/// CPU time of the processes of one run (`zenoh[i].cpu`): lifetime seconds of each
/// process and their share of the run's wall time (first start to the last reading),
/// and the seconds used while the world's clock ran and their share of that wall time.
/// Shares are in cores: 1.0 is one core busy for the whole time.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CpuReport {
    /// Cores of this machine.
    pub cores: usize,
    /// Wall seconds from the first process started to the last reading.
    pub wall_s: f64,
    /// Wall seconds from the world's first clock sample to the last reading.
    pub clock_wall_s: f64,
    /// Per process: `world`, `emulator`, `agent-<id>` and `swarm` (this process).
    pub processes: BTreeMap<String, ProcessCpu>,
    /// Per kind: `world`, `emulator`, `agents` (all of them), `swarm`.
    pub kinds: BTreeMap<String, KindCpu>,
    /// Sums over the processes read.
    pub total_cpu_s: f64,
    pub total_cores: f64,
    pub clock_cpu_s: f64,
    pub clock_cores: f64,
    /// Processes whose CPU time could not be read (not in the sums).
    pub unread: Vec<String>,
}

/// One process's CPU time.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct ProcessCpu {
    pub user_s: f64,
    pub system_s: f64,
    /// User plus system seconds over its lifetime.
    pub cpu_s: f64,
    /// `cpu_s` over the run's wall time.
    pub share: f64,
    /// Seconds used while the world's clock ran, and their share of that wall time.
    pub clock_cpu_s: Option<f64>,
    pub clock_share: Option<f64>,
}

/// The processes of one kind together.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct KindCpu {
    pub processes: usize,
    pub cpu_s: f64,
    pub share: f64,
    pub clock_cpu_s: f64,
    pub clock_share: f64,
}

/// The kind of a process of the run by its name: every `agent-<id>` is one of `agents`.
fn kind_of(name: &str) -> &str {
    if name.starts_with("agent-") {
        "agents"
    } else {
        name
    }
}

/// The CPU report of the processes `names` from their readings at the end of the run
/// (`end`, lifetime totals) and when the world's clock started (`at_clock`); `wall_s` and
/// `clock_wall_s` are the wall times the shares are taken of. A process without an end
/// reading is `unread`; one without a clock-start reading has no clock share.
pub fn cpu_report(
    cores: usize,
    wall_s: f64,
    clock_wall_s: f64,
    names: &[String],
    at_clock: &BTreeMap<String, CpuTimes>,
    end: &BTreeMap<String, CpuTimes>,
) -> CpuReport {
    let ratio = |x: f64, wall: f64| if wall > 0.0 { x / wall } else { 0.0 };
    let mut r = CpuReport {
        cores,
        wall_s,
        clock_wall_s,
        ..CpuReport::default()
    };
    for name in names {
        let Some(e) = end.get(name) else {
            r.unread.push(name.clone());
            continue;
        };
        let clock = at_clock.get(name).map(|c| e.since(c).total());
        let p = ProcessCpu {
            user_s: e.user_s,
            system_s: e.system_s,
            cpu_s: e.total(),
            share: ratio(e.total(), wall_s),
            clock_cpu_s: clock,
            clock_share: clock.map(|c| ratio(c, clock_wall_s)),
        };
        let k = r.kinds.entry(kind_of(name).to_string()).or_default();
        k.processes += 1;
        k.cpu_s += p.cpu_s;
        k.clock_cpu_s += clock.unwrap_or(0.0);
        r.total_cpu_s += p.cpu_s;
        r.clock_cpu_s += clock.unwrap_or(0.0);
        r.processes.insert(name.clone(), p);
    }
    for k in r.kinds.values_mut() {
        k.share = ratio(k.cpu_s, wall_s);
        k.clock_share = ratio(k.clock_cpu_s, clock_wall_s);
    }
    r.total_cores = ratio(r.total_cpu_s, wall_s);
    r.clock_cores = ratio(r.clock_cpu_s, clock_wall_s);
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(user_s: f64, system_s: f64) -> CpuTimes {
        CpuTimes { user_s, system_s }
    }

    #[test]
    fn cpu_report_sums_processes_and_kinds_over_their_wall_times() {
        let names: Vec<String> = ["world", "emulator", "agent-0", "agent-1", "swarm", "gone"]
            .map(String::from)
            .to_vec();
        let end: BTreeMap<String, CpuTimes> = [
            ("world", t(1.0, 1.0)),
            ("emulator", t(0.5, 0.5)),
            ("agent-0", t(2.0, 1.0)),
            ("agent-1", t(3.0, 1.0)),
            ("swarm", t(0.25, 0.25)),
        ]
        .map(|(n, c)| (n.to_string(), c))
        .into();
        // No clock-start reading of the emulator.
        let at_clock: BTreeMap<String, CpuTimes> = [
            ("world", t(0.0, 0.0)),
            ("agent-0", t(0.5, 0.5)),
            ("agent-1", t(1.0, 0.0)),
            ("swarm", t(0.25, 0.0)),
        ]
        .map(|(n, c)| (n.to_string(), c))
        .into();
        let r = cpu_report(2, 10.0, 8.0, &names, &at_clock, &end);
        assert_eq!(r.unread, vec!["gone".to_string()]);
        assert_eq!(r.processes.len(), 5);
        let a0 = r.processes["agent-0"];
        assert_eq!((a0.cpu_s, a0.share), (3.0, 0.3));
        assert_eq!((a0.clock_cpu_s, a0.clock_share), (Some(2.0), Some(0.25)));
        let e = r.processes["emulator"];
        assert_eq!((e.cpu_s, e.clock_cpu_s, e.clock_share), (1.0, None, None));
        let agents = r.kinds["agents"];
        assert_eq!(agents.processes, 2);
        assert_eq!((agents.cpu_s, agents.share), (7.0, 0.7));
        assert_eq!((agents.clock_cpu_s, agents.clock_share), (5.0, 0.625));
        assert_eq!(r.kinds.len(), 4);
        assert_eq!(r.total_cpu_s, 10.5);
        assert_eq!(r.total_cores, 1.05);
        // world 2, agents 5, swarm 0.25; the emulator has no clock-start reading.
        assert_eq!(r.clock_cpu_s, 7.25);
        assert_eq!(r.clock_cores, 7.25 / 8.0);
    }

    #[test]
    fn cpu_report_of_nothing_has_no_shares() {
        let r = cpu_report(2, 0.0, 0.0, &[], &BTreeMap::new(), &BTreeMap::new());
        assert_eq!((r.total_cores, r.clock_cores), (0.0, 0.0));
        assert!(r.processes.is_empty() && r.unread.is_empty());
    }

    #[test]
    fn agents_are_one_kind() {
        assert_eq!(kind_of("agent-12"), "agents");
        assert_eq!(kind_of("world"), "world");
        assert_eq!(kind_of("emulator"), "emulator");
    }
}
