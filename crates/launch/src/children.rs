//! The child processes of a run, on `tokio::process`.
//!
//! They are stopped gracefully by [`Children::stop_all`]: SIGTERM to all (each peer then
//! closes its Zenoh session and, for the world, writes its record), SIGKILL after
//! [`GRACE`] to those still running. The run calls it on every way out: the normal end,
//! an error and an interruption. Two nets below it: every child is spawned with
//! `kill_on_drop`, so that dropping [`Children`] unstopped (a panic, a cancelled future)
//! kills what is left, and on Linux with `PR_SET_PDEATHSIG`, so that even a SIGKILL of
//! this process leaves no peer running.

use std::collections::BTreeMap;
use std::process::ExitStatus;
use std::time::Duration;

use swarm_sim::cpu::{self, CpuTimes};
use tokio::process::{Child, Command};
use tracing::{debug, warn};

use crate::LaunchError;

/// Time a child gets between SIGTERM and SIGKILL.
pub const GRACE: Duration = Duration::from_secs(3);

struct Process {
    name: String,
    child: Child,
    /// Its exit status once reaped; until then its pid is still ours.
    status: Option<ExitStatus>,
}

/// The child processes of a run, by name (`world`, `emulator`, `agent-<id>`).
#[derive(Default)]
pub(crate) struct Children {
    procs: Vec<Process>,
}

impl Children {
    /// Starts `cmd` as `name` (killed on drop, dying with this process); its pid.
    pub(crate) fn spawn(&mut self, name: &str, cmd: &mut Command) -> Result<u32, LaunchError> {
        die_with_parent(cmd.kill_on_drop(true));
        let spawn_error = |cmd: &Command, source: std::io::Error| LaunchError::Spawn {
            name: name.to_string(),
            command: format!("{:?}", cmd.as_std()),
            source,
        };
        let child = cmd.spawn().map_err(|e| spawn_error(cmd, e))?;
        // A child that nobody has waited for yet has its pid.
        let Some(pid) = child.id() else {
            return Err(spawn_error(cmd, std::io::Error::other("no pid")));
        };
        debug!(name, pid, "started");
        self.procs.push(Process {
            name: name.to_string(),
            child,
            status: None,
        });
        Ok(pid)
    }

    /// The exit status of `name` if it has exited (without waiting).
    pub(crate) fn exited(&mut self, name: &str) -> Option<ExitStatus> {
        let p = self.procs.iter_mut().find(|p| p.name == name)?;
        p.poll_exit()
    }

    /// Waits until `name` exits (cancel-safe).
    pub(crate) async fn wait(&mut self, name: &str) -> std::io::Result<ExitStatus> {
        let Some(p) = self.procs.iter_mut().find(|p| p.name == name) else {
            let e = format!("no child process {name}");
            return Err(std::io::Error::new(std::io::ErrorKind::NotFound, e));
        };
        if let Some(s) = p.status {
            return Ok(s);
        }
        let s = p.child.wait().await?;
        p.status = Some(s);
        Ok(s)
    }

    /// Names and statuses of the children that have exited.
    pub(crate) fn exited_all(&mut self) -> BTreeMap<String, String> {
        self.procs
            .iter_mut()
            .filter_map(|p| Some((p.name.clone(), p.poll_exit()?.to_string())))
            .collect()
    }

    /// Name and pid of every child not reaped yet.
    pub(crate) fn unreaped(&self) -> Vec<(String, u32)> {
        self.procs
            .iter()
            .filter(|p| p.status.is_none())
            .filter_map(|p| Some((p.name.clone(), p.child.id()?)))
            .collect()
    }

    /// SIGTERM to every child still running, then waits for each until [`GRACE`] has
    /// passed and kills those still running.
    pub(crate) async fn stop_all(&mut self) {
        for p in &mut self.procs {
            if p.poll_exit().is_none()
                && let Some(pid) = p.child.id()
            {
                terminate(pid);
            }
        }
        let until = tokio::time::Instant::now() + GRACE;
        for p in &mut self.procs {
            if p.status.is_some() {
                continue;
            }
            p.status = match tokio::time::timeout_at(until, p.child.wait()).await {
                Ok(Ok(s)) => Some(s),
                Ok(Err(e)) => {
                    warn!(name = p.name, error = %e, "waiting for a child; killing it");
                    kill(&mut p.child).await
                }
                Err(_) => {
                    warn!(
                        name = p.name,
                        "still running {GRACE:?} after SIGTERM; killing it"
                    );
                    kill(&mut p.child).await
                }
            };
        }
    }
}

impl Process {
    /// Its exit status if it has exited, reaping it then.
    fn poll_exit(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }
}

/// SIGKILL, and the status once reaped.
async fn kill(child: &mut Child) -> Option<ExitStatus> {
    let _ = child.start_kill();
    child.wait().await.ok()
}

/// The CPU time of each of `procs` (name and pid) that can be read; a process that has
/// exited but was not reaped reads as its final time.
pub(crate) fn cpu_readings(procs: &[(String, u32)]) -> BTreeMap<String, CpuTimes> {
    procs
        .iter()
        .filter_map(|(n, pid)| Some((n.clone(), cpu::of_pid(*pid)?)))
        .collect()
}

/// SIGTERM to `pid`, a child of ours not reaped yet.
fn terminate(pid: u32) {
    #[cfg(unix)]
    {
        if let Ok(pid) = libc::pid_t::try_from(pid) {
            // SAFETY: kill(2) with a pid of our own unreaped child has no memory effects.
            unsafe {
                libc::kill(pid, libc::SIGTERM);
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
    }
}

/// Makes the child die with this process (Linux), so that not even a SIGKILL of this
/// process leaves the swarm running. The signal comes when the thread that spawned the
/// child ends: spawn from the thread that drives the run (`block_on`) or from a runtime
/// worker, never from a blocking-pool thread, which ends when it has been idle a while.
fn die_with_parent(cmd: &mut Command) -> &mut Command {
    {
        // SAFETY: prctl is async-signal-safe and touches no memory of the parent.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                Ok(())
            });
        }
    }
    cmd
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use std::os::unix::process::ExitStatusExt;
    use std::time::Instant;

    use super::*;

    fn sh(script: &str) -> Command {
        let mut c = Command::new("sh");
        c.args(["-c", script]);
        c
    }

    #[tokio::test]
    async fn stopping_terminates_first_and_kills_what_ignores_it() {
        let mut children = Children::default();
        children.spawn("polite", &mut sh("exec sleep 30")).unwrap();
        // Ignores SIGTERM; `exec` so that the shell's own sleep child is not left over.
        let deaf = children
            .spawn("deaf", &mut sh("trap '' TERM; exec sleep 30"))
            .unwrap();
        // Deaf once it runs `sleep`: the trap is set.
        let comm = format!("/proc/{deaf}/comm");
        while std::fs::read_to_string(&comm).is_ok_and(|c| c.trim() != "sleep") {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        children.spawn("done", &mut sh("exit 3")).unwrap();
        assert_eq!(children.wait("done").await.unwrap().code(), Some(3));
        assert_eq!(children.unreaped().len(), 2);
        let started = Instant::now();
        children.stop_all().await;
        let took = started.elapsed();
        assert!(
            took >= GRACE && took < GRACE + Duration::from_secs(2),
            "{took:?}"
        );
        let exited = children.exited_all();
        assert_eq!(exited.len(), 3);
        let mut signal = |name: &str| children.exited(name).and_then(|s| s.signal());
        assert_eq!(signal("polite"), Some(libc::SIGTERM));
        assert_eq!(signal("deaf"), Some(libc::SIGKILL));
        assert!(children.unreaped().is_empty());
    }

    #[tokio::test]
    async fn a_child_dropped_unstopped_is_killed() {
        let mut children = Children::default();
        let pid = children.spawn("left", &mut sh("exec sleep 30")).unwrap();
        assert!(cpu_readings(&children.unreaped()).contains_key("left"));
        drop(children);
        // Killed at once, then reaped by tokio in the background (a zombie until then).
        let gone = || {
            std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(true, |s| {
                s.rsplit(')')
                    .next()
                    .is_some_and(|rest| rest.trim_start().starts_with('Z'))
            })
        };
        let deadline = Instant::now() + Duration::from_secs(5);
        while !gone() && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert!(gone(), "process {pid} still running");
    }

    #[tokio::test]
    async fn waiting_for_an_unknown_child_is_an_error() {
        let mut children = Children::default();
        let e = children.wait("nobody").await.unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::NotFound);
    }
}
