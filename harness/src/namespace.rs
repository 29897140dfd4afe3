//! Runs in a network namespace of their own (`unshare -n`): a shell script whose processes have
//! only their own loopback, so they neither hear nor disturb anybody, whatever domain id they
//! use; faults on that loopback (packet loss with iptables, delay and jitter with `nash_netem`);
//! the command lines of a run's processes in the script; and ending every process of the
//! namespace. Needs root and util-linux `unshare`.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::Duration;

use crate::processes::{binary, wait_for};

/// `unshare -n bash -c SCRIPT`, the script run with `set -e` after the namespace's loopback is up.
pub fn command(script: &str) -> Command {
    let mut c = Command::new("unshare");
    c.args(["-n", "bash", "-c", &format!("set -e\nip link set lo up\n{script}")]);
    c
}

/// Waits for a run started with [`command`] at most `limit`, looking every `poll`; when it
/// overstays, ends it ([`end`]) and returns `None`.
pub fn wait(child: &mut Child, limit: Duration, poll: Duration) -> Option<ExitStatus> {
    let st = wait_for(child, limit, poll);
    if st.is_none() {
        end(child);
    }
    st
}

/// Ends a run started with [`command`]: every process in the child's network namespace, then the
/// child (the script's shell, which keeps the namespace alive until it is ended, so no other
/// namespace can take its identity meanwhile). A child that has not entered a namespace of its
/// own yet is only killed itself.
pub fn end(child: &mut Child) {
    let ns = |pid: &str| std::fs::read_link(format!("/proc/{pid}/ns/net")).ok();
    let shell = child.id().to_string();
    let theirs = ns(&shell);
    if theirs.is_some() && theirs != ns("self") {
        for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
            let name = e.file_name();
            let Some(pid) = name.to_str().filter(|p| p.bytes().all(|b| b.is_ascii_digit()) && *p != shell) else {
                continue;
            };
            if ns(pid) == theirs {
                if let Ok(pid) = pid.parse::<libc::pid_t>() {
                    // SAFETY: kill has no memory effects; the pid was in the run's namespace a
                    // moment ago, and that namespace lives while its shell does.
                    unsafe { libc::kill(pid, libc::SIGKILL) };
                }
            }
        }
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// Faults on every datagram of the namespace's loopback.
#[derive(Debug, Clone, Copy, Default)]
pub struct Faults {
    /// Probability that a datagram is dropped (iptables `statistic`), before any delay.
    pub loss: f64,
    /// One-way delay and jitter [ms]: each datagram held for a time uniform in delay ± jitter
    /// (`nash_netem` on an NFQUEUE; this kernel has no netem), which reorders them.
    pub delay_ms: f64,
    pub jitter_ms: f64,
}

impl Faults {
    /// The shell lines that set them up, for the start of a [`command`] script. `nash_netem`'s
    /// ready file and log are `<out>.netem` and `<out>.netem.log`; it ends with the script's shell.
    pub fn setup(&self, out: &Path) -> std::io::Result<String> {
        let o = out.display();
        let mut setup = String::new();
        if self.delay_ms > 0.0 || self.jitter_ms > 0.0 {
            // The queue first, then the rule: a rule without a program drops everything.
            setup += &format!(
                "\"{}\" --delay-ms {} --jitter-ms {} --ready \"{o}.netem\" 2> \"{o}.netem.log\" & disown\nfor i in $(seq 500); do [ -e \"{o}.netem\" ] && break; sleep 0.01; done\n[ -e \"{o}.netem\" ] || {{ echo 'nash_netem did not start' >&2; exit 1; }}\niptables -A INPUT -i lo -j NFQUEUE --queue-num 0\n",
                binary("nash_netem")?.display(),
                self.delay_ms,
                self.jitter_ms
            );
        }
        if self.loss > 0.0 {
            // Inserted first: a lost datagram is dropped before it is delayed.
            setup +=
                &format!("iptables -I INPUT 1 -i lo -m statistic --mode random --probability {} -j DROP\n", self.loss);
        }
        Ok(setup)
    }
}

/// The command lines of a run's processes for a [`command`] script, each with its log
/// `<out>.<tag>.log`: `<out>.coordinator.log`, `<out>.agent3.log`.
pub struct Shell {
    coordinator: PathBuf,
    agent: PathBuf,
    scenario: PathBuf,
    out: PathBuf,
    domain: u16,
}

impl Shell {
    pub fn new(scenario: &Path, out: &Path, domain: u16) -> std::io::Result<Shell> {
        Ok(Shell {
            coordinator: binary("nash_coordinator")?,
            agent: binary("nash_agent")?,
            scenario: scenario.to_path_buf(),
            out: out.to_path_buf(),
            domain,
        })
    }

    /// `nash_coordinator ... --quiet --no-plots ARGS`, logging to `<out>.coordinator.log`.
    pub fn coordinator(&self, args: &str) -> String {
        format!(
            "\"{}\" --scenario \"{}\" --out \"{o}\" --domain-id {} --quiet --no-plots {args} 2> \"{o}.coordinator.log\"",
            self.coordinator.display(),
            self.scenario.display(),
            self.domain,
            o = self.out.display()
        )
    }

    /// `nash_agent --player PLAYER ... ARGS` (PLAYER may be a shell word: `$p`), logging to
    /// `<out>.<tag>.log`.
    pub fn agent(&self, player: &str, args: &str, tag: &str) -> String {
        format!(
            "\"{}\" --scenario \"{}\" --player {player} --domain-id {} {args} 2> \"{}.{tag}.log\"",
            self.agent.display(),
            self.scenario.display(),
            self.domain,
            self.out.display()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Needs root and util-linux `unshare`, as the integration tests that use it.
    #[test]
    fn a_run_that_overstays_is_ended_with_every_process_of_its_namespace() {
        let pids = std::env::temp_dir().join(format!("nash-harness-end-{}", std::process::id()));
        let _ = std::fs::remove_file(&pids);
        let p = pids.display();
        let script = format!("sleep 1000 &\necho $! >> \"{p}\"\nsleep 1000 &\necho $! >> \"{p}\"\nwait");
        let mut shell = command(&script).spawn().expect("unshare");
        // Until both sleeps have started (however long the machine takes to start them; the
        // limit only bounds a hang), then the wait that must end the overstaying run.
        let t = std::time::Instant::now();
        while std::fs::read_to_string(&pids).map_or(0, |s| s.lines().count()) < 2
            && t.elapsed() < Duration::from_secs(60)
        {
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(wait(&mut shell, Duration::from_millis(500), Duration::from_millis(20)).is_none());
        let started: Vec<String> = std::fs::read_to_string(&pids).unwrap().lines().map(str::to_string).collect();
        assert_eq!(started.len(), 2, "{started:?}");
        let alive = |pid: &str| std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| !s.contains(") Z "));
        let t = std::time::Instant::now();
        while started.iter().any(|p| alive(p)) && t.elapsed() < Duration::from_secs(60) {
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(!started.iter().any(|p| alive(p)), "still running: {started:?}");
        let _ = std::fs::remove_file(&pids);
    }
}
