//! What the benchmarks share: the scenario files of a folder, a scratch directory, the median of
//! timings.

use std::path::{Path, PathBuf};

/// The median of `v` (the upper one of an even count).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// The scenario files (`*.yaml`) of `dir` whose plant is simulated (the paper's cases; robot
/// scenarios, `plant.external`, run on robots only), sorted.
pub fn scenario_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut names: Vec<_> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
        .collect();
    names.sort();
    let mut simulated = Vec::with_capacity(names.len());
    for p in names {
        if nash_agent::Scenario::load(&p)?.plant.external.is_none() {
            simulated.push(p);
        }
    }
    Ok(simulated)
}

/// A scratch directory of this benchmark, `<temp>/nash-bench<tag>-<pid>` (removed at its end).
pub fn scratch(tag: &str) -> anyhow::Result<PathBuf> {
    let tmp = std::env::temp_dir().join(format!("nash-bench{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    Ok(tmp)
}
