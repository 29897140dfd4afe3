//! The ROS 2 command line of the real binaries, as a launch system would pass it: bad ROS
//! arguments are exit code 2 naming the argument; a `--params-file` override changes what a
//! node does; and a distributed run given two `--ros-args` blocks (a namespace, a topic remap,
//! a params file with `/**` that overrides every player's β) reproduces, bit for bit, the
//! in-process run of the scenario with that β. The real-time parameters (`realtime.*`): a bad
//! value, or `--rate` contradicting `-p realtime.rate`, is exit code 2 naming it; in lockstep
//! they do not exist, and an override of one is ignored with a warning that says so. (That
//! overrides change what a real-time run does: `tests/it/realtime.rs`.)

use std::process::Command;
use std::time::{Duration, Instant};

use nash_tests::{
    binary, in_process_reference, machine_shared, root, shortened, temp_dir, wait_child, with_field, DistributedRun,
};

fn run(bin: &str, args: &[&str]) -> (Option<i32>, String) {
    let out =
        Command::new(binary(bin)).args(args).env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST").output().expect("run");
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn bad_ros_arguments_are_exit_2_naming_them() {
    let _machine = machine_shared();
    let dir = temp_dir("ros-args-bad");
    let bad_yaml = dir.join("bad.yaml");
    std::fs::write(&bad_yaml, "/**:\n  ros__parameters:\n    timeout: [1, x]\n").unwrap();
    let wrong_type = dir.join("wrong_type.yaml");
    std::fs::write(&wrong_type, "/**:\n  ros__parameters:\n    timeout: 2\n").unwrap();
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--ros-args".into(), "--bogus".into()], "`--bogus`"),
        (vec!["--ros-args".into(), "-r".into(), "__ns:=relative".into()], "fully qualified namespace"),
        (vec!["--ros-args".into(), "-p".into(), "timeout".into()], "[node:]name:=value"),
        (vec!["--ros-args".into(), "--log-level".into(), "loud".into()], "`loud` is not a level"),
        (vec!["--ros-args".into(), "--params-file".into(), "/nonexistent/p.yaml".into()], "/nonexistent/p.yaml"),
        (vec!["--ros-args".into(), "--params-file".into(), bad_yaml.display().to_string()], "line 3"),
        (vec!["--ros-args".into(), "--params-file".into(), wrong_type.display().to_string()], "write 2.0"),
        (vec!["--ros-args".into(), "-p".into(), "players:=3".into()], "cannot be overridden"),
    ];
    for (extra, needle) in &cases {
        for bin in ["nash_coordinator", "nash_agent"] {
            let mut args: Vec<&str> = vec!["--scenario", "example1_rise"];
            if bin == "nash_coordinator" {
                args.extend(["--out", out]);
            } else {
                args.extend(["--player", "1"]);
            }
            args.extend(extra.iter().map(String::as_str));
            if bin == "nash_agent" && extra.iter().any(|a| a == "players:=3") {
                // A player's own fixed parameter.
                *args.last_mut().unwrap() = "player:=3";
            }
            let (code, err) = run(bin, &args);
            assert_eq!(code, Some(2), "{bin} {args:?}: exit {code:?}, stderr:\n{err}");
            assert!(err.contains(needle), "{bin} {args:?}: stderr does not name `{needle}`:\n{err}");
            assert!(err.lines().count() <= 3, "{bin} {args:?}: a short message, not a trace:\n{err}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_realtime_parameters_are_exit_2_naming_them() {
    let _machine = machine_shared();
    let dir = temp_dir("ros-args-realtime-bad");
    let file = dir.join("rate.yaml");
    std::fs::write(&file, "/nash/player_1:\n  ros__parameters:\n    realtime:\n      rate: 200000.0\n").unwrap();
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    let agent: Vec<(Vec<&str>, &str)> = vec![
        (vec!["-p", "realtime.rate:=0.0"], "`realtime.rate` must be between 1 and 100000, got 0"),
        (vec!["-p", "realtime.rate:=-inf"], "`realtime.rate` must be between"),
        (vec!["-p", "realtime.rate:=.nan"], "`realtime.rate` must be between"),
        (vec!["--params-file", file.to_str().unwrap()], "`realtime.rate` must be between 1 and 100000, got 200000"),
        (vec!["-p", "realtime.rate:=100"], "`realtime.rate` (from `/**`) is a double; write 100.0"),
        (vec!["-p", "realtime.rate:=fast"], "`realtime.rate` is of type double, not string"),
        (vec!["-p", "realtime.staleness:=0.0"], "`realtime.staleness` must be between"),
        (vec!["-p", "realtime.staleness:=-1.0"], "`realtime.staleness` must be between"),
    ];
    let mut cases: Vec<(&str, Vec<&str>, &str)> = agent
        .into_iter()
        .map(|(p, needle)| {
            let mut a = vec!["--player", "1", "--mode", "realtime", "--ros-args"];
            a.extend(p);
            ("nash_agent", a, needle)
        })
        .collect();
    cases.extend([
        (
            "nash_agent",
            vec!["--player", "1", "--mode", "realtime", "--rate", "100", "--ros-args", "-p", "realtime.rate:=200.0"],
            "--rate 100 and the override realtime.rate:=200.0 (from `/**`) disagree",
        ),
        (
            "nash_agent",
            vec!["--player", "1", "--rate", "100"],
            "--rate 100: a timer rate of 1 to 100000 Hz, with --mode realtime",
        ),
        (
            "nash_agent",
            vec!["--player", "1", "--mode", "realtime", "--rate", "0"],
            "--rate 0: a timer rate of 1 to 100000 Hz",
        ),
        (
            "nash_coordinator",
            vec!["--out", out, "--mode", "realtime", "--ros-args", "-p", "realtime.measurement_rate:=0.5"],
            "`realtime.measurement_rate` must be between 1 and 100000, got 0.5",
        ),
        (
            "nash_coordinator",
            vec!["--out", out, "--mode", "realtime", "--ros-args", "-p", "realtime.hold:=0.0"],
            "`realtime.hold` must be between",
        ),
        (
            "nash_coordinator",
            vec!["--out", out, "--mode", "realtime", "--ros-args", "-p", "realtime.hold:=1"],
            "`realtime.hold` (from `/**`) is a double; write 1.0",
        ),
    ]);
    for (bin, extra, needle) in &cases {
        let mut args = vec!["--scenario", "example1_rise", "--domain-id", "95"];
        args.extend(extra);
        let (code, err) = run(bin, &args);
        assert_eq!(code, Some(2), "{bin} {args:?}: exit {code:?}, stderr:\n{err}");
        assert!(err.contains(needle), "{bin} {args:?}: stderr does not say `{needle}`:\n{err}");
        assert!(err.lines().count() <= 3, "{bin} {args:?}: a short message, not a trace:\n{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn realtime_parameters_do_not_exist_in_lockstep_and_an_override_says_so() {
    let _machine = machine_shared();
    // Nobody to join: each process ends at its 0.5 s startup timeout (exit 1), having started
    // with the override ignored and a warning naming it.
    let dir = temp_dir("ros-args-realtime-lockstep");
    let out = dir.join("out");
    let runs: [(&str, Vec<&str>, &str); 2] = [
        ("nash_agent", vec!["--player", "1"], "realtime.rate:=100.0"),
        ("nash_coordinator", vec!["--out", out.to_str().unwrap(), "--no-plots"], "realtime.hold:=1.0"),
    ];
    for (bin, extra, param) in runs {
        let mut args = vec!["--scenario", "example1_rise", "--domain-id", "95"];
        args.extend(extra);
        args.extend(["--ros-args", "-p", param, "-p", "startup_timeout:=0.5"]);
        let (code, err) = run(bin, &args);
        assert_eq!(code, Some(1), "{bin} {args:?}: stderr:\n{err}");
        let name = param.split(":=").next().unwrap();
        assert!(
            err.contains(&format!("parameter `{name}` does not exist in lockstep"))
                && err.contains("--mode realtime only (override from `/**` ignored)"),
            "{bin} {args:?}: no warning about {name}:\n{err}"
        );
        assert!(err.contains("within 500ms"), "{bin}: the run went on to its startup timeout:\n{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_params_file_override_changes_what_the_coordinator_does() {
    let _machine = machine_shared();
    // No players: the coordinator waits for its startup_timeout, 60 s by default; the file says 1 s.
    let dir = temp_dir("ros-args-startup");
    let params = dir.join("coordinator.yaml");
    std::fs::write(&params, "/nash/coordinator:\n  ros__parameters:\n    startup_timeout: 1.0\n").unwrap();
    let start = Instant::now();
    let mut c = Command::new(binary("nash_coordinator"))
        .args([
            "--scenario",
            "example1_rise",
            "--out",
            dir.join("out").to_str().unwrap(),
            "--domain-id",
            "211",
            "--quiet",
            "--no-plots",
        ])
        .args(["--ros-args", "--params-file", params.to_str().unwrap()])
        .stderr(std::fs::File::create(dir.join("c.log")).unwrap())
        .spawn()
        .unwrap();
    let code = wait_child(&mut c, Duration::from_secs(30));
    let log = std::fs::read_to_string(dir.join("c.log")).unwrap();
    assert_eq!(code, Some(1), "{log}");
    assert!(start.elapsed() < Duration::from_secs(20), "the override did not apply: {:?}\n{log}", start.elapsed());
    assert!(log.contains("did not join within 1s"), "{log}");
    // It says how to start each missing player: this run's agent, file and domain.
    let agent = binary("nash_agent");
    let file = root().join("launch_scripts/scenarios/example1_rise.yaml").canonicalize().unwrap();
    for p in 1..=5 {
        let how = format!("{} --scenario {} --domain-id 211 --player {p}", agent.display(), file.display());
        assert!(log.contains(&how), "no `{how}` in\n{log}");
    }
    // And the summary says first that the run failed, with no figure of merit that looks settled.
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap()).unwrap();
    assert!(s["time_to_0_05"].is_null() && s["ne_error_max_last_10pct"].is_null(), "{s}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ros_args_blocks_remaps_and_a_gain_override_reproduce_the_overridden_scenario() {
    let _machine = machine_shared();
    let dir = temp_dir("ros-args-run");
    let scenario = shortened("example1_rise", 1.0).write(&dir);
    // The reference: the same scenario with β = 20 in the file.
    let reference = dir.join("beta20.yaml");
    std::fs::write(&reference, with_field(&std::fs::read_to_string(&scenario).unwrap(), "beta", "20")).unwrap();
    let params = dir.join("params.yaml");
    std::fs::write(&params, "/**:\n  ros__parameters:\n    use_sim_time: true\n    gains:\n      beta: 20.0\n")
        .unwrap();
    let p = params.to_str().unwrap();
    let ros: Vec<&str> = vec![
        "--ros-args",
        "-r",
        "__ns:=/ra",
        "-r",
        "status:=run_status",
        "--",
        "--ros-args",
        "--params-file",
        p,
        "--log-level",
        "warn",
    ];
    let (dist, local) = (dir.join("distributed"), dir.join("in_process"));
    let mut coordinator_args = vec!["--timeout", "10"];
    coordinator_args.extend(&ros);
    let mut run = DistributedRun::start(&scenario, 5, 212, &dist, &coordinator_args, &ros, &|_| scenario.clone());
    let code = run.wait_coordinator(Duration::from_secs(240));
    assert_eq!(code, Some(0), "coordinator failed:\n{}", run.coordinator_log());
    for (k, a) in run.agents.iter_mut().enumerate() {
        assert_eq!(
            wait_child(a, Duration::from_secs(10)),
            Some(0),
            "player {} did not end cleanly:\n{}",
            k + 1,
            run.agent_log(k + 1)
        );
    }
    assert!(!run.coordinator_log().contains(" INFO "), "--log-level warn: no info lines:\n{}", run.coordinator_log());
    in_process_reference(&reference, &local);
    let dt = std::fs::read(dist.join("trajectory.csv")).unwrap();
    assert!(
        dt == std::fs::read(local.join("trajectory.csv")).unwrap(),
        "the run with β overridden to 20 differs from the scenario with β = 20"
    );
    in_process_reference(&scenario, &dir.join("beta30"));
    assert!(dt != std::fs::read(dir.join("beta30").join("trajectory.csv")).unwrap(), "the override changed nothing");
    // What the run reports is what ran: β = 20, as each player said when it joined, overridden.
    let read = |d: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
    };
    let (s, s20) = (read(&dist), read(&local));
    assert_eq!(s["gains"], s20["gains"], "the summary's gains are not those that ran");
    assert!(s["gains"].as_str().unwrap().contains("β=20"), "{}", s["gains"]);
    let players = s["player_gains"].as_array().unwrap();
    assert_eq!(players.len(), 5);
    for g in players {
        assert_eq!(g["gains"]["beta"].as_f64(), Some(20.0), "{g}");
        assert_eq!(g["overridden"], true, "{g}");
    }
    assert!(s20["player_gains"].as_array().unwrap().iter().all(|g| g["overridden"] == false));
    let _ = std::fs::remove_dir_all(&dir);
}
