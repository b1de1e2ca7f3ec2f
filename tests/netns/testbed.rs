//! A testbed of separate network stacks on one machine: every "host" is a Linux network
//! namespace with its own loopback and one veth link to a bridge that lives in a
//! namespace of its own, so nothing is added to the machine's root namespace. Links can
//! be cut (`ip link set ... down` on the bridge side) and throttled (`tc ... tbf`) while
//! the processes on the hosts run. Needs root (or CAP_SYS_ADMIN and CAP_NET_ADMIN) and
//! the `ip` and `tc` binaries; [`Testbed::build`] says why it cannot be made otherwise.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Every namespace of a testbed starts with this, then the pid of the test process.
const PREFIX: &str = "swnt";

/// The interface of a host, inside its namespace (names are per namespace).
pub const HOST_IF: &str = "eth0";

/// The bridge, inside the switch namespace.
const BRIDGE: &str = "br0";

/// Wall time a process has to exit after SIGTERM before it is killed.
const TERM_GRACE: Duration = Duration::from_secs(8);

/// One host: a namespace, its address and the bridge-side end of its link.
#[derive(Debug, Clone)]
pub struct Host {
    pub ns: String,
    pub ip: String,
    /// The veth end enslaved to the bridge, in the switch namespace.
    pub port: String,
}

/// A process started inside a host, with where its standard error goes.
pub struct Process {
    pub name: String,
    pub child: Child,
    pub log: PathBuf,
}

/// The namespaces and the processes in them; [`Drop`] stops the processes, then removes
/// the namespaces, also when a test fails or panics.
pub struct Testbed {
    pub hosts: Vec<Host>,
    switch: String,
    processes: Vec<Process>,
}

/// Why no testbed could be built here.
#[derive(Debug)]
pub struct Unavailable(pub String);

/// `ip ARGS`, its failure as text.
fn ip(args: &[&str]) -> Result<(), String> {
    run("ip", args)
}

fn run(program: &str, args: &[&str]) -> Result<(), String> {
    let out = Command::new(program)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("{program} cannot run: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`{program} {}` failed ({}): {}",
            args.join(" "),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// The namespaces of this machine.
fn namespaces() -> Vec<String> {
    let Ok(out) = Command::new("ip").args(["netns", "list"]).output() else {
        return Vec::new();
    };
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(String::from))
        .collect()
}

/// Kills whatever still runs in `ns` and removes it.
fn remove_namespace(ns: &str) {
    if let Ok(out) = Command::new("ip").args(["netns", "pids", ns]).output() {
        for pid in String::from_utf8_lossy(&out.stdout).split_whitespace() {
            let _ = Command::new("kill").args(["-KILL", pid]).status();
        }
    }
    let _ = ip(&["netns", "del", ns]);
}

/// Removes the testbeds of test processes that died without tearing theirs down.
fn remove_stale() {
    for ns in namespaces() {
        let Some(rest) = ns.strip_prefix(PREFIX) else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if !Path::new(&format!("/proc/{pid}")).exists() {
            eprintln!("removing the stale testbed namespace {ns} of dead process {pid}");
            remove_namespace(&ns);
        }
    }
}

impl Testbed {
    /// `hosts` hosts `<prefix>-h0..` on one bridge in `<prefix>-sw`, addressed in
    /// `10.77.X.0/24` with a random X, multicast passed by the bridge. [`Unavailable`]
    /// when no namespace can be made here; panics when one can but the rest fails.
    pub fn build(hosts: usize) -> Result<Self, Unavailable> {
        remove_stale();
        let prefix = format!("{PREFIX}{}", std::process::id());
        let switch = format!("{prefix}-sw");
        // The capability check: the first namespace.
        ip(&["netns", "add", &switch]).map_err(Unavailable)?;
        let mut bed = Self {
            hosts: Vec::new(),
            switch,
            processes: Vec::new(),
        };
        // Namespaces can be made: from here on a failure is an error, not a skip (the
        // half-built testbed is removed on the way out).
        if let Err(e) = bed.wire(&prefix, hosts) {
            panic!("the testbed could not be wired: {e}");
        }
        Ok(bed)
    }

    fn wire(&mut self, prefix: &str, hosts: usize) -> Result<(), String> {
        let nanos = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let subnet = 2 + (std::process::id() ^ nanos) % 250;
        let sw = self.switch.clone();
        ip(&["-n", &sw, "link", "set", "lo", "up"])?;
        ip(&["-n", &sw, "link", "add", BRIDGE, "type", "bridge"])?;
        // No IGMP snooping: every multicast frame is flooded to every port.
        ip(&[
            "-n",
            &sw,
            "link",
            "set",
            BRIDGE,
            "type",
            "bridge",
            "mcast_snooping",
            "0",
        ])?;
        ip(&["-n", &sw, "link", "set", BRIDGE, "up"])?;
        for i in 0..hosts {
            let ns = format!("{prefix}-h{i}");
            ip(&["netns", "add", &ns])?;
            let host = Host {
                ns: ns.clone(),
                ip: format!("10.77.{subnet}.{}", 10 + i),
                port: format!("h{i}"),
            };
            self.hosts.push(host.clone());
            ip(&["-n", &ns, "link", "set", "lo", "up"])?;
            // Both ends are made where they live: the port in the switch, the other end
            // in the host.
            ip(&[
                "-n", &sw, "link", "add", &host.port, "type", "veth", "peer", "name", HOST_IF,
                "netns", &ns,
            ])?;
            ip(&["-n", &sw, "link", "set", &host.port, "master", BRIDGE])?;
            ip(&["-n", &sw, "link", "set", &host.port, "up"])?;
            let cidr = format!("{}/24", host.ip);
            ip(&["-n", &ns, "addr", "add", &cidr, "dev", HOST_IF])?;
            ip(&["-n", &ns, "link", "set", HOST_IF, "up"])?;
            ip(&["-n", &ns, "link", "set", HOST_IF, "multicast", "on"])?;
            // Multicast (Zenoh scouting) leaves by the link, there being no default route.
            ip(&["-n", &ns, "route", "add", "224.0.0.0/4", "dev", HOST_IF])?;
        }
        Ok(())
    }

    /// Starts `program ARGS` inside host `host` (`ip netns exec`), standard error to
    /// `log`; `configure` sets the rest (environment, standard streams).
    pub fn spawn(
        &mut self,
        host: usize,
        name: &str,
        program: &Path,
        args: &[String],
        log: &Path,
        configure: impl FnOnce(&mut Command),
    ) -> u32 {
        let file = std::fs::File::create(log).expect("log file");
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", &self.hosts[host].ns])
            .arg(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::from(file));
        configure(&mut cmd);
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("{name} cannot start: {e}"));
        let pid = child.id();
        self.processes.push(Process {
            name: name.to_string(),
            child,
            log: log.to_path_buf(),
        });
        pid
    }

    pub fn process(&mut self, name: &str) -> &mut Process {
        self.processes
            .iter_mut()
            .find(|p| p.name == name)
            .unwrap_or_else(|| panic!("no process {name}"))
    }

    /// Waits for `name` to exit by itself, within `limit`.
    pub fn wait(&mut self, name: &str, limit: Duration) -> ExitStatus {
        let p = self.process(name);
        let start = Instant::now();
        loop {
            if let Some(s) = p.child.try_wait().expect("try_wait") {
                return s;
            }
            assert!(
                start.elapsed() < limit,
                "{name} did not exit within {limit:?}; its log: {}",
                tail(&p.log)
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// SIGTERM to every process still running; how each ended, by name (`None`: it did
    /// not exit within the grace period and was killed).
    pub fn terminate_all(&mut self) -> Vec<(String, Option<ExitStatus>)> {
        for p in &mut self.processes {
            if p.child.try_wait().ok().flatten().is_none() {
                let _ = Command::new("kill")
                    .args(["-TERM", &p.child.id().to_string()])
                    .status();
            }
        }
        let until = Instant::now() + TERM_GRACE;
        let mut ended = Vec::new();
        for p in &mut self.processes {
            let mut status = None;
            while status.is_none() && Instant::now() < until {
                status = p.child.try_wait().ok().flatten();
                if status.is_none() {
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
            if status.is_none() {
                let _ = p.child.kill();
                let _ = p.child.wait();
            }
            ended.push((p.name.clone(), status));
        }
        ended
    }

    /// The log of `name`, last lines.
    pub fn log_tail(&mut self, name: &str) -> String {
        tail(&self.process(name).log)
    }

    /// Takes the bridge side of `host`'s link down (`up == false`) or up again: the host
    /// keeps its address and its loopback, its processes lose every other host.
    pub fn set_link(&self, host: usize, up: bool) {
        let state = if up { "up" } else { "down" };
        ip(&[
            "-n",
            &self.switch,
            "link",
            "set",
            &self.hosts[host].port,
            state,
        ])
        .unwrap_or_else(|e| panic!("{e}"));
    }

    /// Throttles both directions of `host`'s link with a token bucket (`tc ... tbf`):
    /// `rate` and `burst` as `tc` reads them (`1mbit`, `32kbit`), `latency` the longest
    /// a packet may wait in the bucket (`100ms`).
    pub fn throttle(&self, host: usize, rate: &str, burst: &str, latency: &str) {
        for (ns, dev) in self.link_ends(host) {
            run(
                "ip",
                &[
                    "netns", "exec", &ns, "tc", "qdisc", "add", "dev", &dev, "root", "tbf", "rate",
                    rate, "burst", burst, "latency", latency,
                ],
            )
            .unwrap_or_else(|e| panic!("{e}"));
        }
    }

    /// Removes the throttle of `host`'s link.
    pub fn unthrottle(&self, host: usize) {
        for (ns, dev) in self.link_ends(host) {
            run(
                "ip",
                &[
                    "netns", "exec", &ns, "tc", "qdisc", "del", "dev", &dev, "root",
                ],
            )
            .unwrap_or_else(|e| panic!("{e}"));
        }
    }

    /// Both ends of `host`'s link: (namespace, interface).
    fn link_ends(&self, host: usize) -> [(String, String); 2] {
        let h = &self.hosts[host];
        [
            (h.ns.clone(), HOST_IF.to_string()),
            (self.switch.clone(), h.port.clone()),
        ]
    }
}

impl Drop for Testbed {
    fn drop(&mut self) {
        // Processes first (SIGTERM, then SIGKILL), then the namespaces.
        self.terminate_all();
        for h in &self.hosts {
            remove_namespace(&h.ns);
        }
        remove_namespace(&self.switch);
    }
}

/// The last lines of a log file.
pub fn tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(30)..].join("\n")
}
