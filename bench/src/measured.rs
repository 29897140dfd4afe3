//! One distributed run, measured: a coordinator and its `nash_agent` processes (started as the
//! tests start them, `nash_harness`), each process's peak RSS, CPU time and context switches from
//! `wait4` when it is reaped, its CPU time from /proc at the moment every player was present, the
//! UDP datagrams sent, and the start-up from the coordinator's log.

use std::io::BufRead;
use std::path::Path;
use std::process::{ChildStderr, Stdio};
use std::time::{Duration, Instant};

/// CPU time (user + system) [s] of a live process, all its threads, from /proc (10 ms ticks).
fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which is in parentheses and may hold spaces).
    let f: Vec<&str> = stat[stat.rfind(')')? + 2..].split_whitespace().collect();
    let ticks = 100.0; // USER_HZ on Linux
    Some((f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?) / ticks)
}

/// UDP datagrams sent in this network namespace so far (/proc/net/snmp, `Udp: OutDatagrams`).
fn udp_out_datagrams() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/net/snmp").ok()?;
    let mut lines = s.lines().filter(|l| l.starts_with("Udp:"));
    let (head, vals) = (lines.next()?, lines.next()?);
    let k = head.split_whitespace().position(|h| h == "OutDatagrams")?;
    vals.split_whitespace().nth(k)?.parse().ok()
}

/// Does this process share the network namespace of PID 1 (the host's, usually)? Then the UDP
/// counts include every other process of the host.
pub fn in_host_network_namespace() -> bool {
    let ns = |p: &str| std::fs::read_link(format!("/proc/{p}/ns/net")).ok();
    ns("self").is_some() && ns("self") == ns("1")
}

/// What one process used over its whole life, from `wait4` when it was reaped.
#[derive(Debug, Clone, Copy, Default)]
pub struct ProcessUsage {
    /// Peak resident memory [kB] (ru_maxrss).
    pub peak_rss_kb: u64,
    /// CPU time, user + system, all threads [s].
    pub cpu: f64,
    /// Context switches, voluntary + involuntary.
    pub switches: u64,
    /// CPU time [s] from the moment the coordinator said every player was present (/proc).
    pub cpu_running: f64,
}

/// Waits for child `pid` without blocking: its exit code and usage once it has exited.
fn reap(pid: u32) -> Option<(i32, ProcessUsage)> {
    let mut status = 0;
    // SAFETY: wait4 writes only into the two out-parameters, which live on this stack frame.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::wait4(pid as i32, &mut status, libc::WNOHANG, &mut ru) };
    if r != pid as i32 {
        return None;
    }
    let code = if libc::WIFEXITED(status) { libc::WEXITSTATUS(status) } else { 128 + libc::WTERMSIG(status) };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    let usage = ProcessUsage {
        peak_rss_kb: ru.ru_maxrss as u64,
        cpu: secs(ru.ru_utime) + secs(ru.ru_stime),
        switches: (ru.ru_nvcsw + ru.ru_nivcsw) as u64,
        cpu_running: 0.0,
    };
    Some((code, usage))
}

/// What one distributed run measured.
pub struct RunFigures {
    pub summary: serde_json::Value,
    /// Per process, the coordinator first, then each `nash_agent` process.
    pub usage: Vec<ProcessUsage>,
    /// UDP datagrams sent during the whole run, and from the moment every player was present.
    pub datagrams: u64,
    pub datagrams_running: u64,
    /// From the spawn of the processes to the coordinator's "waiting for N players" (it has
    /// solved for x* and built its node), and to its "all N players present" (every player
    /// discovered it and joined) [s].
    pub ready_seconds: f64,
    pub joined_seconds: f64,
}

impl RunFigures {
    pub fn cpu(&self) -> f64 {
        self.usage.iter().map(|u| u.cpu).sum()
    }

    pub fn switches(&self) -> u64 {
        self.usage.iter().map(|u| u.switches).sum()
    }

    /// CPU [µs] of all processes per UDP datagram sent, in the running phase.
    pub fn cpu_per_datagram_running(&self) -> f64 {
        self.usage.iter().map(|u| u.cpu_running).sum::<f64>() * 1e6 / self.datagrams_running.max(1) as f64
    }
}

/// Kills (by pid) whatever child of one run is still alive when the run is abandoned; a child
/// leaves the list when it is reaped, so no pid that may have been reused is ever signalled.
struct Children(Vec<Option<u32>>);

impl Drop for Children {
    fn drop(&mut self) {
        for pid in self.0.iter().flatten() {
            // SAFETY: plain syscalls on our own children's pids (not yet reaped, so not reused).
            unsafe {
                libc::kill(*pid as i32, libc::SIGKILL);
                libc::waitpid(*pid as i32, std::ptr::null_mut(), 0);
            }
        }
    }
}

/// Starts the coordinator (its log piped to us) and one `nash_agent` per entry of `agents`.
fn start(
    scenario: &Path,
    agents: &[String],
    domain: u16,
    out: &Path,
    qos: nash_msgs::RoundReliability,
    keystore: Option<&Path>,
) -> anyhow::Result<(Children, ChildStderr)> {
    let env = [("NASH_ROUND_QOS", qos.env_value()), ("RUST_LOG", "info,rustdds=error,ros2_client=error")];
    // Secured: each process its own enclave of the keystore (Enforce), as run.sh --keystore does.
    let security = |enclave: String| -> Vec<(&'static str, String)> {
        let Some(ks) = keystore else { return Vec::new() };
        vec![
            ("ROS_SECURITY_ENABLE", "true".into()),
            ("ROS_SECURITY_STRATEGY", "Enforce".into()),
            ("ROS_SECURITY_KEYSTORE", ks.display().to_string()),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", enclave),
        ]
    };
    let mut coord = nash_harness::coordinator(scenario, out, domain)?
        .arg("--no-plots")
        .envs(env)
        .envs(security("/nash/coordinator".into()))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()?;
    let mut children = Children(vec![Some(coord.id())]);
    for p in agents {
        let a = nash_harness::agent(scenario, p, domain)?
            .envs(env)
            .envs(security(format!("/nash/player_{p}")))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()?;
        children.0.push(Some(a.id()));
    }
    Ok((children, coord.stderr.take().expect("piped")))
}

/// What the coordinator's log told, line by line as it came.
struct LogTimes {
    /// Seconds from the start to "waiting for".
    ready: Option<f64>,
    /// Seconds from the start to "players present; running", and then the CPU of each process
    /// and the UDP count.
    at_join: Option<(f64, Vec<f64>, u64)>,
    /// Its last 20 lines.
    tail: Vec<String>,
}

/// Reads the coordinator's log on a thread of its own until it ends.
fn watch(log: ChildStderr, started: Instant, pids: Vec<u32>) -> std::thread::JoinHandle<LogTimes> {
    std::thread::spawn(move || {
        let mut seen = LogTimes { ready: None, at_join: None, tail: Vec::new() };
        for line in std::io::BufReader::new(log).lines().map_while(Result::ok) {
            if seen.ready.is_none() && line.contains("waiting for") {
                seen.ready = Some(started.elapsed().as_secs_f64());
            }
            if seen.at_join.is_none() && line.contains("players present; running") {
                let t = started.elapsed().as_secs_f64();
                let cpu: Vec<f64> = pids.iter().map(|&p| cpu_seconds(p).unwrap_or(0.0)).collect();
                seen.at_join = Some((t, cpu, udp_out_datagrams().unwrap_or(0)));
            }
            seen.tail.push(line);
            if seen.tail.len() > 20 {
                seen.tail.remove(0);
            }
        }
        seen
    })
}

/// Reaps every child (the coordinator first in the list), each as soon as it ends; fails when
/// players are still running 30 s after the coordinator ended (they are killed then).
fn reap_all(children: &mut Children, scenario: &Path) -> anyhow::Result<Vec<(i32, ProcessUsage)>> {
    let pids: Vec<u32> = children.0.iter().flatten().copied().collect();
    let mut usage = vec![None; pids.len()];
    let mut coordinator_done: Option<Instant> = None;
    while usage.iter().any(|u| u.is_none()) {
        for (k, &pid) in pids.iter().enumerate() {
            if usage[k].is_none() {
                usage[k] = reap(pid);
                if usage[k].is_some() {
                    children.0[k] = None;
                }
            }
        }
        if usage[0].is_some() {
            let since = *coordinator_done.get_or_insert_with(Instant::now);
            anyhow::ensure!(
                since.elapsed() < Duration::from_secs(30),
                "players still running 30 s after the coordinator of {} ended",
                scenario.display()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(usage.into_iter().map(|u| u.expect("reaped")).collect())
}

/// One distributed run of `scenario`: a coordinator and one `nash_agent` per entry of `agents`
/// (its `--player`: `3`, `1-10`), round QoS `qos`. The coordinator's log is read as it comes: the
/// instants of "waiting for" and "all players present" give the start-up, and at the second the
/// CPU of every process and the UDP count are read, so that the running phase can be told from
/// the start-up. Each process's peak RSS, CPU and context switches come from `wait4`.
pub fn distributed_run(
    scenario: &Path,
    agents: &[String],
    domain: u16,
    out: &Path,
    qos: nash_msgs::RoundReliability,
    keystore: Option<&Path>,
) -> anyhow::Result<RunFigures> {
    let started = Instant::now();
    let udp0 = udp_out_datagrams().unwrap_or(0);
    let (mut children, log) = start(scenario, agents, domain, out, qos, keystore)?;
    let reader = watch(log, started, children.0.iter().flatten().copied().collect());
    let usage = reap_all(&mut children, scenario)?;
    let datagrams_end = udp_out_datagrams().unwrap_or(0);
    let LogTimes { ready, at_join, tail } = reader.join().expect("log reader");
    let code = usage[0].0;
    anyhow::ensure!(
        code == 0,
        "the distributed run of {} failed (exit {code}); the coordinator's last lines:\n{}",
        scenario.display(),
        tail.join("\n")
    );
    let failed: Vec<_> = usage.iter().skip(1).zip(agents).filter(|(u, _)| u.0 != 0).map(|(_, a)| a.clone()).collect();
    anyhow::ensure!(
        failed.is_empty(),
        "the nash_agent of players {failed:?} failed in the run of {}",
        scenario.display()
    );
    let (joined, cpu_at_join, udp_at_join) =
        at_join.ok_or_else(|| anyhow::anyhow!("the coordinator never said that all players were present"))?;
    let usage = usage
        .iter()
        .zip(&cpu_at_join)
        .map(|(u, &c)| ProcessUsage { cpu_running: (u.1.cpu - c).max(0.0), ..u.1 })
        .collect();
    Ok(RunFigures {
        summary: serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?,
        usage,
        datagrams: datagrams_end.saturating_sub(udp0),
        datagrams_running: datagrams_end.saturating_sub(udp_at_join),
        ready_seconds: ready.unwrap_or(f64::NAN),
        joined_seconds: joined,
    })
}
