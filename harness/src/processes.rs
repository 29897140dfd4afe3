//! The processes of a run on this host: the built binaries, the command lines of a coordinator
//! and of its players, and waiting for them with a time limit.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// Discovery stays on this host: every process of a run gets it (as `launch_scripts/test.sh`
/// sets it), so that runs never reach the network around the machine.
pub const LOCALHOST: (&str, &str) = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST");

/// The directory of the workspace's built binaries: the one this executable is in
/// (`target/<profile>/`), or its parent for a test executable (`target/<profile>/deps/`).
pub fn bin_dir() -> std::io::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    Ok(if dir.file_name().is_some_and(|n| n == "deps") { dir.parent().unwrap_or(dir) } else { dir }.to_path_buf())
}

/// A built binary of the workspace (`nash_coordinator`, `nash_agent`, `nash_netem`, ...), beside
/// this executable; an error saying how to build it when it is not there.
pub fn binary(name: &str) -> std::io::Result<PathBuf> {
    let p = bin_dir()?.join(name);
    if p.exists() {
        Ok(p)
    } else {
        Err(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!("{} is not built (cargo build --release --workspace --bins)", p.display()),
        ))
    }
}

/// `nash_coordinator --scenario S --out OUT --domain-id D --quiet`, discovery on this host; the
/// caller adds options, the standard streams and spawns it.
pub fn coordinator(scenario: &Path, out: &Path, domain: u16) -> std::io::Result<Command> {
    let mut c = Command::new(binary("nash_coordinator")?);
    c.arg("--scenario").arg(scenario).arg("--out").arg(out);
    c.args(["--domain-id", &domain.to_string(), "--quiet"]).env(LOCALHOST.0, LOCALHOST.1);
    Ok(c)
}

/// `nash_agent --scenario S --player P --domain-id D` (P: `3`, or `1-10` for several players in
/// one process), discovery on this host.
pub fn agent(scenario: &Path, player: &str, domain: u16) -> std::io::Result<Command> {
    let mut c = Command::new(binary("nash_agent")?);
    c.arg("--scenario").arg(scenario);
    c.args(["--player", player, "--domain-id", &domain.to_string()]).env(LOCALHOST.0, LOCALHOST.1);
    Ok(c)
}

/// `nash_coordinator --scenario S --in-process --quiet --no-plots --out OUT`: the whole run in one
/// process, the reference a distributed run must equal byte for byte.
pub fn in_process(scenario: &Path, out: &Path) -> std::io::Result<Command> {
    let mut c = Command::new(binary("nash_coordinator")?);
    c.arg("--scenario").arg(scenario).args(["--in-process", "--quiet", "--no-plots", "--out"]).arg(out);
    Ok(c)
}

/// Waits for a child at most `limit`, looking every `poll`: its status, or `None` (still running)
/// when it overstays.
pub fn wait_for(c: &mut Child, limit: Duration, poll: Duration) -> Option<ExitStatus> {
    let start = Instant::now();
    loop {
        if let Ok(Some(st)) = c.try_wait() {
            return Some(st);
        }
        if start.elapsed() > limit {
            return None;
        }
        std::thread::sleep(poll);
    }
}

/// Waits for a child at most `limit`: its exit code (-1 for a child ended by a signal); kills it
/// and returns `None` when it overstays.
pub fn wait_child(c: &mut Child, limit: Duration) -> Option<i32> {
    let st = wait_for(c, limit, Duration::from_millis(20));
    if st.is_none() {
        let _ = c.kill();
        let _ = c.wait();
    }
    st.map(|st| st.code().unwrap_or(-1))
}
