//! Shared helpers of the integration tests: where the paper's scenarios are, a one-call
//! in-process run, the processes of a distributed run with their logs, and the machine as the
//! tests share it. How processes are started and ended is `nash_harness`'s, which `nash_bench`
//! uses too; these helpers add what a test needs: a failure of the harness fails the test.

use std::path::{Path, PathBuf};
use std::sync::{PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};

use nash_agent::scenario::Scenario;
use nash_coordinator::sim::in_process;
use nash_coordinator::Summary;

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

/// The machine (two cores on CI) as the tests share it: the tests of the one test binary run on
/// parallel threads, and other processes (the rclpy tests' `machine.py`, another `cargo test`)
/// may run beside them. A test whose outcome depends on how promptly its processes run on the wall
/// clock (the real-time runs of `it/realtime.rs`, whose error band grows with every delay) holds
/// it [`machine_alone`]; every other test that starts processes holds it [`machine_shared`], so
/// that these wait while a real-time run goes and run beside each other otherwise. Without
/// this, in one of three runs of the binary on a loaded builder, two real-time runs that went
/// beside other runs of real processes diverged (band 4e4, tolerance 0.05). Tests that only
/// compute in this process take nothing: with two busy loops beside it a real-time run stayed
/// at 1.1e-2 (`it/realtime.rs`).
///
/// Within this binary the lock is this RwLock (which lets a waiting `machine_alone` go before
/// new shared holders); across processes, an flock(2) on [`machine_lock_path`] taken after it
/// (exclusive or shared alike), which `tests/python/machine.py` takes too.
static MACHINE: RwLock<()> = RwLock::new(());

/// The file whose flock(2) holds the machine across processes: `NASH_MACHINE_LOCK`, else
/// `nash-machine.lock` in the temporary directory.
pub fn machine_lock_path() -> PathBuf {
    std::env::var_os("NASH_MACHINE_LOCK")
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("nash-machine.lock"))
}

/// A hold on the machine, released when dropped: the in-process guard and the file locked.
pub struct MachineHold<G> {
    _file: std::fs::File,
    _guard: G,
}

/// flock(2)s the machine's lock file with `op` (`LOCK_EX` or `LOCK_SH`), waiting as long as it
/// takes (another process's test holds it).
fn lock_file(op: libc::c_int) -> std::fs::File {
    use std::os::fd::AsRawFd;
    let path = machine_lock_path();
    let f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .unwrap_or_else(|e| panic!("{}: cannot open the machine's lock file: {e}", path.display()));
    loop {
        // SAFETY: flock(2) on a descriptor this function owns.
        if unsafe { libc::flock(f.as_raw_fd(), op) } == 0 {
            return f;
        }
        let e = std::io::Error::last_os_error();
        assert!(e.kind() == std::io::ErrorKind::Interrupted, "{}: flock: {e}", path.display());
    }
}

/// Holds the machine for this test alone (see [`MACHINE`]) until the guard is dropped.
pub fn machine_alone() -> MachineHold<RwLockWriteGuard<'static, ()>> {
    let guard = MACHINE.write().unwrap_or_else(PoisonError::into_inner);
    MachineHold { _file: lock_file(libc::LOCK_EX), _guard: guard }
}

/// Holds the machine beside other process-starting tests (see [`MACHINE`]) until the guard is
/// dropped.
pub fn machine_shared() -> MachineHold<RwLockReadGuard<'static, ()>> {
    let guard = MACHINE.read().unwrap_or_else(PoisonError::into_inner);
    MachineHold { _file: lock_file(libc::LOCK_SH), _guard: guard }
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

/// Replaces the line `  KEY: ...` (two-space indented, as in the shipped files) by `  KEY: VALUE`
/// ([`nash_harness::with_field`]); fails the test when there is no such line.
pub fn with_field(yaml: &str, key: &str, value: &str) -> String {
    nash_harness::with_field(yaml, key, value).unwrap_or_else(|| panic!("no line `  {key}:` in the scenario"))
}

/// Runs a scenario in process; returns its summary and final x.
pub fn run(s: &Scenario) -> Summary {
    in_process::run_scenario(s).expect("run").0
}

/// A built binary of the workspace (`nash_harness::binary`).
pub fn binary(name: &str) -> PathBuf {
    nash_harness::binary(name).unwrap_or_else(|e| panic!("{e}"))
}

pub use nash_harness::wait_child;

/// The paper case `NAME` with `horizon` [s]: a shorter run of it, loaded
/// ([`Shortened::scenario`]) or written for a process to read ([`Shortened::write`]).
pub fn shortened(name: &str, horizon: f64) -> Shortened {
    Shortened::of(&scenario_path(name), horizon)
}

/// A scenario with another horizon and other fields ([`nash_harness::Shortened`]): a
/// failure fails the test.
#[derive(Debug, Clone)]
pub struct Shortened(pub nash_harness::Shortened);

impl Shortened {
    /// The scenario file `source` with `horizon` [s].
    pub fn of(source: &Path, horizon: f64) -> Shortened {
        Shortened(nash_harness::Shortened::new(source, horizon).unwrap_or_else(|e| panic!("{e}")))
    }

    /// The same with the line `  KEY: ...` replaced by `  KEY: VALUE`.
    pub fn with(self, key: &str, value: &str) -> Shortened {
        Shortened(self.0.with(key, value).unwrap_or_else(|e| panic!("{e}")))
    }

    /// Parsed and validated.
    pub fn scenario(&self) -> Scenario {
        self.0.scenario().expect("valid scenario")
    }

    /// Written as `DIR/<the source's file name>` (DIR created); returns that path.
    pub fn write(&self, dir: &Path) -> PathBuf {
        self.0.write(dir).expect("scenario written")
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
        use std::process::Stdio;
        let coord_log = std::fs::File::create(out.with_extension("coordinator.log")).unwrap();
        let coordinator = nash_harness::coordinator(scenario, out, domain)
            .and_then(|mut c| c.args(coordinator_args).stdout(Stdio::piped()).stderr(coord_log).spawn())
            .expect("start nash_coordinator");
        let agents = (1..=players)
            .map(|p| {
                let log = std::fs::File::create(out.with_extension(format!("agent{p}.log"))).unwrap();
                nash_harness::agent(&agent_scenario(p), &p.to_string(), domain)
                    .and_then(|mut c| c.args(agent_args).stdout(Stdio::null()).stderr(log).spawn())
                    .expect("start nash_agent")
            })
            .collect();
        DistributedRun { coordinator, agents, out: out.to_path_buf() }
    }

    /// Waits for the coordinator, at most `limit`; returns its exit code (None: killed on timeout).
    pub fn wait_coordinator(&mut self, limit: std::time::Duration) -> Option<i32> {
        wait_child(&mut self.coordinator, limit)
    }

    /// Waits until the coordinator says the run is under way, then `settle` more. Panics, with the
    /// coordinator's log, if it has not said so within 120 s (its start-up timeout is 60 s by
    /// default: by then it has ended the run and said why); the limit only bounds a hang.
    pub fn wait_running(&self, settle: std::time::Duration) {
        let start = std::time::Instant::now();
        while !self.coordinator_log().contains("running") {
            assert!(
                start.elapsed() < std::time::Duration::from_secs(120),
                "the run never started:\n{}",
                self.coordinator_log()
            );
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
    let st = nash_harness::in_process(scenario, out).and_then(|mut c| c.status()).unwrap();
    assert!(st.success(), "the in-process reference run of {} failed", scenario.display());
}

/// Runs a coordinator and one `nash_agent` per entry of `players` (its `--player`: `3`, `1-10`)
/// in a fresh network namespace of its own (`unshare -n`) that has only loopback, after the shell
/// lines `setup` (iptables rules, link flags: [`nash_harness::namespace::Faults`]). `args` go to
/// every process; the logs are `<out>.coordinator.log` and `<out>.agent<p>.log`. Needs root and
/// util-linux `unshare`.
pub fn run_in_namespace(
    setup: &str,
    scenario: &Path,
    out: &Path,
    domain: u16,
    players: &[String],
    args: &[&str],
) -> std::process::Output {
    let sh = nash_harness::namespace::Shell::new(scenario, out, domain).unwrap_or_else(|e| panic!("{e}"));
    let args = args.join(" ");
    let script = format!(
        "{setup}\n{} &\nC=$!\nfor p in {}; do {} & done\nwait $C\nwait",
        sh.coordinator(&args),
        players.join(" "),
        sh.agent("$p", &args, "agent$p")
    );
    nash_harness::namespace::command(&script).output().expect("unshare (util-linux) is needed")
}
