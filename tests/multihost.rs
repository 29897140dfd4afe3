//! Multi-host operation, tested only inside network namespaces of our own: two "hosts" (network
//! namespaces joined by a veth pair, 10.201.x.1 and 10.201.x.2), the coordinator on one, the five
//! players on the other, DDS bound to each host's veth address with `--dds-network`. The run must
//! equal the in-process run bit for bit; and without the option, DDS stays on loopback and the
//! hosts never hear each other. Needs root and iproute2 (`ip netns`), as CI has.

use std::process::{Command, Stdio};
use std::time::Duration;

use nash_tests::{binary, shortened, temp_dir, wait_child};

struct Hosts {
    a: String,
    b: String,
}

fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().expect("iproute2 `ip` is needed for the multi-host test");
    assert!(out.status.success(), "ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr));
}

impl Hosts {
    fn new(tag: u32) -> Hosts {
        let (a, b) = (format!("nash{tag}a"), format!("nash{tag}b"));
        // Left over from an earlier run that was killed, if any.
        for ns in [&a, &b] {
            let _ = Command::new("ip").args(["netns", "del", ns]).stderr(Stdio::null()).status();
        }
        ip(&["netns", "add", &a]);
        ip(&["netns", "add", &b]);
        let h = Hosts { a, b };
        let (va, vb) = (format!("v{tag}a"), format!("v{tag}b"));
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb]);
        ip(&["link", "set", &va, "netns", &h.a]);
        ip(&["link", "set", &vb, "netns", &h.b]);
        for (ns, dev, addr) in [(&h.a, &va, "10.201.0.1/24"), (&h.b, &vb, "10.201.0.2/24")] {
            ip(&["-n", ns, "addr", "add", addr, "dev", dev]);
            ip(&["-n", ns, "link", "set", "lo", "up"]);
            ip(&["-n", ns, "link", "set", dev, "up", "multicast", "on"]);
            ip(&["-n", ns, "route", "add", "239.0.0.0/8", "dev", dev]);
        }
        h
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        let _ = Command::new("ip").args(["netns", "del", &self.a]).status();
        let _ = Command::new("ip").args(["netns", "del", &self.b]).status();
    }
}

/// Runs the coordinator on host a and the five players on host b (`net_*`: the `--dds-network`
/// of each side, or none); returns the coordinator's and the players' exit codes and its log.
fn run_two_hosts(
    hosts: &Hosts,
    scenario: &str,
    out: &std::path::Path,
    domain: &str,
    net_a: Option<&str>,
    net_b: Option<&str>,
    startup: &str,
) -> (Option<i32>, Vec<Option<i32>>, String) {
    let net = |n: Option<&str>| n.map(|a| vec!["--dds-network".to_string(), a.to_string()]).unwrap_or_default();
    let log = out.with_extension("coordinator.log");
    let mut coord = Command::new("ip")
        .args([
            "netns",
            "exec",
            &hosts.a,
            binary("nash_coordinator").to_str().unwrap(),
            "--scenario",
            scenario,
            "--out",
            out.to_str().unwrap(),
            "--domain-id",
            domain,
            "--quiet",
            "--no-plots",
            "--startup-timeout",
            startup,
        ])
        .args(net(net_a))
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let mut agents: Vec<_> = (1..=5)
        .map(|p| {
            Command::new("ip")
                .args([
                    "netns",
                    "exec",
                    &hosts.b,
                    binary("nash_agent").to_str().unwrap(),
                    "--scenario",
                    scenario,
                    "--player",
                    &p.to_string(),
                    "--domain-id",
                    domain,
                    "--startup-timeout",
                    startup,
                ])
                .args(net(net_b))
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect();
    let code = wait_child(&mut coord, Duration::from_secs(120));
    let codes = agents.iter_mut().map(|a| wait_child(a, Duration::from_secs(20))).collect();
    (code, codes, std::fs::read_to_string(&log).unwrap_or_default())
}

#[test]
fn a_run_across_two_network_namespaces_equals_the_in_process_run() {
    let hosts = Hosts::new(std::process::id() % 1000);
    let dir = temp_dir("multihost");
    let scenario = shortened("example2_pi_loss", 0.5, &dir);
    let s = scenario.to_str().unwrap();
    let (dist, local) = (dir.join("distributed"), dir.join("in_process"));
    let (code, players, log) = run_two_hosts(&hosts, s, &dist, "5", Some("10.201.0.1"), Some("10.201.0.2"), "30");
    assert_eq!(code, Some(0), "{log}");
    assert!(players.iter().all(|c| *c == Some(0)), "{players:?}");
    let st = Command::new(binary("nash_coordinator")).args(["--scenario", s, "--in-process", "--quiet", "--no-plots", "--out", local.to_str().unwrap()]).status().unwrap();
    assert!(st.success());
    assert!(std::fs::read(dist.join("trajectory.csv")).unwrap() == std::fs::read(local.join("trajectory.csv")).unwrap(), "the two-host run differs from the in-process run");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The default keeps DDS on loopback: with the same two hosts but no `--dds-network`, the players
/// on the other host are never heard, although a veth with multicast joins the hosts.
#[test]
fn by_default_dds_does_not_leave_loopback() {
    let hosts = Hosts::new(std::process::id() % 1000 + 1000);
    let dir = temp_dir("multihost-default");
    let scenario = shortened("example1_rise", 0.5, &dir);
    let (code, players, log) = run_two_hosts(&hosts, scenario.to_str().unwrap(), &dir.join("run"), "6", None, None, "4");
    assert_eq!(code, Some(1), "{log}");
    assert!(log.contains("players [1, 2, 3, 4, 5] did not join"), "{log}");
    assert!(players.iter().all(|c| *c == Some(1)), "a player on the other host found a coordinator: {players:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
