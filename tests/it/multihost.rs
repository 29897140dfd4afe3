//! Multi-host operation, tested only inside network namespaces of our own: "hosts" are network
//! namespaces (10.201.0.1, .2, ...) joined by a bridge in a namespace of its own (one veth pair
//! per host), DDS bound to each host's address with `--dds-network`. A run over two and over three
//! hosts must equal the in-process run bit for bit; without the option, DDS stays on loopback and
//! the hosts never hear each other: the run fails at once when the start-up timeout ends, naming
//! the players that did not join. Needs root and iproute2 (`ip netns`), as CI has.

use std::process::{Command, Stdio};
use std::time::Duration;

use nash_tests::{binary, in_process_reference, machine_shared, shortened, temp_dir, wait_child};

/// `count` hosts on one bridge; removed (namespaces, and with them every link) when dropped.
struct Hosts {
    names: Vec<String>,
    switch: String,
}

fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().expect("iproute2 `ip` is needed for the multi-host test");
    assert!(out.status.success(), "ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr));
}

fn del_netns(ns: &str) {
    let _ = Command::new("ip").args(["netns", "del", ns]).stderr(Stdio::null()).status();
}

impl Hosts {
    fn new(tag: u32, count: usize) -> Hosts {
        let h = Hosts { names: (0..count).map(|k| format!("nash{tag}h{k}")).collect(), switch: format!("nash{tag}sw") };
        // Left over from an earlier run that was killed, if any.
        for ns in h.names.iter().chain([&h.switch]) {
            del_netns(ns);
            ip(&["netns", "add", ns]);
        }
        // No multicast snooping: the bridge floods the SPDP multicast to every port.
        ip(&["-n", &h.switch, "link", "add", "br0", "type", "bridge", "mcast_snooping", "0"]);
        ip(&["-n", &h.switch, "link", "set", "br0", "up"]);
        for (k, ns) in h.names.iter().enumerate() {
            let (dev, port) = (format!("v{tag}h{k}"), format!("v{tag}p{k}"));
            ip(&["link", "add", &dev, "type", "veth", "peer", "name", &port]);
            ip(&["link", "set", &dev, "netns", ns]);
            ip(&["link", "set", &port, "netns", &h.switch]);
            ip(&["-n", &h.switch, "link", "set", &port, "master", "br0", "up"]);
            ip(&["-n", ns, "addr", "add", &format!("{}/24", h.addr(k)), "dev", &dev]);
            ip(&["-n", ns, "link", "set", "lo", "up"]);
            ip(&["-n", ns, "link", "set", &dev, "up", "multicast", "on"]);
            ip(&["-n", ns, "route", "add", "239.0.0.0/8", "dev", &dev]);
        }
        h
    }

    fn addr(&self, host: usize) -> String {
        format!("10.201.0.{}", host + 1)
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for ns in self.names.iter().chain([&self.switch]) {
            del_netns(ns);
        }
    }
}

/// How one run ended: the coordinator's exit code and log, and each `nash_agent`'s exit code.
struct Ended {
    coordinator: Option<i32>,
    players: Vec<Option<i32>>,
    log: String,
}

/// Runs the coordinator on host 0 and one `nash_agent` per `(host, --player)` of `agents`; with
/// `networked`, every process binds DDS to its host's address (`--dds-network`), else to
/// loopback (the default).
fn run(
    hosts: &Hosts,
    scenario: &str,
    out: &std::path::Path,
    domain: &str,
    agents: &[(usize, &str)],
    networked: bool,
    startup: &str,
) -> Ended {
    let on = |host: usize, exe: &str| {
        let mut c = Command::new("ip");
        c.args([
            "netns",
            "exec",
            &hosts.names[host],
            binary(exe).to_str().unwrap(),
            "--scenario",
            scenario,
            "--domain-id",
            domain,
            "--startup-timeout",
            startup,
        ]);
        if networked {
            c.args(["--dds-network", &hosts.addr(host)]);
        }
        c.stdout(Stdio::null());
        c
    };
    let log = out.with_extension("coordinator.log");
    let mut coord = on(0, "nash_coordinator")
        .args(["--out", out.to_str().unwrap(), "--quiet", "--no-plots"])
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let mut players: Vec<_> = agents
        .iter()
        .map(|&(host, p)| on(host, "nash_agent").args(["--player", p]).stderr(Stdio::null()).spawn().unwrap())
        .collect();
    let coordinator = wait_child(&mut coord, Duration::from_secs(120));
    let players = players.iter_mut().map(|a| wait_child(a, Duration::from_secs(20))).collect();
    Ended { coordinator, players, log: std::fs::read_to_string(&log).unwrap_or_default() }
}

/// A networked run of `agents` over `hosts` must be bit-equal to the in-process run.
fn bit_equal_across(hosts: &Hosts, tag: &str, domain: &str, agents: &[(usize, &str)]) {
    let dir = temp_dir(tag);
    let scenario = shortened("example2_pi_loss", 0.5).write(&dir);
    let (dist, local) = (dir.join("distributed"), dir.join("in_process"));
    let end = run(hosts, scenario.to_str().unwrap(), &dist, domain, agents, true, "30");
    assert_eq!(end.coordinator, Some(0), "{}", end.log);
    assert!(end.players.iter().all(|c| *c == Some(0)), "{:?}", end.players);
    in_process_reference(&scenario, &local);
    assert!(
        std::fs::read(dist.join("trajectory.csv")).unwrap() == std::fs::read(local.join("trajectory.csv")).unwrap(),
        "the {tag} run differs from the in-process run"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_across_two_hosts_equals_the_in_process_run() {
    let _machine = machine_shared();
    let hosts = Hosts::new(std::process::id() % 1000, 2);
    bit_equal_across(&hosts, "multihost2", "5", &[(1, "1"), (1, "2"), (1, "3"), (1, "4"), (1, "5")]);
}

/// Three hosts: the coordinator and player 1 on the first, players 2 and 3 in one process on the
/// second, 4 and 5 one process each on the third.
#[test]
fn a_run_across_three_hosts_equals_the_in_process_run() {
    let _machine = machine_shared();
    let hosts = Hosts::new(std::process::id() % 1000 + 1000, 3);
    bit_equal_across(&hosts, "multihost3", "7", &[(0, "1"), (1, "2,3"), (2, "4"), (2, "5")]);
}

/// The default keeps DDS on loopback: with the same three hosts but no `--dds-network`, the
/// coordinator hears the player on its own host only, and the players of the two other hosts hear
/// nobody, although a bridge with multicast joins the hosts. The coordinator fails when its
/// start-up timeout ends, naming the players that did not join; every player exits 1.
#[test]
fn by_default_dds_does_not_leave_loopback() {
    let _machine = machine_shared();
    let hosts = Hosts::new(std::process::id() % 1000 + 2000, 3);
    let dir = temp_dir("multihost-default");
    let scenario = shortened("example1_rise", 0.5).write(&dir);
    let start = std::time::Instant::now();
    let end = run(
        &hosts,
        scenario.to_str().unwrap(),
        &dir.join("run"),
        "6",
        &[(0, "1"), (1, "2,3"), (2, "4"), (2, "5")],
        false,
        "10",
    );
    assert_eq!(end.coordinator, Some(1), "{}", end.log);
    assert!(
        end.log.contains("player 1 joined"),
        "the player on the coordinator's host was not heard over loopback: {}",
        end.log
    );
    assert!(end.log.contains("players [2, 3, 4, 5] did not join"), "{}", end.log);
    assert!(end.players.iter().all(|c| *c == Some(1)), "a player did not fail cleanly: {:?}", end.players);
    // Ended by the 10 s start-up timeout (which a loaded machine's discovery fits in many times
    // over), not by the test's limits.
    assert!(start.elapsed() < Duration::from_secs(60), "took {:?}", start.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}
