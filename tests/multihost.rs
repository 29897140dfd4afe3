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
        let _ = Command::new("ip").args(["netns", "del", &a]).status();
        let _ = Command::new("ip").args(["netns", "del", &b]).status();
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

#[test]
fn a_run_across_two_network_namespaces_equals_the_in_process_run() {
    let hosts = Hosts::new(std::process::id() % 1000);
    let dir = temp_dir("multihost");
    let scenario = shortened("example2_pi_loss", 0.5, &dir);
    let s = scenario.to_str().unwrap();
    let (dist, local) = (dir.join("distributed"), dir.join("in_process"));
    let mut coord = Command::new("ip")
        .args(["netns", "exec", &hosts.a, binary("nash_coordinator").to_str().unwrap(), "--scenario", s, "--out", dist.to_str().unwrap(), "--domain-id", "5", "--dds-network", "10.201.0.1", "--quiet", "--no-plots", "--startup-timeout", "30"])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("coordinator.log")).unwrap())
        .spawn()
        .unwrap();
    let mut agents: Vec<_> = (1..=5)
        .map(|p| {
            Command::new("ip")
                .args(["netns", "exec", &hosts.b, binary("nash_agent").to_str().unwrap(), "--scenario", s, "--player", &p.to_string(), "--domain-id", "5", "--dds-network", "10.201.0.2", "--startup-timeout", "30"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect();
    let code = wait_child(&mut coord, Duration::from_secs(120));
    for a in &mut agents {
        let _ = wait_child(a, Duration::from_secs(10));
    }
    let log = std::fs::read_to_string(dir.join("coordinator.log")).unwrap_or_default();
    assert_eq!(code, Some(0), "{log}");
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
    let s = scenario.to_str().unwrap();
    let out = dir.join("run");
    let mut coord = Command::new("ip")
        .args(["netns", "exec", &hosts.a, binary("nash_coordinator").to_str().unwrap(), "--scenario", s, "--out", out.to_str().unwrap(), "--domain-id", "6", "--quiet", "--no-plots", "--startup-timeout", "4"])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("coordinator.log")).unwrap())
        .spawn()
        .unwrap();
    let mut agents: Vec<_> = (1..=5)
        .map(|p| {
            Command::new("ip")
                .args(["netns", "exec", &hosts.b, binary("nash_agent").to_str().unwrap(), "--scenario", s, "--player", &p.to_string(), "--domain-id", "6", "--startup-timeout", "5"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect();
    let code = wait_child(&mut coord, Duration::from_secs(30));
    for a in &mut agents {
        assert_eq!(wait_child(a, Duration::from_secs(15)), Some(1), "a player on the other host found a coordinator");
    }
    let log = std::fs::read_to_string(dir.join("coordinator.log")).unwrap_or_default();
    assert_eq!(code, Some(1), "{log}");
    assert!(log.contains("players [1, 2, 3, 4, 5] did not join"), "{log}");
    let _ = std::fs::remove_dir_all(&dir);
}
