//! DDS Security (SROS2) between our nodes: secured runs in network namespaces of their own, with
//! a keystore made by `launch_scripts/keystore.sh`. A secured run equals the in-process run byte
//! for byte; its datagrams carry neither the run id nor any action in clear; a participant
//! without a certificate learns nothing and changes nothing; a certificate without the
//! permission for a topic is refused; the spoof of a pinned player's Control (raw datagrams with
//! its GUID prefix, writer id and next sequence number: `tests/python/wire.py spoof`) works on an
//! unsecured run and changes nothing in a secured one. And RustDDS patch 4: secured samples of
//! every length arrive; patch 8: no secured process logs a crypto handle error.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use nash_msgs::{Join, Names, Traffic};
use nash_ros::security::{enclave_dir, Enclave, Security, Strategy};
use nash_tests::{in_process_reference, machine_shared, root, shortened, temp_dir};

/// One keystore for every test here: Example 1's five players and the coordinator.
fn keystore() -> &'static Path {
    static KS: OnceLock<PathBuf> = OnceLock::new();
    KS.get_or_init(|| {
        let ks = temp_dir("keystore").join("ks");
        let out = Command::new("bash")
            .arg(root().join("launch_scripts/keystore.sh"))
            .arg(&ks)
            .arg(root().join("launch_scripts/scenarios/example1_rise.yaml"))
            .output()
            .expect("bash");
        assert!(out.status.success(), "keystore.sh failed: {}", String::from_utf8_lossy(&out.stderr));
        ks
    })
}

fn enclave(name: &str) -> Security {
    Security::Enclave(Enclave { name: name.into(), dir: enclave_dir(keystore(), name), strategy: Strategy::Enforce })
}

/// RustDDS patch 4: an encrypted payload whose length is not a multiple of 4 was never decrypted
/// (the receiver took the footer from the padded end). Joins whose node name has 1 to 16
/// characters cover every payload length modulo 4; each must arrive.
#[test]
fn secured_samples_of_every_length_arrive() {
    let _m = machine_shared();
    let domain = 40;
    let net = nash_ros::dds::Network::Loopback;
    let names = Names::new("/nash").unwrap();
    let tx = nash_ros::dds::context(domain, &net, &mut enclave("/nash/player_1")).expect("secured participant");
    let rx = nash_ros::dds::context(domain, &net, &mut enclave("/nash/coordinator")).expect("secured participant");
    let mut tn = nash_ros::dds::new_node(&tx, "/nash", "player_1").unwrap();
    let mut rn = nash_ros::dds::new_node(&rx, "/nash", "coordinator").unwrap();
    let publisher =
        nash_ros::dds::publisher::<Join>(&mut tn, &names.join().unwrap(), Join::type_name(), Traffic::Join).unwrap();
    let sub =
        nash_ros::dds::subscription::<Join>(&mut rn, &names.join().unwrap(), Join::type_name(), Traffic::Join).unwrap();
    let join = |len: usize| Join {
        run_id: String::new(),
        player: 1,
        scenario_hash: String::new(),
        node_name: "n".repeat(len),
        ..Join::default()
    };
    let deadline = Instant::now() + Duration::from_secs(40);
    let mut missing: Vec<usize> = (1..=16).collect();
    while !missing.is_empty() && Instant::now() < deadline {
        for &len in &missing {
            let _ = publisher.publish(join(len));
        }
        std::thread::sleep(Duration::from_millis(100));
        while let Ok(Some((j, _))) = sub.take() {
            missing.retain(|&l| l != j.node_name.len());
        }
    }
    assert!(missing.is_empty(), "secured Joins with node names of these lengths never arrived: {missing:?}");
}

/// The environment of a secured process, for a namespace script: `ENCLAVE` is its enclave.
fn secured(enclave: &str) -> String {
    format!(
        "ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce ROS_SECURITY_KEYSTORE=\"{}\" ROS_SECURITY_ENCLAVE_OVERRIDE={enclave}",
        keystore().display()
    )
}

/// What else runs in a run's namespace beside the coordinator and the five players.
#[derive(Default)]
struct Extras {
    secure: bool,
    /// `tests/python/wire.py capture` into `<out>.wire`.
    capture: bool,
    /// `tests/python/wire.py spoof --player 2 --value 1000`, stats in `<out>.spoof.json`.
    spoof: bool,
    /// An unsecured `nash_agent --player 2` (no keystore) beside the real one: `<out>.impostor.log`.
    impostor: bool,
    /// Options of every node (`--mode realtime`).
    args: &'static str,
    /// Options of the coordinator only (`--real-time-factor`).
    coordinator_args: &'static str,
    /// Script lines run once the run is under way (the players' pids are `$P1`..`$P5`).
    during: String,
}

/// Runs Example 1 (RISE) in a namespace of its own; returns the script's output.
fn run(scenario: &Path, out: &Path, x: &Extras) -> std::process::Output {
    let sh = nash_harness::namespace::Shell::new(scenario, out, 0).unwrap();
    let env = |e: &str| if x.secure { secured(e) } else { String::new() };
    let wire = root().join("tests/python/wire.py");
    let o = out.display();
    let mut script = String::new();
    if x.capture {
        script += &format!(
            "python3 \"{}\" capture \"{o}.wire\" --seconds 60 2> \"{o}.capture.log\" & W=$!\nsleep 0.3\n",
            wire.display()
        );
    }
    if x.spoof {
        script += &format!(
            "python3 \"{}\" spoof --player 2 --value 1000 --seconds 60 --stats \"{o}.spoof.json\" 2> \"{o}.spoof.log\" & S=$!\nsleep 0.3\n",
            wire.display()
        );
    }
    let coordinator =
        sh.coordinator(&format!("--timeout 30 --run-id secret-run-4711 {} {}", x.args, x.coordinator_args));
    script += &format!("{} {coordinator} &\nC=$!\n", env("/nash/coordinator"));
    let agent = sh.agent("$p", x.args, "agent$p");
    script += &format!("for p in 1 2 3 4 5; do {} {agent} & eval P$p=$!; done\n", env("/nash/player_$p"));
    if x.impostor {
        script += &format!("{} &\n", sh.agent("2", "--startup-timeout 5", "impostor"));
    }
    if !x.during.is_empty() {
        script += &format!(
            "for i in $(seq 600); do grep -q 'running' \"{o}.coordinator.log\" && break; sleep 0.05; done\n{}\n",
            x.during
        );
    }
    script += "wait $C && RC=0 || RC=$?\n";
    if x.spoof {
        script += "kill $S; wait $S || true\n";
    }
    if x.capture {
        script += "kill $W; wait $W || true\n";
    }
    script += "exit $RC\n";
    nash_harness::namespace::command(&script).output().expect("unshare (util-linux) is needed")
}

/// Example 1 (RISE) shortened to T = 0.5 s in a fresh directory `tag`, and the trajectory of its
/// in-process run, which every secured lockstep run here must equal.
fn example1(tag: &str) -> (PathBuf, PathBuf, Vec<u8>) {
    let dir = temp_dir(tag);
    let sc = shortened("example1_rise", 0.5).write(&dir);
    let local = dir.join("in_process");
    in_process_reference(&sc, &local);
    let reference = std::fs::read(local.join("trajectory.csv")).unwrap();
    (dir, sc, reference)
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

fn log(out: &Path, tag: &str) -> String {
    std::fs::read_to_string(out.with_extension(format!("{tag}.log"))).unwrap_or_default()
}

/// Every captured datagram, from `wire.py capture`'s records (u32 LE length, payload).
fn datagrams(path: &Path) -> Vec<Vec<u8>> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut v = Vec::new();
    let mut rest = &bytes[..];
    while rest.len() >= 4 {
        let n = u32::from_le_bytes(rest[..4].try_into().unwrap()) as usize;
        v.push(rest[4..4 + n].to_vec());
        rest = &rest[4 + n..];
    }
    v
}

/// How many datagrams contain `needle`.
fn containing(datagrams: &[Vec<u8>], needle: &[u8]) -> usize {
    datagrams.iter().filter(|d| d.windows(needle.len()).any(|w| w == needle)).count()
}

/// The CDR bytes (f64 little-endian) of the actions (the `x` columns) in the trajectory's middle row.
fn action_bytes(trajectory: &Path) -> Vec<Vec<u8>> {
    let text = std::fs::read_to_string(trajectory).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<&str> = lines.collect();
    let row: Vec<&str> = rows[rows.len() / 2].split(',').collect();
    header
        .iter()
        .zip(row)
        .filter(|(h, _)| h.starts_with('x'))
        .map(|(_, v)| v.trim().parse::<f64>().unwrap().to_le_bytes().to_vec())
        .collect()
}

#[test]
fn a_secured_run_is_bit_equal_opaque_and_deaf_to_the_uncertified() {
    let _m = machine_shared();
    let (dir, sc, reference) = example1("security-run");
    for secure in [false, true] {
        let out = dir.join(if secure { "secured" } else { "unsecured" });
        let st = run(&sc, &out, &Extras { secure, capture: true, impostor: secure, ..Extras::default() });
        assert!(
            st.status.success(),
            "secure {secure}: the run failed: {}\n{}",
            String::from_utf8_lossy(&st.stderr),
            log(&out, "coordinator")
        );
        assert!(
            std::fs::read(out.join("trajectory.csv")).unwrap() == reference,
            "secure {secure}: the trajectory differs from the in-process one"
        );
        let wire = datagrams(&out.with_extension("wire"));
        let run_id = containing(&wire, b"secret-run-4711");
        let actions: usize = action_bytes(&out.join("trajectory.csv")).iter().map(|a| containing(&wire, a)).sum();
        println!(
            "secure {secure}: {} datagrams captured; the run id in {run_id}, an action of the middle row in {actions}",
            wire.len()
        );
        assert!(wire.len() > 1000, "secure {secure}: only {} datagrams captured", wire.len());
        let s = summary(&out);
        if secure {
            assert_eq!((run_id, actions), (0, 0), "a secured run's datagrams carry the run id or an action in clear");
            assert_eq!(s["security"]["enclave"], "/nash/coordinator", "{}", s["security"]);
            assert_eq!(s["security"]["strategy"], "Enforce", "{}", s["security"]);
            assert_eq!(
                s["messages"]["refused"], 0,
                "the uncertified impostor reached the coordinator: {}",
                s["messages"]
            );
            let imp = log(&out, "impostor");
            assert!(
                imp.contains("no coordinator admitted"),
                "the impostor without a certificate should have found no coordinator: {imp}"
            );
        } else {
            assert!(
                run_id > 100 && actions > 0,
                "the capture of an unsecured run should show the run id and the actions"
            );
            assert!(s["security"].is_null(), "an unsecured run's summary says {}", s["security"]);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// RustDDS patch 8: no secured process logs an encoding failure. The event loop matched a remote
/// endpoint before discovery had registered its crypto handle, so every message to it (data,
/// heartbeats, acknowledgements, and any other reader of the same message) failed to encode:
/// about 20 such errors in the coordinator's log per run; and endpoint tokens that arrived before
/// the registration were refused with the same error. The run stays bit-equal.
#[test]
fn a_secured_run_logs_no_crypto_handle_errors() {
    let _m = machine_shared();
    let (dir, sc, reference) = example1("security-handles");
    let out = dir.join("secured");
    let st = run(&sc, &out, &Extras { secure: true, ..Extras::default() });
    let coordinator = log(&out, "coordinator");
    assert!(st.status.success(), "{}\n{coordinator}", String::from_utf8_lossy(&st.stderr));
    let same = std::fs::read(out.join("trajectory.csv")).unwrap() == reference;
    assert!(same, "the secured run differs from the in-process run");
    for tag in ["coordinator", "agent1", "agent2", "agent3", "agent4", "agent5"] {
        let text = log(&out, tag);
        assert!(!text.is_empty(), "no log {tag}");
        let bad: Vec<&str> = text
            .lines()
            .filter(|l| l.contains("Could not find a remote EndpointCryptoHandle") || l.contains("Encoding failed"))
            .collect();
        assert!(bad.is_empty(), "{tag}: {} crypto handle errors, the first: {}", bad.len(), bad[0]);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The spoof of issue 17: raw datagrams "from" player 2 (its GUID prefix, its Control writer, the
/// next sequence number, u = 1000), sent the moment the coordinator sends player 2 its
/// measurement, racing the real player. Unsecured, it changes the run (the README says so);
/// secured, nothing of it decodes and the run equals the in-process one.
#[test]
fn the_spoof_of_a_pinned_player_works_unsecured_and_changes_nothing_secured() {
    let _m = machine_shared();
    let (dir, sc, reference) = example1("security-spoof");
    for secure in [false, true] {
        let out = dir.join(if secure { "secured" } else { "unsecured" });
        let st = run(&sc, &out, &Extras { secure, spoof: true, ..Extras::default() });
        let stats: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.with_extension("spoof.json")).unwrap()).unwrap();
        println!("secure {secure}: spoofer {stats}; run exit {:?}", st.status.code());
        let same = std::fs::read(out.join("trajectory.csv")).is_ok_and(|t| t == reference);
        if secure {
            assert!(st.status.success(), "the secured run failed: {}", log(&out, "coordinator"));
            assert!(same, "the spoof changed a secured run: {stats}");
            assert_eq!(stats["forged"], 0, "the spoofer learned enough of a secured run to forge: {stats}");
        } else {
            assert!(stats["forged"].as_u64().unwrap() > 100, "the spoofer forged nothing in an unsecured run: {stats}");
            assert!(!same, "the spoof did not change an unsecured run (it did in every run measured): {stats}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `nash_agent --player 2` alone in a namespace with `env`; returns its exit code and stderr.
fn lone_agent(env: &str, args: &str) -> (Option<i32>, String) {
    let agent = nash_tests::binary("nash_agent");
    let sc = nash_tests::scenario_path("example1_rise");
    let script =
        format!("{env} \"{}\" --scenario \"{}\" --player 2 --startup-timeout 2 {args}", agent.display(), sc.display());
    let out = nash_harness::namespace::command(&script).output().expect("unshare");
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// rcl's meanings: Enforce with a missing enclave is an error before the participant exists;
/// Permissive runs unsecured and says so; a valid certificate without the permission for a
/// topic (player 3's enclave as player 2) is refused by access control at the topic.
#[test]
fn enforce_permissive_and_access_control() {
    let _m = machine_shared();
    let ks = keystore().display().to_string();
    let enforce = format!("ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce ROS_SECURITY_KEYSTORE=\"{ks}\"");
    let (code, err) = lone_agent(&enforce, "--ros-args -e /nash/player_9");
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("enclave `/nash/player_9`: no directory") && !err.contains("joining"), "{err}");
    let (code, err) = lone_agent(&enforce, "");
    assert_eq!(code, Some(1), "the root enclave / has no certificate: {err}");
    assert!(err.contains("enclave `/`"), "{err}");
    let permissive = format!("ROS_SECURITY_ENABLE=true ROS_SECURITY_KEYSTORE=\"{ks}\"");
    let (code, err) = lone_agent(&permissive, "--ros-args -e /nash/player_9");
    assert_eq!(code, Some(1), "alone, it finds no coordinator: {err}");
    assert!(err.contains("UNSECURED") && err.contains("no coordinator admitted"), "{err}");
    // An invalid enclave: its certificate is not one.
    let bad = temp_dir("security-invalid").join("ks");
    let dir = enclave_dir(&bad, "/nash/player_2");
    std::fs::create_dir_all(&dir).unwrap();
    for f in nash_ros::security::ENCLAVE_FILES {
        std::fs::copy(enclave_dir(keystore(), "/nash/player_2").join(f), dir.join(f)).unwrap();
    }
    std::fs::write(
        dir.join("cert.pem"),
        "-----BEGIN CERTIFICATE-----\nbm90IGEgY2VydGlmaWNhdGU=\n-----END CERTIFICATE-----\n",
    )
    .unwrap();
    let invalid = format!("ROS_SECURITY_ENABLE=true ROS_SECURITY_KEYSTORE=\"{}\"", bad.display());
    let (code, err) = lone_agent(&format!("{invalid} ROS_SECURITY_STRATEGY=Enforce"), "--ros-args -e /nash/player_2");
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("the secured DDS participant could not be created") && !err.contains("joining"), "{err}");
    let (_, err) = lone_agent(&invalid, "--ros-args -e /nash/player_2");
    assert!(err.contains("UNSECURED") && err.contains("could not be created"), "Permissive: {err}");
    let (code, err) =
        lone_agent(&format!("{enforce} ROS_SECURITY_ENCLAVE_OVERRIDE=/nash/player_3"), "--ros-args -e /nash/player_2");
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("not allowed by security") && err.contains("rt/nash/player_2/"), "{err}");
    assert!(!err.contains("joining"), "refused before it started: {err}");
}

/// A secured player paused for 2 s (SIGSTOP, SIGCONT) mid-run: the run goes on, bit-equal.
/// The run is paced (`--real-time-factor 0.1`: T = 0.5 s lasts at least 5 s), so the pause falls
/// inside it however fast the machine; the script records that the player was stopped (its
/// state in /proc) and that the coordinator was still running when it was continued.
#[test]
fn a_paused_secured_player_keeps_the_run_bit_equal() {
    let _m = machine_shared();
    let (dir, sc, reference) = example1("security-pause");
    let out = dir.join("paused");
    let marker = out.with_extension("paused");
    let during = format!(
        "sleep 0.3; kill -STOP $P2; sleep 2; s=$(cut -d' ' -f3 /proc/$P2/stat); kill -CONT $P2; kill -0 $C && echo \"$s\" > \"{}\"",
        marker.display()
    );
    let x = Extras { secure: true, during, coordinator_args: "--real-time-factor 0.1", ..Extras::default() };
    let st = run(&sc, &out, &x);
    assert!(st.status.success(), "{}\n{}", String::from_utf8_lossy(&st.stderr), log(&out, "coordinator"));
    assert!(log(&out, "coordinator").contains("all 5 players present"), "{}", log(&out, "coordinator"));
    let same = std::fs::read(out.join("trajectory.csv")).unwrap() == reference;
    assert!(same, "the paused secured run differs from the in-process run");
    let paused = std::fs::read_to_string(&marker).unwrap_or_default();
    assert_eq!(
        paused.trim(),
        "T",
        "player 2 was not stopped inside the run (its state, if the run was still on: `{paused}`)"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A secured real-time run converges as an unsecured one does (within 0.05 over the last 10 %),
/// and a player killed mid-run and started again (a new participant, which authenticates again)
/// is admitted again.
#[test]
fn a_secured_real_time_run_converges_and_readmits_a_restarted_player() {
    let _m = nash_tests::machine_alone();
    let dir = temp_dir("security-realtime");
    // 15 s: the restarted player can take seconds to be heard cleanly. In one CI run it was back
    // at 3.8 s but logged 350 AES-GCM failures first (peers still encrypting for its old
    // participant), and the run was below 0.05 from 9.06 s on: inside a 10 s run's last 10 %.
    let sc = shortened("example1_rise", 15.0).write(&dir);
    let out = dir.join("run");
    let sh = nash_harness::namespace::Shell::new(&sc, &out, 0).unwrap();
    let again = format!("{} {} &", secured("/nash/player_3"), sh.agent("3", "--mode realtime", "agent3.restarted"));
    let during = format!("sleep 1.5; kill -KILL $P3; sleep 1; {again}");
    let st = run(&sc, &out, &Extras { secure: true, args: "--mode realtime", during, ..Extras::default() });
    let coordinator = log(&out, "coordinator");
    assert!(st.status.success(), "{}\n{coordinator}", String::from_utf8_lossy(&st.stderr));
    assert!(coordinator.contains("player 3 rejoined"), "{coordinator}");
    let s = summary(&out);
    let band = s["ne_error_max_last_10pct"].as_f64().unwrap();
    println!(
        "secured real time: max ||x - x*|| over the last 10 % {band:.3e}; ages {}",
        s["realtime"]["age_measurement"]
    );
    assert!(band < 0.05, "secured real time: ||x - x*|| reaches {band:.3e} over the last 10 %");
    assert_eq!(s["realtime"]["players"][2]["processes"], 2, "{}", s["realtime"]["players"]);
    let _ = std::fs::remove_dir_all(&dir);
}
