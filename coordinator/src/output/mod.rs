//! What is drawn and tabled from runs: a run's figures, the figures of a real-time study, parameter
//! sweeps (many in-process runs in parallel, a table of their metrics) and the paper report.
//!
//! Architecture invariant: nothing below this layer draws or tables; runs do not depend on it.

pub mod plot;
pub mod realtime_plot;
pub mod report;
pub mod sweep;
