//! `nash_report`: runs the paper's eight cases in process and writes a Markdown report with a
//! table of their errors, x* against the paper's values, and their figures.
//!
//!   nash_report [--scenarios launch_scripts/scenarios] [--out out/report]

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

#[derive(Debug, Parser)]
#[command(name = "nash_report", about = "Runs the paper's eight cases and writes a report")]
struct Cli {
    #[arg(long, default_value = "launch_scripts/scenarios")]
    scenarios: PathBuf,
    #[arg(long, default_value = "out/report")]
    out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let threads = cli.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    match nash_coordinator::output::report::write(&cli.scenarios, &cli.out, threads) {
        Ok((path, cases)) => {
            for c in &cases {
                let s = &c.summary;
                println!(
                    "{:<22} ||x(T) - x*|| = {:.3e}   max over last period = {}",
                    s.scenario,
                    s.ne_error_final,
                    s.ne_error_max_last_period.map_or("-".into(), |v| format!("{v:.3e}"))
                );
            }
            println!("wrote {}", path.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("nash_report: error: {e}");
            ExitCode::FAILURE
        }
    }
}
