//! `nash_bench in-process`: RK4 steps per second of the in-process simulator, by wall time and by
//! the thread's CPU time, and the heap allocations per step of its loop.

use std::path::Path;

use nash_agent::scenario::Scenario;
use nash_agent::Game;
use nash_coordinator::sim::in_process;
use nash_harness::allocations::allocations;

use crate::inputs::{median, scenario_files};

/// CPU time of the calling thread [s] (CLOCK_THREAD_CPUTIME_ID, to the nanosecond): what a run
/// costs on one core, whatever else the machine runs.
fn thread_cpu_seconds() -> Option<f64> {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec into the pointer it is given.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    (rc == 0).then_some(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9)
}

/// What [`measure`] found for one case.
struct InProcessFigures {
    /// Median steps per second of wall time, and of the thread's CPU time.
    wall: f64,
    cpu: Option<f64>,
    /// Heap allocations per step inside the step loop: counted between the loop's first and
    /// last progress call (one per simulated second), so set-up and the summary are left out.
    allocations_per_step: Option<f64>,
}

/// Medians over `repeats` runs, and the allocations per step of the loop.
fn measure(s: &Scenario, repeats: usize) -> anyhow::Result<InProcessFigures> {
    let game = Game { players: s.players, dim: s.dim, costs: &s.costs };
    let ne = game.solve_nash(&s.initial_action)?;
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    let mut allocations_per_step = None;
    for _ in 0..repeats {
        // (t, allocations so far) at the first and the last progress call.
        let mut marks: Vec<(f64, u64)> = Vec::with_capacity(2);
        let c0 = thread_cpu_seconds();
        let done = in_process::run(s, ne.x.clone(), |t, _| {
            let mark = (t, allocations());
            if marks.len() < 2 {
                marks.push(mark);
            } else {
                marks[1] = mark;
            }
        });
        let c1 = thread_cpu_seconds();
        if let Some(f) = done.failure {
            anyhow::bail!("{}: {f}", s.name);
        }
        wall.push(s.integration.steps as f64 / done.wall_seconds);
        cpu.extend(c0.zip(c1).map(|(a, b)| s.integration.steps as f64 / (b - a).max(1e-9)));
        if let [(t0, a0), (t1, a1)] = marks[..] {
            allocations_per_step = Some((a1 - a0) as f64 / ((t1 - t0) / s.integration.dt).round());
        }
    }
    Ok(InProcessFigures { wall: median(wall), cpu: (!cpu.is_empty()).then(|| median(cpu)), allocations_per_step })
}

/// A row of the table.
fn row(s: &Scenario, f: &InProcessFigures) -> String {
    let cpu = f.cpu.map_or("-".to_string(), |c| format!("{c:.0}"));
    let allocations = f.allocations_per_step.map_or("-".to_string(), |a| format!("{a}"));
    format!(
        "{:<22} {:>8} {:>10} {:>14.0} {:>14} {:>12}",
        s.name, s.players, s.integration.steps, f.wall, cpu, allocations
    )
}

pub fn bench(dir: &Path, repeats: usize) -> anyhow::Result<()> {
    println!("in-process RK4 steps per second on one core (median of {repeats}; by wall time, and by the thread's CPU time, which other load disturbs less)");
    println!(
        "{:<22} {:>8} {:>10} {:>14} {:>14} {:>12}",
        "case", "players", "steps", "steps/s wall", "steps/s CPU", "allocs/step"
    );
    for p in scenario_files(dir)? {
        let s = Scenario::load(&p)?;
        println!("{}", row(&s, &measure(&s, repeats)?));
    }
    let mut base = None;
    for n in [5, 10, 20, 50] {
        let s = Scenario::from_yaml(&nash_coordinator::sim::generated::ring_game(n, 2.0), &format!("ring{n}"))?;
        let f = measure(&s, repeats)?;
        let rate = f.cpu.unwrap_or(f.wall);
        let b = *base.get_or_insert(rate);
        println!("{}   cost per step × {:.1} vs N = 5", row(&s, &f), b / rate);
    }
    Ok(())
}
