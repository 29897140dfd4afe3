//! What people look at: figures of every kind of run, the paper report, and sweeps, through the
//! real binaries; bad arguments get clear errors.

use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

use nash_tests::{binary, machine_shared, root, shortened, temp_dir, DistributedRun};

fn assert_figures(dir: &Path) {
    for stem in ["actions", "ne_error", "observer_error", "paths"] {
        let png = std::fs::read(dir.join(format!("{stem}.png")))
            .unwrap_or_else(|_| panic!("{stem}.png missing in {}", dir.display()));
        assert!(
            png.starts_with(b"\x89PNG") && png.len() > 10_000,
            "{stem}.png is not a real figure ({} bytes)",
            png.len()
        );
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("<polyline") && svg.len() > 5_000, "{stem}.svg is empty");
        // The title says the scenario, the strategy and the gains.
        assert!(svg.contains("θ=20"), "{stem}.svg has no gains in its title");
        // Tick labels: no minus zero, no e-notation (powers of ten are written 10⁻⁴).
        for bad in [">-0<", ">-0.0<", ">-0.00<"] {
            assert!(!svg.contains(bad), "{stem}.svg has a tick label `{bad}`");
        }
        assert!(!(0..10).any(|d| svg.contains(&format!("{d}e-"))), "{stem}.svg has a tick label in e-notation");
    }
    // x* is in the actions' legend, the paths mark x*.
    assert!(
        std::fs::read_to_string(dir.join("actions.svg")).unwrap().contains("x* (Nash eq.)"),
        "actions.svg: no x* in the legend"
    );
    assert!(std::fs::read_to_string(dir.join("paths.svg")).unwrap().contains("x_i* (Nash eq.)"));
}

/// `NAME --scenario SCENARIO ARGS --out OUT` (a file, or a paper case by name), run to its end.
fn run_tool(name: &str, scenario: &Path, args: &[&str], out: &Path) -> Output {
    Command::new(binary(name)).arg("--scenario").arg(scenario).args(args).arg("--out").arg(out).output().unwrap()
}

#[test]
fn the_start_up_of_a_whole_run_has_its_own_panel() {
    let _machine = machine_shared();
    let dir = temp_dir("fig-startup");
    let out = dir.join("out");
    let st = run_tool("nash_coordinator", Path::new("example1_rise"), &["--in-process", "--quiet"], &out);
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    assert_figures(&out);
    // Example 1 settles in about 1.5 s of 20: the start-up panel ends well before T/2, and the
    // panel beside it has the rest on its own scale.
    let svg = std::fs::read_to_string(out.join("actions.svg")).unwrap();
    let at = svg.find("start-up, 0 to ").expect("actions.svg: no start-up panel");
    let end: f64 = svg[at + 15..].split(' ').next().unwrap().parse().unwrap();
    assert!(end > 0.0 && end <= 5.0, "actions: start-up panel to {end} s");
    assert!(svg.contains(&format!("the rest, {end} to 20 s")), "actions.svg: no panel for the rest");
    // The observer error: one line per player, on a log axis that shows the start-up and the
    // residual at once.
    let svg = std::fs::read_to_string(out.join("observer_error.svg")).unwrap();
    assert!(svg.contains("0 to 20 s") && !svg.contains("start-up, 0 to"), "observer_error.svg: one panel");
    assert!((1..=5).all(|i| svg.contains(&format!("\nplayer {i}\n"))), "observer_error.svg: a line per player");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_in_process_run_writes_figures() {
    let _machine = machine_shared();
    let dir = temp_dir("fig-inproc");
    let scenario = shortened("example2_pi_loss", 3.0).write(&dir);
    let out = dir.join("out");
    let st = run_tool("nash_coordinator", &scenario, &["--in-process"], &out);
    assert!(st.status.success());
    assert_figures(&out);
    // The loss window is shaded and named in the legend.
    assert!(std::fs::read_to_string(out.join("ne_error.svg")).unwrap().contains("communication lost"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_distributed_run_writes_figures() {
    let _machine = machine_shared();
    let dir = temp_dir("fig-dist");
    let scenario = shortened("example1_rise", 0.5).write(&dir);
    let out = dir.join("out");
    let mut run = DistributedRun::start(&scenario, 5, 31, &out, &[], &[], &|_| scenario.clone());
    assert_eq!(run.wait_coordinator(Duration::from_secs(120)), Some(0), "{}", run.coordinator_log());
    assert_figures(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_report_lists_the_eight_cases_with_numbers_from_the_runs() {
    let _machine = machine_shared();
    let dir = temp_dir("report");
    let out = dir.join("report");
    let st = Command::new(binary("nash_report"))
        .args([
            "--scenarios",
            root().join("launch_scripts/scenarios").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| example")).collect();
    assert_eq!(rows.len(), 16, "8 cases in the error table and 8 in the x* table");
    for case in [
        "example1_pi",
        "example1_pi_loss",
        "example1_rise",
        "example1_rise_loss",
        "example2_pi",
        "example2_pi_loss",
        "example2_rise",
        "example2_rise_loss",
    ] {
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join(case).join("summary.json")).unwrap()).unwrap();
        let want = format!("| {case} | {} |", s["strategy"].as_str().unwrap());
        let row = rows.iter().find(|r| r.starts_with(&want)).unwrap_or_else(|| panic!("no row for {case}"));
        let e = format!("{:.3e}", s["ne_error_final"].as_f64().unwrap());
        assert!(row.contains(&e), "{case}: row `{row}` lacks the run's final error {e}");
        assert!(out.join(case).join("ne_error.png").exists());
        assert!(md.contains(&format!("{case}/ne_error.png")));
    }
    // x* against the paper: Example 2 agrees to the paper's 4 digits.
    let x = rows.iter().find(|r| r.starts_with("| example2_pi | [")).unwrap();
    let diff: f64 = x.rsplit('|').nth(1).unwrap().trim().parse().unwrap();
    assert!(diff < 5e-5, "{x}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_two_point_sweep_writes_its_table_and_figure() {
    let _machine = machine_shared();
    let dir = temp_dir("sweep");
    let scenario = shortened("example1_pi", 10.0).write(&dir);
    let out = dir.join("sweep");
    let args = ["--param", "strategy.sigma=100,400", "--metric", "ne_error_max_last_period"];
    let st = run_tool("nash_sweep", &scenario, &args, &out);
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 3, "{csv}");
    assert!(lines[0].starts_with("strategy.sigma,ne_error_max_last_period,"));
    let band = |l: &str| l.split(',').nth(1).unwrap().parse::<f64>().unwrap();
    assert!(lines[1].starts_with("100,") && lines[2].starts_with("400,"));
    assert!(band(lines[2]) < 0.5 * band(lines[1]), "the PI band shrinks with σ: {csv}");
    assert!(std::fs::metadata(out.join("sweep.png")).unwrap().len() > 5_000);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_sweep_keeps_a_diverging_point_as_a_failed_row_and_goes_on() {
    let _machine = machine_shared();
    let dir = temp_dir("sweep-diverge");
    let text = nash_tests::with_field(
        &nash_tests::with_field(&nash_tests::scenario_text("example1_pi"), "method", "euler"),
        "sigma",
        "1000",
    );
    let text = nash_tests::with_field(&nash_tests::with_field(&text, "horizon", "2"), "output_every", "0.1");
    let scenario = dir.join("euler.yaml");
    std::fs::write(&scenario, text).unwrap();
    let out = dir.join("sweep");
    let st = run_tool(
        "nash_sweep",
        &scenario,
        &["--param", "integration.dt=0.0001,0.1", "--metric", "ne_error_final"],
        &out,
    );
    let stdout = String::from_utf8_lossy(&st.stdout);
    assert!(st.status.success(), "{}{}", stdout, String::from_utf8_lossy(&st.stderr));
    assert!(stdout.contains("FAILED: the run diverged") && stdout.contains("1 failed"), "{stdout}");
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 3, "{csv}");
    assert!(lines[0].ends_with(",failure"));
    assert!(
        lines[1].starts_with("0.0001,") && lines[1].ends_with(','),
        "the good point has metrics and no failure: {}",
        lines[1]
    );
    assert!(
        lines[2].starts_with("0.1,,") && lines[2].contains("diverged"),
        "the failed point has no metrics, only its failure: {}",
        lines[2]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sweep_refuses_bad_arguments_clearly() {
    let _machine = machine_shared();
    let s = root().join("launch_scripts/scenarios/example1_pi.yaml");
    let cases: [(&[&str], &str); 5] = [
        (&["--param", "strategy.sigmaa=1,2"], "unknown field `sigmaa`"),
        (&["--param", "controller.sigma=1,2"], "no field `controller`"),
        (&["--param", "strategy.sigma="], "the grid is empty"),
        (&["--param", "strategy.sigma=1,2", "--metric", "speed"], "--metric `speed` is not a numeric summary field"),
        (&["--param", "strategy.sigma=-1"], "strategy.sigma"),
    ];
    for (args, want) in cases {
        let out = Command::new(binary("nash_sweep"))
            .args(["--scenario", s.to_str().unwrap(), "--out", "/nonexistent-dir/never"])
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: `{err}` should say `{want}`");
        assert!(!err.contains("panicked"));
    }
}

#[test]
fn the_paper_cases_run_by_name_from_any_directory() {
    let _machine = machine_shared();
    let dir = temp_dir("by-name");
    let out = Command::new(binary("nash_coordinator"))
        .current_dir(&dir)
        .args(["--scenario", "example2_rise", "--in-process", "--quiet", "--no-plots", "--out", "o"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("o/summary.json")).unwrap()).unwrap();
    assert_eq!(s["scenario"], "example2_rise");
    let bad = Command::new(binary("nash_coordinator"))
        .current_dir(&dir)
        .args(["--scenario", "example9", "--in-process"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(1));
    let said = String::from_utf8_lossy(&bad.stderr);
    assert!(
        said.contains("--scenario example9: no such file, and no shipped scenario of that name")
            && said.contains("the shipped scenarios are: example1_pi, "),
        "{said}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nash_netem_refuses_bad_arguments_naming_them() {
    let _machine = machine_shared();
    for (args, names) in [
        (vec!["--jitter-ms", "1"], "--delay-ms is required"),
        (vec!["--delay-ms", "five"], "--delay-ms: `five`"),
        (vec!["--delay-ms", "-1"], "--delay-ms: `-1`"),
        (vec!["--delay-ms", "1", "--queue", "70000"], "--queue: `70000`"),
        (vec!["--delay-ms", "1", "--loss", "0.1"], "unknown argument `--loss`"),
    ] {
        let out = Command::new(binary("nash_netem")).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(names), "{args:?}: {err}");
    }
}

/// The main job, as `run.sh` starts it (shortened to T = 2.5 s): a clean run logs no ERROR and no
/// WARN line in any of its processes' logs, nor on the script's own output, so that a line that
/// is there means something is wrong.
#[test]
fn the_main_job_logs_no_error_and_no_warning() {
    let _machine = machine_shared();
    let dir = temp_dir("main-job-logs");
    let scenario = shortened("example1_rise", 2.5).write(&dir);
    let out = dir.join("out");
    let o = Command::new("bash")
        .arg(root().join("launch_scripts/run.sh"))
        .args([scenario.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .env("ROS_DOMAIN_ID", "61")
        .output()
        .unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "run.sh failed:\n{stdout}\n{stderr}");
    let noisy = |text: &str| -> Vec<String> {
        text.lines().filter(|l| l.contains(" ERROR ") || l.contains(" WARN ")).map(str::to_string).collect()
    };
    let mut logs = 0;
    for e in std::fs::read_dir(out.join("logs")).unwrap() {
        let path = e.unwrap().path();
        let lines = noisy(&std::fs::read_to_string(&path).unwrap());
        assert!(lines.is_empty(), "{}: a clean run logged\n{}", path.display(), lines.join("\n"));
        logs += 1;
    }
    assert_eq!(logs, 6, "the coordinator's and five players' logs");
    let lines = noisy(&format!("{stdout}\n{stderr}"));
    assert!(lines.is_empty(), "run.sh printed\n{}", lines.join("\n"));
    let _ = std::fs::remove_dir_all(&dir);
}
