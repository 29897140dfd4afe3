//! `nash_bench distributed`: lockstep rounds per second of distributed runs of the five-player
//! cases, beside a ping-pong round trip measured in the same run, with the processes' memory,
//! CPU, context switches and UDP datagrams per round; with `--secure`, each case also secured
//! (DDS Security, a keystore of its own), alternating, so that both are measured in the same
//! minutes. The CPU per datagram of the running phase is quoted beside the raw UDP floor
//! (`udp_floor`), measured before and after the cases.

use std::path::{Path, PathBuf};

use nash_agent::scenario::Scenario;
use nash_msgs::RoundReliability;

use crate::inputs::{median, scenario_files, scratch};
use crate::measured::{distributed_run, RunFigures};
use crate::ping_pong::ping_pong;
use crate::udp_floor;

/// The round traffic's QoS of `--qos`, in the order compared.
fn kinds(qos: &str) -> Vec<RoundReliability> {
    use RoundReliability::{BestEffort, Reliable};
    match qos {
        "reliable" => vec![Reliable],
        "both" => vec![BestEffort, Reliable],
        _ => vec![BestEffort],
    }
}

/// The floor under one round: a ping-pong between two of our nodes, in this same run, with the
/// same QoS as the rounds it is compared with. The median round trip [µs] of each QoS.
fn round_trips(domain: u16, pings: usize, kinds: &[RoundReliability]) -> anyhow::Result<Vec<f64>> {
    let mut rtt = Vec::new();
    for &k in kinds {
        let r = ping_pong(domain, pings, k)?;
        println!("ping-pong between two nodes ({}, loopback, {pings} round trips): median {:.1} µs, p10 {:.1} µs, p90 {:.1} µs", k.env_value(), r.0, r.1, r.2);
        rtt.push(r.0);
    }
    Ok(rtt)
}

/// A keystore for `scenario` (launch_scripts/keystore.sh) in `dir`.
fn keystore(scenario: &Path, dir: &Path) -> anyhow::Result<PathBuf> {
    let ks = dir.join("keystore");
    let _ = std::fs::remove_dir_all(&ks);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/keystore.sh");
    let out = std::process::Command::new("bash").arg(script).arg(&ks).arg(scenario).output()?;
    anyhow::ensure!(out.status.success(), "keystore.sh: {}", String::from_utf8_lossy(&out.stderr));
    Ok(ks)
}

/// The raw UDP floor's options: round trips and datagram size.
pub struct FloorArgs {
    pub pings: usize,
    pub bytes: usize,
}

fn print_header(horizon: f64) {
    println!(
        "distributed lockstep, 5 players, horizon {horizon} s; peak RSS of the coordinator and of the largest player"
    );
    println!("and, per round, the CPU time of all six processes, their context switches and the UDP datagrams sent (start-up included);");
    println!("CPU µs/dgram: the running phase's CPU of all processes per UDP datagram sent (every player joined to the end), × UDP: over the raw floor on two cores");
    println!(
        "{:<20} {:>11} {:>9} {:>7} {:>9} {:>8} {:>9} {:>7} {:>7} {:>9} {:>10} {:>9} {:>9} {:>9} {:>9} {:>12} {:>6}",
        "case",
        "qos",
        "security",
        "rounds",
        "rounds/s",
        "steps/s",
        "µs/round",
        "× RTT",
        "resent",
        "coord MB",
        "player MB",
        "CPU µs/r",
        "switch/r",
        "UDP/r",
        "joined s",
        "CPU µs/dgram",
        "× UDP"
    );
}

/// The row of one run; its rounds per second, the peak RSS of its largest player [MB] and its
/// CPU per datagram [µs].
fn row(s: &Scenario, k: RoundReliability, secured: bool, f: &RunFigures, rtt: f64, floor: f64) -> (f64, f64, f64) {
    let sum = &f.summary;
    let rps = sum["rounds_per_second"].as_f64().unwrap_or(f64::NAN);
    let sps = sum["steps_per_second"].as_f64().unwrap_or(f64::NAN);
    let us = 1e6 / rps;
    let player_mb = f.usage[1..].iter().map(|u| u.peak_rss_kb).max().unwrap_or(0) as f64 / 1024.0;
    let rounds = sum["rounds"].as_f64().unwrap_or(f64::NAN);
    let per_dgram = f.cpu_per_datagram_running();
    println!(
        "{:<20} {:>11} {:>9} {:>7} {:>9.0} {:>8.0} {:>9.1} {:>7.1} {:>7} {:>9.1} {:>10.1} {:>9.0} {:>9.1} {:>9.1} {:>9.2} {:>12.1} {:>6.2}",
        s.name,
        k.env_value(),
        if secured { "secured" } else { "none" },
        sum["rounds"],
        rps,
        sps,
        us,
        us / rtt,
        sum["retransmissions"],
        f.usage[0].peak_rss_kb as f64 / 1024.0,
        player_mb,
        f.cpu() * 1e6 / rounds,
        f.switches() as f64 / rounds,
        f.datagrams as f64 / rounds,
        f.joined_seconds,
        per_dgram,
        per_dgram / floor
    );
    (rps, player_mb, per_dgram)
}

/// Medians of one kind of run over the cases.
#[derive(Default, Clone)]
struct Medians {
    rates: Vec<f64>,
    rss: Vec<f64>,
    joined: Vec<f64>,
    per_dgram: Vec<f64>,
}

pub fn bench(
    dir: &Path,
    horizon: f64,
    domain: u16,
    pings: usize,
    qos: &str,
    secure: bool,
    floor_args: FloorArgs,
) -> anyhow::Result<()> {
    let tmp = scratch("")?;
    let kinds = kinds(qos);
    let floor = |when| udp_floor::measure_and_print(floor_args.pings, floor_args.bytes, when);
    let before = floor("before the cases")?;
    let rtt = round_trips(domain, pings, &kinds)?;
    print_header(horizon);
    let securities: &[bool] = if secure { &[false, true] } else { &[false] };
    let mut m = vec![Medians::default(); kinds.len() * securities.len()];
    for p in scenario_files(dir)? {
        let short = nash_harness::Shortened::new(&p, horizon).map_err(anyhow::Error::msg)?;
        let s = short.scenario()?;
        let file = short.write(&tmp)?;
        let ks = if secure { Some(keystore(&file, &tmp)?) } else { None };
        for (q, &k) in kinds.iter().enumerate() {
            for (j, &secured) in securities.iter().enumerate() {
                let agents: Vec<String> = (1..=s.players).map(|p| p.to_string()).collect();
                let keystore = ks.as_deref().filter(|_| secured);
                let f = distributed_run(&file, &agents, domain, &tmp.join(&s.name), k, keystore)?;
                let (rps, player_mb, per_dgram) = row(&s, k, secured, &f, rtt[q], before.spread().cpu_per_datagram_us);
                let c = &mut m[q * securities.len() + j];
                c.per_dgram.push(per_dgram);
                c.rates.push(rps);
                c.rss.push(player_mb);
                c.joined.push(f.joined_seconds);
            }
        }
    }
    let after = floor("after the cases")?;
    let mean = |f: fn(&udp_floor::Floors) -> f64| (f(&before) + f(&after)) / 2.0;
    let udp = mean(|f| f.spread().cpu_per_datagram_us);
    let udp1 = mean(|f| f.one_core.cpu_per_datagram_us);
    for (q, &k) in kinds.iter().enumerate() {
        for (j, &secured) in securities.iter().enumerate() {
            let c = &m[q * securities.len() + j];
            let d = median(c.per_dgram.clone());
            println!(
                "median CPU per datagram, {}{}: {d:.1} µs = {:.2} × the raw UDP floor on two cores ({udp:.1} µs), {:.2} × on one core ({udp1:.1} µs) (means of before and after; the rows' × UDP are against the two-core floor before)",
                k.env_value(),
                if secured { ", secured" } else { "" },
                d / udp,
                d / udp1
            );
            let r = median(c.rates.clone());
            println!(
                "median over the cases, {}{}: {r:.0} rounds/s ({:.1} µs per round = {:.1} × the ping-pong RTT); peak RSS of a player {:.1} MB; every player joined {:.2} s after the start",
                k.env_value(),
                if secured { ", secured" } else { "" },
                1e6 / r,
                1e6 / r / rtt[q],
                median(c.rss.clone()),
                median(c.joined.clone())
            );
        }
        if secure {
            let (plain, sec) = (&m[q * 2], &m[q * 2 + 1]);
            println!(
                "secured / unsecured, {}: rounds/s {:.2}×, peak RSS of a player {:.2}×, time to every player joined {:.2}× (medians of the same cases, same minutes)",
                k.env_value(),
                median(sec.rates.clone()) / median(plain.rates.clone()),
                median(sec.rss.clone()) / median(plain.rss.clone()),
                median(sec.joined.clone()) / median(plain.joined.clone())
            );
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    Ok(())
}
