//! Scenario files changed field by field, as text: a shorter run of a paper case is the same file
//! with another `horizon`, so that what it runs is what a user would run from that file.

use std::path::{Path, PathBuf};

use nash_agent::scenario::{Scenario, ScenarioError};

/// Replaces the line `  KEY: ...` (two-space indented, as in the shipped files) by `  KEY: VALUE`;
/// `None` when there is no such line.
pub fn with_field(yaml: &str, key: &str, value: &str) -> Option<String> {
    let prefix = format!("  {key}:");
    let mut found = false;
    let out: Vec<String> = yaml
        .lines()
        .map(|l| {
            if l.starts_with(&prefix) {
                found = true;
                format!("{prefix} {value}")
            } else {
                l.to_string()
            }
        })
        .collect();
    found.then(|| out.join("\n") + "\n")
}

/// A scenario file with its `integration.horizon` replaced (and any other field, [`Shortened::with`]):
/// a shorter run of a paper case. Loaded with [`Shortened::scenario`], written with
/// [`Shortened::write`] for a process to read.
#[derive(Debug, Clone)]
pub struct Shortened {
    /// The file it comes from.
    pub source: PathBuf,
    /// Its text, changed.
    pub yaml: String,
}

impl Shortened {
    /// The file `source` with `horizon` [s]; the error names the file.
    pub fn new(source: &Path, horizon: f64) -> Result<Shortened, String> {
        let text = std::fs::read_to_string(source).map_err(|e| format!("reading {}: {e}", source.display()))?;
        Shortened { source: source.to_path_buf(), yaml: text }.with("horizon", &horizon.to_string())
    }

    /// The same with the line `  KEY: ...` replaced by `  KEY: VALUE`.
    pub fn with(self, key: &str, value: &str) -> Result<Shortened, String> {
        match with_field(&self.yaml, key, value) {
            Some(yaml) => Ok(Shortened { yaml, ..self }),
            None => Err(format!("{}: no `  {key}:` line", self.source.display())),
        }
    }

    /// Parsed and validated (named by its source file in errors).
    pub fn scenario(&self) -> Result<Scenario, ScenarioError> {
        Scenario::from_yaml(&self.yaml, &self.source.display().to_string())
    }

    /// Writes it as `DIR/<the source's file name>` (creating DIR) and returns that path.
    pub fn write(&self, dir: &Path) -> std::io::Result<PathBuf> {
        std::fs::create_dir_all(dir)?;
        let name = self.source.file_name().unwrap_or("scenario.yaml".as_ref());
        let p = dir.join(name);
        std::fs::write(&p, &self.yaml)?;
        Ok(p)
    }
}
