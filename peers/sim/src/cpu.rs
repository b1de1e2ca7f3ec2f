//! CPU time used by a process (user and system, all its threads), from `/proc` (Linux):
//! what `swarm run --zenoh` reads of every peer it started, and what the world reports
//! of itself in its record (it exits before it could be read from outside).
//!
//! Elsewhere `/proc` does not exist and every reading is `None`.
//!
//! It lives with the world peer because [`CpuTimes`] is part of the world's
//! [`Record`](crate::Record), whose format belongs to this crate; `launch`, which reads that
//! record, reads every other process of a run with the same functions.

use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

/// CPU seconds a process has used so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CpuTimes {
    /// In user mode (s).
    pub user_s: f64,
    /// In the kernel on its behalf (s).
    pub system_s: f64,
}

impl CpuTimes {
    /// User plus system seconds.
    pub fn total(&self) -> f64 {
        self.user_s + self.system_s
    }

    /// The seconds used since `earlier` (a reading of the same process), never negative.
    pub fn since(&self, earlier: &CpuTimes) -> CpuTimes {
        CpuTimes {
            user_s: (self.user_s - earlier.user_s).max(0.0),
            system_s: (self.system_s - earlier.system_s).max(0.0),
        }
    }
}

/// `utime` and `stime` of a `/proc/<pid>/stat` line (fields 14 and 15, in clock ticks),
/// converted to seconds at `ticks_per_second`. The second field, the command name, is in
/// parentheses and may itself hold spaces and parentheses, so the fields are counted
/// from the last `)`.
pub fn parse_stat(line: &str, ticks_per_second: f64) -> Option<CpuTimes> {
    if !(ticks_per_second.is_finite() && ticks_per_second > 0.0) {
        return None;
    }
    let rest = &line[line.rfind(')')? + 1..];
    // After the name: state (field 3), ..., utime (14), stime (15).
    let mut fields = rest.split_ascii_whitespace().skip(11);
    let utime: u64 = fields.next()?.parse().ok()?;
    let stime: u64 = fields.next()?.parse().ok()?;
    Some(CpuTimes {
        user_s: utime as f64 / ticks_per_second,
        system_s: stime as f64 / ticks_per_second,
    })
}

/// Clock ticks per second of `/proc`'s times (`sysconf(_SC_CLK_TCK)`, read once).
pub fn ticks_per_second() -> f64 {
    static TICKS: OnceLock<f64> = OnceLock::new();
    *TICKS.get_or_init(|| {
        #[cfg(unix)]
        {
            // SAFETY: sysconf reads a constant of the system and touches no memory of ours.
            let n = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
            if n > 0 {
                return n as f64;
            }
        }
        // USER_HZ, the value of every Linux architecture but Alpha.
        100.0
    })
}

/// The CPU time process `pid` has used so far (also while it is a zombie, until reaped).
pub fn of_pid(pid: u32) -> Option<CpuTimes> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    parse_stat(&text, ticks_per_second())
}

/// The peak resident memory of process `pid` so far (KiB, `VmHWM`); none once it has
/// exited.
pub fn peak_rss_kib(pid: u32) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    parse_peak_rss(&text)
}

/// This process's peak resident memory so far (KiB).
pub fn own_peak_rss_kib() -> Option<u64> {
    parse_peak_rss(&std::fs::read_to_string("/proc/self/status").ok()?)
}

/// The `VmHWM:` line of a `/proc/<pid>/status` text.
pub fn parse_peak_rss(status: &str) -> Option<u64> {
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The CPU time this process has used so far.
pub fn own() -> Option<CpuTimes> {
    let text = std::fs::read_to_string("/proc/self/stat").ok()?;
    parse_stat(&text, ticks_per_second())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_peak_resident_memory_is_read_from_vmhwm() {
        let status =
            "Name:\tswarm-agent\nVmPeak:\t  812344 kB\nVmHWM:\t   23512 kB\nVmRSS:\t 20000 kB\n";
        assert_eq!(parse_peak_rss(status), Some(23512));
        assert_eq!(parse_peak_rss("Name: x\n"), None);
        assert_eq!(parse_peak_rss("VmHWM: lots kB\n"), None);
        assert!(own_peak_rss_kib().is_some_and(|k| k > 0));
    }

    #[test]
    fn stat_lines_give_user_and_system_seconds() {
        let line = "4242 (swarm-agent) S 1 4242 4242 0 -1 4194560 1234 0 0 0 250 75 0 0 20 0 \
                    9 0 12345 123456789 2345 18446744073709551615 1 1 0 0 0 0 0 4096 0 0 0 0 \
                    17 1 0 0 0 0 0";
        let t = parse_stat(line, 100.0).unwrap();
        assert_eq!(t.user_s, 2.5);
        assert_eq!(t.system_s, 0.75);
        assert_eq!(t.total(), 3.25);
        let t = parse_stat(line, 250.0).unwrap();
        assert_eq!(t.user_s, 1.0);
        assert_eq!(t.system_s, 0.3);
    }

    #[test]
    fn a_name_with_spaces_and_parentheses_does_not_shift_the_fields() {
        let line = "7 (a b) (c)) R 1 7 7 0 -1 0 0 0 0 0 40 10 0 0 20 0 1 0 1 1 1";
        let t = parse_stat(line, 100.0).unwrap();
        assert_eq!((t.user_s, t.system_s), (0.4, 0.1));
    }

    #[test]
    fn truncated_or_garbled_lines_and_bad_tick_rates_give_nothing() {
        assert_eq!(parse_stat("", 100.0), None);
        assert_eq!(parse_stat("7 (x) R 1 7 7 0 -1 0 0 0 0 0 40", 100.0), None);
        assert_eq!(
            parse_stat("7 (x) R 1 7 7 0 -1 0 0 0 0 0 4x 10", 100.0),
            None
        );
        assert_eq!(parse_stat("7 x R 1 7 7 0 -1 0 0 0 0 0 40 10", 100.0), None);
        let ok = "7 (x) R 1 7 7 0 -1 0 0 0 0 0 40 10";
        assert!(parse_stat(ok, 100.0).is_some());
        assert_eq!(parse_stat(ok, 0.0), None);
        assert_eq!(parse_stat(ok, f64::NAN), None);
    }

    #[test]
    fn differences_never_go_negative() {
        let a = CpuTimes {
            user_s: 1.0,
            system_s: 0.5,
        };
        let b = CpuTimes {
            user_s: 1.5,
            system_s: 0.25,
        };
        assert_eq!(
            b.since(&a),
            CpuTimes {
                user_s: 0.5,
                system_s: 0.0
            }
        );
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn this_process_can_read_its_own_time() {
        assert!(own().unwrap().total() >= 0.0);
        assert_eq!(
            of_pid(std::process::id()).map(|t| t.total() >= 0.0),
            Some(true)
        );
        assert!(ticks_per_second() > 0.0);
    }
}
