//! Shared helpers of the integration tests: where the paper's scenarios and our binaries are,
//! and a one-call in-process run.

use std::path::{Path, PathBuf};
use std::sync::{PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};

use nash_agent::scenario::Scenario;
use nash_coordinator::{in_process, Summary};

/// A small deterministic generator (xorshift64*), for the simulated networks of the tests and
/// the delays of `nash_netem`: the same seed gives the same faults on every machine.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
    /// In 0..n (modulo bias below 2^-40 for the n of the tests).
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n.max(1)
    }
}

/// The machine (two cores on CI) as the tests of the one test binary share it: they run on
/// parallel threads. A test whose outcome depends on how promptly its processes run on the wall
/// clock (the real-time runs of `it/realtime.rs`, whose error band grows with every delay) holds
/// it [`machine_alone`]; every other test that starts processes holds it [`machine_shared`], so
/// that these wait while a real-time run goes and run beside each other otherwise. Without
/// this, in one of three runs of the binary on a loaded builder, two real-time runs that went
/// beside other runs of real processes diverged (band 4e4, tolerance 0.05). Tests that only
/// compute in this process take nothing: with two busy loops beside it a real-time run stayed
/// at 1.1e-2 (`it/realtime.rs`).
static MACHINE: RwLock<()> = RwLock::new(());

/// Holds the machine for this test alone (see [`MACHINE`]) until the guard is dropped.
pub fn machine_alone() -> RwLockWriteGuard<'static, ()> {
    MACHINE.write().unwrap_or_else(PoisonError::into_inner)
}

/// Holds the machine beside other process-starting tests (see [`MACHINE`]) until the guard is
/// dropped.
pub fn machine_shared() -> RwLockReadGuard<'static, ()> {
    MACHINE.read().unwrap_or_else(PoisonError::into_inner)
}

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent").to_path_buf()
}

/// `launch_scripts/scenarios/NAME.yaml`.
pub fn scenario_path(name: &str) -> PathBuf {
    root().join("launch_scripts/scenarios").join(format!("{name}.yaml"))
}

pub fn scenario_text(name: &str) -> String {
    std::fs::read_to_string(scenario_path(name)).expect("scenario file")
}

pub fn load(name: &str) -> Scenario {
    Scenario::load(&scenario_path(name)).expect("valid scenario")
}

/// Replaces the line `  KEY: ...` (two-space indented, as in the shipped files) by `  KEY: VALUE`.
pub fn with_field(yaml: &str, key: &str, value: &str) -> String {
    let prefix = format!("  {key}:");
    let mut found = false;
    let out: Vec<String> = yaml
        .lines()
        .map(|l| {
            if l.starts_with(&prefix) {
                found = true;
                format!("{prefix} {value}")
            } else {
                l.to_string()
            }
        })
        .collect();
    assert!(found, "no line `{prefix}` in the scenario");
    out.join("\n") + "\n"
}

/// Runs a scenario in process; returns its summary and final x.
pub fn run(s: &Scenario) -> Summary {
    in_process::run_scenario(s).expect("run").0
}

/// A built binary of the workspace, next to the test executable's directory
/// (target/<profile>/deps/.. ).
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let dir = exe.parent().and_then(|d| d.parent()).expect("target/<profile>");
    let p = dir.join(name);
    assert!(p.exists(), "{} is not built; run `cargo build --release --workspace --bins` first", p.display());
    p
}

/// The paper case `NAME` with `horizon` [s]: a shorter run of it, loaded
/// ([`Shortened::scenario`]) or written for a process to read ([`Shortened::write`]).
pub fn shortened(name: &str, horizon: f64) -> Shortened {
    Shortened::of(&scenario_path(name), horizon)
}

/// A scenario file with its `horizon` replaced (and other fields, [`Shortened::with`]), as text:
/// what a shorter run reads is the shipped file but for those lines.
#[derive(Debug, Clone)]
pub struct Shortened {
    /// The file it comes from.
    pub source: PathBuf,
    /// Its text, changed.
    pub yaml: String,
}

impl Shortened {
    /// The scenario file `source` with `horizon` [s].
    pub fn of(source: &Path, horizon: f64) -> Shortened {
        let yaml = std::fs::read_to_string(source).unwrap_or_else(|e| panic!("{}: {e}", source.display()));
        Shortened { source: source.to_path_buf(), yaml }.with("horizon", &horizon.to_string())
    }

    /// The same with the line `  KEY: ...` replaced by `  KEY: VALUE` ([`with_field`]).
    pub fn with(self, key: &str, value: &str) -> Shortened {
        Shortened { yaml: with_field(&self.yaml, key, value), ..self }
    }

    /// Parsed and validated.
    pub fn scenario(&self) -> Scenario {
        Scenario::from_yaml(&self.yaml, &self.source.display().to_string()).expect("valid scenario")
    }

    /// Written as `DIR/<the source's file name>` (DIR created); returns that path.
    pub fn write(&self, dir: &Path) -> PathBuf {
        std::fs::create_dir_all(dir).unwrap();
        let p = dir.join(self.source.file_name().expect("a file"));
        std::fs::write(&p, &self.yaml).unwrap();
        p
    }
}

/// A fresh directory under the system's temp dir.
pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nash-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The processes of one distributed run; every child is killed when this is dropped.
pub struct DistributedRun {
    pub coordinator: std::process::Child,
    pub agents: Vec<std::process::Child>,
    pub out: PathBuf,
}

impl DistributedRun {
    /// Starts the coordinator (with `coordinator_args` added) and one agent per player.
    /// `agent_scenario` lets a test start an agent with another file.
    pub fn start(
        scenario: &Path,
        players: usize,
        domain: u16,
        out: &Path,
        coordinator_args: &[&str],
        agent_args: &[&str],
        agent_scenario: &dyn Fn(usize) -> PathBuf,
    ) -> DistributedRun {
        use std::process::{Command, Stdio};
        let coord_log = std::fs::File::create(out.with_extension("coordinator.log")).unwrap();
        let coordinator = Command::new(binary("nash_coordinator"))
            .args([
                "--scenario",
                scenario.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--domain-id",
                &domain.to_string(),
                "--quiet",
            ])
            .args(coordinator_args)
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .stdout(Stdio::piped())
            .stderr(coord_log)
            .spawn()
            .expect("start nash_coordinator");
        let agents = (1..=players)
            .map(|p| {
                let log = std::fs::File::create(out.with_extension(format!("agent{p}.log"))).unwrap();
                Command::new(binary("nash_agent"))
                    .args([
                        "--scenario",
                        agent_scenario(p).to_str().unwrap(),
                        "--player",
                        &p.to_string(),
                        "--domain-id",
                        &domain.to_string(),
                    ])
                    .args(agent_args)
                    .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
                    .stdout(Stdio::null())
                    .stderr(log)
                    .spawn()
                    .expect("start nash_agent")
            })
            .collect();
        DistributedRun { coordinator, agents, out: out.to_path_buf() }
    }

    /// Waits for the coordinator, at most `limit`; returns its exit code (None: killed on timeout).
    pub fn wait_coordinator(&mut self, limit: std::time::Duration) -> Option<i32> {
        wait_child(&mut self.coordinator, limit)
    }

    /// Waits (at most 30 s) until the coordinator says the run is under way, then `settle` more.
    pub fn wait_running(&self, settle: std::time::Duration) {
        let start = std::time::Instant::now();
        while !self.coordinator_log().contains("running") && start.elapsed() < std::time::Duration::from_secs(30) {
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        std::thread::sleep(settle);
    }

    pub fn coordinator_log(&self) -> String {
        std::fs::read_to_string(self.out.with_extension("coordinator.log")).unwrap_or_default()
    }

    pub fn agent_log(&self, p: usize) -> String {
        std::fs::read_to_string(self.out.with_extension(format!("agent{p}.log"))).unwrap_or_default()
    }
}

/// Waits for a child at most `limit`; kills it and returns None when it overstays.
pub fn wait_child(c: &mut std::process::Child, limit: std::time::Duration) -> Option<i32> {
    let start = std::time::Instant::now();
    loop {
        if let Ok(Some(st)) = c.try_wait() {
            return Some(st.code().unwrap_or(-1));
        }
        if start.elapsed() > limit {
            let _ = c.kill();
            let _ = c.wait();
            return None;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

impl Drop for DistributedRun {
    fn drop(&mut self) {
        for c in std::iter::once(&mut self.coordinator).chain(self.agents.iter_mut()) {
            if let Ok(None) = c.try_wait() {
                let _ = c.kill();
            }
            let _ = c.wait();
        }
    }
}

/// Sends SIGINT (what Ctrl-C sends) to a child.
pub fn interrupt(c: &std::process::Child) {
    let _ = std::process::Command::new("kill").args(["-INT", &c.id().to_string()]).status();
}

/// Runs `scenario` with `nash_coordinator --in-process` into `out` (no plots): the reference a
/// distributed run must equal byte for byte.
pub fn in_process_reference(scenario: &Path, out: &Path) {
    let st = std::process::Command::new(binary("nash_coordinator"))
        .args([
            "--scenario",
            scenario.to_str().unwrap(),
            "--in-process",
            "--quiet",
            "--no-plots",
            "--out",
            out.to_str().unwrap(),
        ])
        .status()
        .unwrap();
    assert!(st.success(), "the in-process reference run of {} failed", scenario.display());
}

/// Runs a coordinator and one `nash_agent` per entry of `players` (its `--player`: `3`, `1-10`)
/// in a fresh network namespace of its own (`unshare -n`) that has only loopback, after the shell
/// lines `setup` (iptables rules, link flags). `args` go to every process; the logs are
/// `<out>.coordinator.log` and `<out>.agent<p>.log`. Needs root and util-linux `unshare`.
pub fn run_in_namespace(
    setup: &str,
    scenario: &Path,
    out: &Path,
    domain: u16,
    players: &[String],
    args: &[&str],
) -> std::process::Output {
    let (c, a) = (binary("nash_coordinator"), binary("nash_agent"));
    let script = format!(
        r#"set -e
ip link set lo up
{setup}
"{c}" --scenario "{s}" --out "{o}" --domain-id {domain} --quiet --no-plots {args} 2> "{o}.coordinator.log" &
C=$!
for p in {players}; do "{a}" --scenario "{s}" --player $p --domain-id {domain} {args} 2> "{o}.agent$p.log" & done
wait $C
wait"#,
        c = c.display(),
        a = a.display(),
        s = scenario.display(),
        o = out.display(),
        args = args.join(" "),
        players = players.join(" ")
    );
    std::process::Command::new("unshare")
        .args(["-n", "bash", "-c", &script])
        .output()
        .expect("unshare (util-linux) is needed")
}
