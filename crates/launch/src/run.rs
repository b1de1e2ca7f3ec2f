//! One variant of a scenario as a swarm of processes (the crate doc tells the steps).

use std::collections::BTreeMap;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use protocol::AgentId;
use serde::Serialize;
use sim::metrics::Percentiles;
use sim::{Scenario, Variant};
use swarm_sim::Record;
use swarm_sim::cpu::{self, CpuTimes};
use tokio::process::Command;
use transport::SessionOverrides;
use transport::keys::Keys;
use transport::messages::{self, Telemetry};

use crate::children::{Children, cpu_readings};
use crate::hops::{HopTimer, lock};
use crate::{
    Binaries, LatencyStats, LaunchError, VariantReport, WorldLateness, ZenohRun, agent_costs,
    compute_metrics, cpu_report,
};

/// Wall time allowed for the processes to start and meet.
pub const STARTUP: Duration = Duration::from_secs(60);

/// Pause between two queries of a starting emulator that did not answer.
const EMULATOR_RETRY: Duration = Duration::from_millis(20);

/// How often the hop timer forgets old `out` samples, and how old they must be.
const HOP_PRUNE_EVERY: Duration = Duration::from_millis(50);
const HOP_KEPT: Duration = Duration::from_secs(5);

/// How the runs are launched.
#[derive(Debug, Clone)]
pub struct Options {
    /// The scenario file, which every peer reads.
    pub scenario: PathBuf,
    /// The Zenoh configuration of every peer (and of this one).
    pub zenoh_config: PathBuf,
    /// Where the records, `processes-<variant>.json` and `logs-<variant>/` go.
    pub dir: PathBuf,
    pub seed: u64,
    /// Simulated seconds per wall second.
    pub time_scale: f64,
    /// A fixed radio latency (s) for the emulator instead of the scenario's.
    pub radio_latency: Option<f64>,
    /// Poses per second of the world instead of every motion step.
    pub pose_rate: Option<f64>,
    /// A closed swarm: the credentials directory (`swarm keys`) every peer joins with,
    /// over mutual TLS, under access control, sealing its radio and setpoints; this
    /// peer is the operator.
    pub credentials: Option<PathBuf>,
    /// World, emulator and agents in lockstep (`transport::lockstep`): the run decides
    /// the same whatever the host's load, and the time scale is not kept.
    pub lockstep: bool,
}

/// Wall seconds per simulated second a lockstep run is allowed before it counts as
/// hung (it is as fast as its processes, not tied to the wall clock).
pub const LOCKSTEP_WALL_PER_SIM_S: f64 = 100.0;

impl Options {
    /// Checks the numbers and that the Zenoh configuration exists.
    pub fn validate(&self) -> Result<(), LaunchError> {
        if !(self.time_scale.is_finite() && self.time_scale > 0.0) {
            return Err(LaunchError::TimeScale(self.time_scale));
        }
        if let Some(s) = self.radio_latency
            && !(s.is_finite() && s >= 0.0)
        {
            return Err(LaunchError::RadioLatency(s));
        }
        if let Some(r) = self.pose_rate
            && !(r.is_finite() && r > 0.0)
        {
            return Err(LaunchError::PoseRate(r));
        }
        if !self.zenoh_config.is_file() {
            return Err(LaunchError::ZenohConfig(self.zenoh_config.clone()));
        }
        if self.lockstep && self.credentials.is_some() {
            return Err(LaunchError::LockstepClosed);
        }
        if self.lockstep && self.radio_latency.is_some_and(|s| s <= 0.0) {
            return Err(LaunchError::LockstepLatency);
        }
        Ok(())
    }
}

/// `DIR/processes-<label>.json`.
#[derive(Debug, Serialize)]
struct Processes<'a> {
    endpoint: &'a str,
    swarm_id: u32,
    zenoh_config: &'a Path,
    pids: BTreeMap<String, u32>,
}

/// Runs the variants of one scenario, one at a time, each as its own swarm of processes.
pub struct Launcher<'a> {
    scenario: &'a Scenario,
    options: Options,
    bins: Binaries,
}

/// What [`Launcher::drive`] brings back.
struct Driven {
    collected: Collected,
    /// Wall seconds the world's clock ran (as seen here).
    world_wall: f64,
    /// The emulator's counters.
    emulator: Option<serde_json::Value>,
    /// CPU times of the children and of this process (`swarm`) when the first clock
    /// sample arrived, and when the world had exited, right before the others are
    /// stopped; when that was.
    cpu_at_clock: BTreeMap<String, CpuTimes>,
    cpu_at_end: BTreeMap<String, CpuTimes>,
    /// Peak resident memory (KiB) of the children still running at the end, and of this
    /// process.
    peak_rss_kib: BTreeMap<String, u64>,
    end: Instant,
}

/// What this peer collected during a run.
#[derive(Default)]
struct Collected {
    telemetry: Vec<Telemetry>,
    telemetry_malformed: u64,
    hop_latency_ms: Vec<f64>,
}

/// One variant's paths and names.
struct Setup {
    variant: Variant,
    label: String,
    endpoint: String,
    keys: Keys,
    agent_ids: Vec<AgentId>,
    logs: PathBuf,
    record: PathBuf,
}

impl Setup {
    /// A new log file `logs-<label>/<name>.log` for a child's standard error.
    fn log(&self, name: &str) -> Result<Stdio, LaunchError> {
        let path = self.logs.join(format!("{name}.log"));
        let file = std::fs::File::create(&path).map_err(|source| LaunchError::Io {
            what: "cannot create",
            path,
            source,
        })?;
        Ok(Stdio::from(file))
    }
}

impl<'a> Launcher<'a> {
    /// Checks `options` and creates their directory.
    pub fn new(
        scenario: &'a Scenario,
        options: Options,
        bins: Binaries,
    ) -> Result<Self, LaunchError> {
        options.validate()?;
        std::fs::create_dir_all(&options.dir).map_err(|source| LaunchError::Io {
            what: "cannot create",
            path: options.dir.clone(),
            source,
        })?;
        Ok(Self {
            scenario,
            options,
            bins,
        })
    }

    pub fn options(&self) -> &Options {
        &self.options
    }

    /// Runs `variant`: a free loopback port; the world listening on it, this process's
    /// Zenoh session, the emulator, the agents; collects until the world has finished;
    /// stops every child, also when it fails or when `shutdown` resolves first
    /// ([`LaunchError::Interrupted`]; `shutdown` must not be used again then); computes
    /// the measures.
    pub async fn run<S>(
        &self,
        variant: Variant,
        shutdown: &mut S,
    ) -> Result<VariantReport, LaunchError>
    where
        S: Future<Output = ()> + Unpin,
    {
        let started = Instant::now();
        let label = variant.label();
        let logs = self.options.dir.join(format!("logs-{label}"));
        std::fs::create_dir_all(&logs).map_err(|source| LaunchError::Io {
            what: "cannot create",
            path: logs.clone(),
            source,
        })?;
        let record = self.options.dir.join(format!("record-{label}.json"));
        let _ = std::fs::remove_file(&record);
        let port = free_port()?;
        let mut agent_ids: Vec<AgentId> = self.scenario.agents.iter().map(|a| a.id).collect();
        agent_ids.sort_unstable();
        let setup = Setup {
            variant,
            label,
            endpoint: format!(
                "{}/127.0.0.1:{port}",
                if self.options.credentials.is_some() {
                    "tls"
                } else {
                    "tcp"
                }
            ),
            keys: Keys::new(self.scenario.swarm_id),
            agent_ids,
            logs,
            record,
        };

        let mut children = Children::default();
        let mut pids = BTreeMap::new();
        // Every way out of this block goes on to stop the children.
        let outcome = async {
            self.start_world(&setup, &mut children, &mut pids)?;
            let session = interruptible(shutdown, self.open_session(&setup.endpoint)).await?;
            let driven = self.drive(&session, &setup, &mut children, &mut pids);
            let driven = interruptible(shutdown, driven).await;
            Ok::<_, LaunchError>((session, driven))
        }
        .await;
        let exited_early = children.exited_all();
        children.stop_all().await;
        let (session, driven) = outcome?;
        let _ = session.close().await;
        self.report(&setup, started, pids, exited_early, driven?)
    }

    /// A peer binary on the run's scenario, variant and Zenoh configuration, with no
    /// input or output but its log `DIR/logs-<label>/<name>.log`.
    fn peer_command(
        &self,
        binary: &Path,
        setup: &Setup,
        name: &str,
    ) -> Result<Command, LaunchError> {
        let mut command = Command::new(binary);
        command
            .arg("--scenario")
            .arg(&self.options.scenario)
            .args(["--variant", &setup.variant.index.to_string()])
            .arg("--zenoh-config")
            .arg(&self.options.zenoh_config)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(setup.log(name)?);
        if let Some(dir) = &self.options.credentials {
            command.arg("--credentials").arg(dir);
        }
        Ok(command)
    }

    /// Starts the world: listening on the endpoint, recording, holding its clock until
    /// every agent is alive.
    fn start_world(
        &self,
        setup: &Setup,
        children: &mut Children,
        pids: &mut BTreeMap<String, u32>,
    ) -> Result<(), LaunchError> {
        let mut world = self.peer_command(&self.bins.world, setup, "world")?;
        world
            .args(["--seed", &self.options.seed.to_string()])
            .args(["--listen", &setup.endpoint])
            .args(["--time-scale", &self.options.time_scale.to_string()])
            .arg("--record")
            .arg(&setup.record)
            .args(["--wait-agents", &setup.agent_ids.len().to_string()])
            .args(["--wait-timeout", &STARTUP.as_secs().to_string()]);
        if let Some(r) = self.options.pose_rate {
            world.args(["--pose-rate", &r.to_string()]);
        }
        if self.options.lockstep {
            world.arg("--lockstep");
        }
        let pid = children.spawn("world", &mut world)?;
        pids.insert("world".to_string(), pid);
        Ok(())
    }

    /// This peer's session: connects to the world (retrying until it listens).
    async fn open_session(&self, endpoint: &str) -> Result<zenoh::Session, LaunchError> {
        let overrides = SessionOverrides {
            listen: Vec::new(),
            connect: vec![endpoint.to_string()],
            credentials: self
                .options
                .credentials
                .clone()
                .map(|dir| (dir, access::Identity::Operator)),
        };
        let open = transport::session::open(&self.options.zenoh_config, &overrides);
        tokio::time::timeout(STARTUP, open)
            .await
            .map_err(|_| LaunchError::SessionTimeout {
                endpoint: endpoint.to_string(),
                within: STARTUP,
            })?
            .map_err(|source| LaunchError::Session {
                endpoint: endpoint.to_string(),
                source,
            })
    }

    /// Subscribes to the telemetry, the radio and the clock; starts the emulator and,
    /// once it answers, the agents; writes the processes file; collects until the world
    /// exits; returns what was collected, the wall time the world's clock ran, the
    /// emulator's counters and the CPU readings ([`Driven`]).
    async fn drive(
        &self,
        session: &zenoh::Session,
        setup: &Setup,
        children: &mut Children,
        pids: &mut BTreeMap<String, u32>,
    ) -> Result<Driven, LaunchError> {
        let keys = &setup.keys;
        let declare_err = |key: String| {
            move |e: zenoh::Error| LaunchError::Declare {
                key,
                reason: e.to_string(),
            }
        };
        let telemetry = session
            .declare_subscriber(keys.telemetry_all())
            .await
            .map_err(declare_err(keys.telemetry_all()))?;
        let hops = Arc::new(Mutex::new(HopTimer::default()));
        let timer = Arc::clone(&hops);
        let _outs = session
            .declare_subscriber(keys.radio_out_all())
            .callback(move |s| lock(&timer).on_out(&s.payload().to_bytes(), Instant::now()))
            .await
            .map_err(declare_err(keys.radio_out_all()))?;
        let timer = Arc::clone(&hops);
        let _ins = session
            .declare_subscriber(keys.radio_in_all())
            .callback(move |s| lock(&timer).on_in(&s.payload().to_bytes(), Instant::now()))
            .await
            .map_err(declare_err(keys.radio_in_all()))?;
        // Only the first clock sample matters; a callback, so that the samples after it
        // fill no channel that nobody reads (a full one would hold up Zenoh's receiving
        // thread of the world's link).
        let (first_tx, mut first_rx) = tokio::sync::oneshot::channel();
        let first_tx = Mutex::new(Some(first_tx));
        let _clock = session
            .declare_subscriber(keys.clock())
            .callback(move |_| {
                let tx = first_tx.lock().unwrap_or_else(|e| e.into_inner()).take();
                if let Some(tx) = tx {
                    let _ = tx.send(Instant::now());
                }
            })
            .await
            .map_err(declare_err(keys.clock()))?;

        self.start_emulator(setup, children, pids)?;
        // The emulator is up when it answers; agents start after it, so that it hears
        // their first broadcasts.
        let until = Instant::now() + STARTUP;
        while query_counters(session, keys).await.is_none() {
            if let Some(s) = children.exited("emulator") {
                return Err(LaunchError::EmulatorExited(s));
            }
            if Instant::now() > until {
                return Err(LaunchError::EmulatorSilent(STARTUP));
            }
            tokio::time::sleep(EMULATOR_RETRY).await;
        }
        self.start_agents(setup, children, pids)?;
        self.write_processes(setup, pids)?;

        let sim_wall = if self.options.lockstep {
            self.scenario.duration * LOCKSTEP_WALL_PER_SIM_S
        } else {
            self.scenario.duration / self.options.time_scale
        };
        let allowed = STARTUP + Duration::from_secs_f64(sim_wall * 2.0 + 30.0);
        let deadline = tokio::time::sleep(allowed);
        let mut collected = Collected::default();
        let mut first_clock: Option<Instant> = None;
        let mut clock_started = false;
        let mut cpu_at_clock = BTreeMap::new();
        let readings = |procs: &[(String, u32)]| {
            let mut r = cpu_readings(procs);
            if let Some(c) = cpu::own() {
                r.insert("swarm".to_string(), c);
            }
            r
        };
        // Every child is running (the world waits for the agents before its clock), and
        // none is reaped before the world exits: their pids stay theirs.
        let running = children.unreaped();
        let mut prune = tokio::time::interval(HOP_PRUNE_EVERY);
        let status = {
            let world = children.wait("world");
            tokio::pin!(world, deadline);
            loop {
                tokio::select! {
                    Ok(s) = telemetry.recv_async() => {
                        match messages::decode::<Telemetry>(&s.payload().to_bytes()) {
                            Ok(t) => collected.telemetry.push(t),
                            Err(_) => collected.telemetry_malformed += 1,
                        }
                    }
                    first = &mut first_rx, if !clock_started => {
                        clock_started = true;
                        if let Ok(at) = first {
                            first_clock = Some(at);
                            cpu_at_clock = readings(&running);
                        }
                    }
                    status = &mut world => break status.map_err(LaunchError::WorldWait)?,
                    () = &mut deadline => return Err(LaunchError::WorldTimeout(allowed)),
                    _ = prune.tick() => lock(&hops).prune(Instant::now() - HOP_KEPT),
                }
            }
        };
        if !status.success() {
            return Err(LaunchError::WorldFailed {
                status,
                log: setup.logs.join("world.log"),
            });
        }
        let end = Instant::now();
        let cpu_at_end = readings(&children.unreaped());
        let mut peak_rss_kib: BTreeMap<String, u64> = children
            .unreaped()
            .iter()
            .filter_map(|(n, pid)| Some((n.clone(), swarm_sim::cpu::peak_rss_kib(*pid)?)))
            .collect();
        if let Some(k) = swarm_sim::cpu::own_peak_rss_kib() {
            peak_rss_kib.insert("swarm".into(), k);
        }
        let world_wall = first_clock.map_or(0.0, |t| (end - t).as_secs_f64());
        // Telemetry still queued.
        while let Ok(Some(s)) = telemetry.try_recv() {
            if let Ok(t) = messages::decode::<Telemetry>(&s.payload().to_bytes()) {
                collected.telemetry.push(t);
            }
        }
        collected.hop_latency_ms = std::mem::take(&mut lock(&hops).latency_ms);
        let emulator = query_counters(session, keys).await;
        Ok(Driven {
            collected,
            world_wall,
            emulator,
            cpu_at_clock,
            cpu_at_end,
            peak_rss_kib,
            end,
        })
    }

    /// Starts the radio emulator, connecting to the world.
    fn start_emulator(
        &self,
        setup: &Setup,
        children: &mut Children,
        pids: &mut BTreeMap<String, u32>,
    ) -> Result<(), LaunchError> {
        let mut emulator = self.peer_command(&self.bins.emulator, setup, "emulator")?;
        emulator
            .args(["--seed", &self.options.seed.to_string()])
            .args(["--connect", &setup.endpoint]);
        if let Some(s) = self.options.radio_latency {
            emulator.args(["--radio-latency", &s.to_string()]);
        }
        if self.options.lockstep {
            emulator.arg("--lockstep");
        }
        let pid = children.spawn("emulator", &mut emulator)?;
        pids.insert("emulator".to_string(), pid);
        Ok(())
    }

    /// Starts one agent per drone, in emulated radio mode, connecting to the world.
    fn start_agents(
        &self,
        setup: &Setup,
        children: &mut Children,
        pids: &mut BTreeMap<String, u32>,
    ) -> Result<(), LaunchError> {
        let rust_log = std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into());
        for &id in &setup.agent_ids {
            let name = format!("agent-{id}");
            let mut agent = self.peer_command(&self.bins.agent, setup, &name)?;
            agent
                .args(["--id", &id.to_string()])
                .args(["--emulated", "--connect", &setup.endpoint])
                .env("RUST_LOG", &rust_log);
            if self.options.lockstep {
                agent.args(["--clock", "lockstep"]);
            }
            let pid = children.spawn(&name, &mut agent)?;
            pids.insert(name, pid);
        }
        Ok(())
    }

    /// `DIR/processes-<label>.json`, written whole (through a temporary file) once
    /// everything is started.
    fn write_processes(
        &self,
        setup: &Setup,
        pids: &BTreeMap<String, u32>,
    ) -> Result<(), LaunchError> {
        let processes = Processes {
            endpoint: &setup.endpoint,
            swarm_id: self.scenario.swarm_id,
            zenoh_config: &self.options.zenoh_config,
            pids: pids.clone(),
        };
        let path = self
            .options
            .dir
            .join(format!("processes-{}.json", setup.label));
        let json =
            serde_json::to_string_pretty(&processes).map_err(|source| LaunchError::Json {
                path: path.clone(),
                source,
            })?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, json)
            .and_then(|()| std::fs::rename(&tmp, &path))
            .map_err(|source| LaunchError::Io {
                what: "cannot write",
                path,
                source,
            })
    }

    /// The measures and the `zenoh` extras of a run from the world's record and what
    /// was collected.
    fn report(
        &self,
        setup: &Setup,
        started: Instant,
        pids: BTreeMap<String, u32>,
        exited_early: BTreeMap<String, String>,
        driven: Driven,
    ) -> Result<VariantReport, LaunchError> {
        let Driven {
            mut collected,
            world_wall,
            emulator,
            mut cpu_at_clock,
            mut cpu_at_end,
            mut peak_rss_kib,
            end,
        } = driven;
        let path = &setup.record;
        let text = std::fs::read_to_string(path).map_err(|source| LaunchError::NoRecord {
            path: path.clone(),
            source,
        })?;
        let record: Record = serde_json::from_str(&text).map_err(|source| LaunchError::Record {
            path: path.clone(),
            source,
        })?;
        let radio = emulator
            .as_ref()
            .and_then(|e| e.get("radio"))
            .and_then(|r| serde_json::from_value::<net_emulator::Counters>(r.clone()).ok())
            .unwrap_or_default();
        collected
            .telemetry
            .sort_by(|a, b| a.time.total_cmp(&b.time));
        let metrics = compute_metrics(
            self.scenario,
            setup.variant,
            self.options.seed,
            &record,
            &collected.telemetry,
            radio,
        );
        let mut lat = collected.hop_latency_ms.clone();
        lat.sort_by(f64::total_cmp);
        let p = Percentiles::of(&lat);
        // The world has exited: its own readings.
        cpu_at_clock.remove("world");
        cpu_at_end.remove("world");
        if let Some(c) = record.cpu_at_clock_start {
            cpu_at_clock.insert("world".into(), c);
        }
        if let Some(c) = record.cpu {
            cpu_at_end.insert("world".into(), c);
        }
        if let Some(k) = record.peak_rss_kib {
            peak_rss_kib.insert("world".into(), k);
        }
        let mut names: Vec<String> = pids.keys().cloned().collect();
        names.push("swarm".into());
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let cpu = cpu_report(
            cores,
            (end - started).as_secs_f64(),
            world_wall,
            &names,
            &cpu_at_clock,
            &cpu_at_end,
        );
        let zenoh = ZenohRun {
            variant: setup.variant.index,
            label: setup.label.clone(),
            endpoint: setup.endpoint.clone(),
            time_scale: self.options.time_scale,
            wall_s: started.elapsed().as_secs_f64(),
            world_wall_s: world_wall,
            radio_latency_override_s: self.options.radio_latency,
            radio_hop_latency_ms: LatencyStats {
                median: p.median,
                p99: p.p99,
                max: lat.last().copied(),
                samples: lat.len() as u64,
            },
            world_lateness_ms: WorldLateness::from(&record.lateness),
            real_time: record.lateness.real_time,
            cpu,
            peak_rss_kib,
            agents: agent_costs(&collected.telemetry),
            telemetry_received: collected.telemetry.len() as u64,
            telemetry_malformed: collected.telemetry_malformed,
            setpoints: record.setpoints,
            malformed_setpoints: record.malformed_setpoints,
            emulator,
            exited_early: exited_early
                .into_iter()
                .filter(|(n, _)| n != "world")
                .collect(),
        };
        Ok(VariantReport { metrics, zenoh })
    }
}

/// `f`, unless `shutdown` resolves first.
async fn interruptible<T, S>(
    shutdown: &mut S,
    f: impl Future<Output = Result<T, LaunchError>>,
) -> Result<T, LaunchError>
where
    S: Future<Output = ()> + Unpin,
{
    tokio::select! {
        r = f => r,
        () = &mut *shutdown => Err(LaunchError::Interrupted),
    }
}

/// The emulator's counters (JSON), if it answers within a second.
async fn query_counters(session: &zenoh::Session, keys: &Keys) -> Option<serde_json::Value> {
    let replies = session
        .get(keys.emulator_counters())
        .timeout(Duration::from_secs(1))
        .await
        .ok()?;
    let reply = tokio::time::timeout(Duration::from_secs(2), replies.recv_async())
        .await
        .ok()?
        .ok()?;
    let sample = reply.into_result().ok()?;
    serde_json::from_slice(&sample.payload().to_bytes()).ok()
}

fn free_port() -> Result<u16, LaunchError> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").map_err(LaunchError::FreePort)?;
    Ok(l.local_addr().map_err(LaunchError::FreePort)?.port())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options() -> Options {
        Options {
            scenario: PathBuf::from("scenario.toml"),
            // Any file that exists.
            zenoh_config: Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml"),
            dir: PathBuf::from("reports"),
            seed: 1,
            time_scale: 1.0,
            radio_latency: Some(0.0),
            pose_rate: None,
            lockstep: false,
            credentials: None,
        }
    }

    #[test]
    fn each_option_out_of_range_is_refused() {
        let with = |f: fn(&mut Options)| {
            let mut o = options();
            f(&mut o);
            o.validate()
        };
        assert!(with(|_| ()).is_ok());
        assert!(matches!(
            with(|o| o.time_scale = 0.0),
            Err(LaunchError::TimeScale(0.0))
        ));
        assert!(matches!(
            with(|o| o.radio_latency = Some(-0.001)),
            Err(LaunchError::RadioLatency(_))
        ));
        assert!(matches!(
            with(|o| o.radio_latency = Some(f64::INFINITY)),
            Err(LaunchError::RadioLatency(_))
        ));
        assert!(matches!(
            with(|o| o.pose_rate = Some(f64::NAN)),
            Err(LaunchError::PoseRate(_))
        ));
        assert!(matches!(
            with(|o| o.zenoh_config = PathBuf::from("/nonexistent.json5")),
            Err(LaunchError::ZenohConfig(_))
        ));
    }
}
