//! `nash_bench scale`: distributed runs of the generated ring game for N players, one
//! `nash_agent` process per player and several per process: rounds per second, start-up,
//! memory, where the CPU goes, datagrams, and bit-equality with the in-process run.

use std::path::Path;

use crate::inputs::scratch;
use crate::measured::{distributed_run, in_host_network_namespace, RunFigures};
use crate::udp_floor;

/// `--player` of each `nash_agent` process: N players, `k` to a process.
fn player_groups(n: usize, k: usize) -> Vec<String> {
    (1..=n).step_by(k).map(|a| if k == 1 { a.to_string() } else { format!("{a}-{}", (a + k - 1).min(n)) }).collect()
}

fn print_header(first_n: usize) {
    println!("distributed lockstep of the generated ring game (nash_coordinator::sim::generated::ring_game: dim 2, eq16, RISE, RK4 at 1 ms), best effort");
    println!("start-up: from spawning the processes to every player joined (in brackets: to the coordinator waiting, x* solved and its node up)");
    println!("RSS: peak, the coordinator, the largest nash_agent process, all processes; CPU and UDP datagrams per round: from every player joined to the end");
    println!("in-proc: µs per round of the same game in one process, no middleware (the arithmetic: all players and the plant, one core)");
    if in_host_network_namespace() {
        println!("note: this runs in the host's network namespace, so the UDP counts include other processes; `unshare -n` gives a clean count");
    }
    println!(
        "{:>3} {:>4} {:>5} {:>6} {:>8} {:>9} {:>6} {:>12} {:>6} {:>8} {:>8} {:>8} {:>10} {:>11} {:>7} {:>7} {:>6} {:>8} {:>8} {:>6}",
        "N",
        "/pr",
        "procs",
        "rounds",
        "rounds/s",
        "µs/round",
        format!("×N={first_n}"),
        "start-up s",
        "resent",
        "coord MB",
        "proc MB",
        "total MB",
        "coord µs/r",
        "player µs/r",
        "UDP/r",
        "µs/UDP",
        "× UDP",
        "switch/r",
        "in-proc",
        "equal"
    );
}

/// The in-process run of one game: the reference trajectory, and its µs per round (the
/// arithmetic alone).
fn in_process(file: &Path, local: &Path, n: usize) -> anyhow::Result<(Vec<u8>, f64)> {
    let st = nash_harness::in_process(file, local)?.stdout(std::process::Stdio::null()).status()?;
    anyhow::ensure!(st.success(), "the in-process run of ring{n} failed");
    let reference = std::fs::read(local.join("trajectory.csv"))?;
    let inproc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(local.join("summary.json"))?)?;
    let inproc_us = inproc["wall_seconds"].as_f64().unwrap_or(f64::NAN) * 1e6
        / (4.0 * inproc["steps"].as_f64().unwrap_or(f64::NAN));
    Ok((reference, inproc_us))
}

/// What one hosting of the largest N cost per round, for the closing lines.
struct Cost {
    per_process: usize,
    rounds_per_second: f64,
    us: f64,
    coordinator_cpu: f64,
    player_cpu: f64,
    udp: f64,
    startup: f64,
    inproc_us: f64,
}

/// The row of one run (N players, `groups` processes); `base` is the µs per round of the first
/// N with the same hosting.
fn row(n: usize, groups: usize, f: &RunFigures, base: f64, cost: &Cost, floor: f64, equal: bool) {
    let mb = |kb: u64| kb as f64 / 1024.0;
    let per_dgram = f.cpu_per_datagram_running();
    println!(
        "{:>3} {:>4} {:>5} {:>6} {:>8.0} {:>9.0} {:>6.2} {:>5.2} ({:>4.2}) {:>6} {:>8.1} {:>8.1} {:>8.0} {:>10.0} {:>11.0} {:>7.1} {:>7.1} {:>6.2} {:>8.1} {:>8.1} {:>6}",
        n,
        cost.per_process,
        groups + 1,
        f.summary["rounds"],
        cost.rounds_per_second,
        cost.us,
        cost.us / base,
        f.joined_seconds,
        f.ready_seconds,
        f.summary["retransmissions"],
        mb(f.usage[0].peak_rss_kb),
        mb(f.usage[1..].iter().map(|u| u.peak_rss_kb).max().unwrap_or(0)),
        mb(f.usage.iter().map(|u| u.peak_rss_kb).sum()),
        cost.coordinator_cpu,
        cost.player_cpu,
        cost.udp,
        per_dgram,
        per_dgram / floor,
        f.switches() as f64 / f.summary["rounds"].as_f64().unwrap_or(f64::NAN),
        cost.inproc_us,
        if equal { "yes" } else { "NO" }
    );
}

fn print_costs(n: usize, last: &[Cost]) {
    println!("where the cost goes at N = {n} (per round, from every player joined to the end):");
    for c in last {
        let (k, us, coord, players, udp, startup, inproc) =
            (c.per_process, c.us, c.coordinator_cpu, c.player_cpu, c.udp, c.startup, c.inproc_us);
        let cpu = coord + players;
        println!(
            "  {k} per process: {us:.0} µs of wall time; {cpu:.0} µs of CPU = coordinator {coord:.0} ({:.0} %) + players {players:.0} ({:.0} %); {udp:.0} UDP datagrams, {:.1} µs of CPU each; the arithmetic alone (in process) {inproc:.0} µs ({:.1} % of the CPU); start-up {startup:.1} s",
            100.0 * coord / cpu,
            100.0 * players / cpu,
            cpu / udp,
            100.0 * inproc / cpu
        );
    }
}

pub fn bench(ns: &[usize], per_process: &[usize], budget: usize, domain: u16) -> anyhow::Result<()> {
    let tmp = scratch("-scale")?;
    let floor = |when| udp_floor::measure_and_print(udp_floor::PINGS, udp_floor::BYTES, when);
    let before = floor("before the runs")?.spread().cpu_per_datagram_us;
    println!("× UDP: µs/UDP over the raw floor on two cores measured before the runs; switch/r: context switches of all processes per round (whole run, from wait4)");
    print_header(ns[0]);
    let mut base: Vec<Option<f64>> = vec![None; per_process.len()];
    let mut all_equal = true;
    // What the largest N cost, per hosting.
    let mut last = Vec::new();
    for &n in ns {
        let rounds = (budget / n).max(400) / 4 * 4;
        let horizon = rounds as f64 / 4000.0;
        let file = tmp.join(format!("ring{n}.yaml"));
        std::fs::write(&file, nash_coordinator::sim::generated::ring_game(n, horizon))?;
        // The reference, and the arithmetic alone.
        let (reference, inproc_us) = in_process(&file, &tmp.join(format!("ring{n}_in_process")), n)?;
        last.clear();
        for (q, &k) in per_process.iter().enumerate() {
            let k = k.min(n);
            let groups = player_groups(n, k);
            let out = tmp.join(format!("ring{n}_by{k}"));
            let f = distributed_run(&file, &groups, domain, &out, nash_msgs::RoundReliability::BestEffort, None)?;
            let equal = std::fs::read(out.join("trajectory.csv"))? == reference;
            all_equal &= equal;
            let rps = f.summary["rounds_per_second"].as_f64().unwrap_or(f64::NAN);
            let r = f.summary["rounds"].as_f64().unwrap_or(f64::NAN);
            let cost = Cost {
                per_process: k,
                rounds_per_second: rps,
                us: 1e6 / rps,
                coordinator_cpu: f.usage[0].cpu_running * 1e6 / r,
                player_cpu: f.usage[1..].iter().map(|u| u.cpu_running).sum::<f64>() * 1e6 / r,
                udp: f.datagrams_running as f64 / r,
                startup: f.joined_seconds,
                inproc_us,
            };
            let b = *base[q].get_or_insert(cost.us);
            row(n, groups.len(), &f, b, &cost, before, equal);
            last.push(cost);
        }
    }
    print_costs(ns[ns.len() - 1], &last);
    floor("after the runs")?;
    let _ = std::fs::remove_dir_all(&tmp);
    anyhow::ensure!(all_equal, "a distributed run differed from the in-process run (`NO` above)");
    Ok(())
}
