//! `guidec run --target asv` against `guidec vehicle` over loopback UDP,
//! both as the user runs them: a signed run of a paper mission, the fixes
//! the vehicle served against the run's log, and a vehicle that dies
//! mid-run (the run aborts cleanly with exit 3), a receiver that loses
//! its lock for a while (the run goes on, and says why no fix came), a fix
//! reported 40 m off (gated), and a pilot switching the boat to MANUAL
//! (the run aborts and guidec lets go). Link
//! faults between the two are tested at the target level in
//! `tests/mavlink.rs`.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("guidec-asv-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A vehicle on loopback, killed when dropped.
struct Vehicle(Child);

impl Drop for Vehicle {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn vehicle(port: u16, key: &Path, log: &Path) -> Vehicle {
    vehicle_with(port, key, log, &[])
}

fn vehicle_with(port: u16, key: &Path, log: &Path, extra: &[&str]) -> Vehicle {
    let child = Command::new(env!("CARGO_BIN_EXE_guidec"))
        .args([
            "vehicle",
            "--listen",
            &format!("udpin:127.0.0.1:{port}"),
            "--map",
            "lake",
        ])
        .args(["--speedup", "20", "--duration", "1200", "--signing-key"])
        .arg(key)
        .arg("--log")
        .arg(log)
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    Vehicle(child)
}

fn lines(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("bad line {l:?}: {e}")))
        .collect()
}

/// `guidec run` of the fig3 mission on the boat at `port`, signed with
/// `key`, outputs in `out`. The link and the fix accounting are under test
/// here, so a deterministic controller drives (the learned policies are
/// scored by `guidec eval`).
fn run_fig3(port: u16, key: &Path, out: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_guidec"))
        .args([
            "run",
            "missions/paper/fig3-fountains.yaml",
            "--target",
            "asv",
            "-q",
            "--policy",
            "tracker",
        ])
        .args(["--link", &format!("udpout:127.0.0.1:{port}"), "--signing-key"])
        .arg(key)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// The exact fixes a run's log records: the steps with one, and the start
/// fix.
fn fixes_in(log: &[serde_json::Value]) -> usize {
    log.iter().filter(|l| l["fix"] == true).count()
        + log
            .iter()
            .flat_map(|l| l["events"].as_array().cloned().unwrap_or_default())
            .filter(|e| e["kind"] == "start_fix")
            .count()
}

#[test]
fn a_signed_paper_mission_runs_on_the_vehicle_and_every_fix_served_is_in_the_log() {
    let dir = tmp("signed");
    let key = dir.join("key");
    std::fs::write(&key, "correct horse battery staple\n").unwrap();
    let port = free_port();
    let vlog = dir.join("vehicle.jsonl");
    let v = vehicle(port, &key, &vlog);
    let out = dir.join("run");
    let run = run_fig3(port, &key, &out);
    drop(v);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(0), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["target"], "asv");
    assert_eq!(summary["success"], true, "{summary}");
    let log = lines(&out.join("log.jsonl"));
    assert!(log.iter().all(|l| l.get("truth").is_none()), "a boat has no truth");
    let in_log = fixes_in(&log);
    let served = lines(&vlog).iter().filter(|l| l.get("fix").is_some()).count();
    assert!(served > 1, "the mission needs fixes");
    assert_eq!(served, in_log, "every fix the vehicle served is in the run log");
    assert_eq!(summary["fixes"].as_u64().unwrap() as usize, served);
    for f in ["trajectory.png", "trajectory.svg", "report.html"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // passed: the outputs go (a failing test leaves them to look at)
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_gps_outage_costs_fixes_not_the_run_and_the_log_says_why() {
    let dir = tmp("outage");
    let key = dir.join("key");
    std::fs::write(&key, "a third passphrase\n").unwrap();
    let port = free_port();
    let vlog = dir.join("vehicle.jsonl");
    let v = vehicle_with(port, &key, &vlog, &["--gps-outage", "10..40"]);
    let out = dir.join("run");
    let run = run_fig3(port, &key, &out);
    drop(v);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        matches!(run.status.code(), Some(0 | 1)),
        "the run ends, met or not: {stderr}"
    );
    let log = lines(&out.join("log.jsonl"));
    let lost: Vec<String> = log
        .iter()
        .flat_map(|l| l["events"].as_array().cloned().unwrap_or_default())
        .filter(|e| e["kind"] == "fix_lost")
        .map(|e| e["message"].as_str().unwrap().to_owned())
        .collect();
    assert!(lost.len() >= 5, "{lost:?}");
    for m in &lost {
        assert!(
            m.ends_with("refused, the last because the receiver has no position (GPS_FIX_TYPE_NO_FIX)"),
            "{m}"
        );
    }
    let vehicle_log = lines(&vlog);
    let no_fix = vehicle_log.iter().filter(|l| l.get("no_fix").is_some()).count();
    assert!(
        no_fix >= 4 * lost.len(),
        "{no_fix} NO_FIX answers for {} steps",
        lost.len()
    );
    // The fixes the vehicle did serve are still exactly those in the log.
    let served = vehicle_log.iter().filter(|l| l.get("fix").is_some()).count();
    let in_log = fixes_in(&log);
    assert_eq!(served, in_log);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `guidec run` of the multi-goal paper mission on the vehicle at `port`,
/// in the background.
fn spawn_multi_goal(port: u16, key: &Path, out: &Path, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_guidec"))
        .args(["run", "missions/paper/multi-goal.yaml", "--target", "asv", "-q"])
        .args(["--link", &format!("udpout:127.0.0.1:{port}"), "--signing-key"])
        .arg(key)
        .arg("--out")
        .arg(out)
        .args(extra)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits (up to 10 s) until the run's log has `n` decisions.
fn wait_for_decisions(log: &Path, n: usize) {
    for _ in 0..100 {
        std::thread::sleep(Duration::from_millis(100));
        if std::fs::read_to_string(log).map(|t| t.lines().count()).unwrap_or(0) >= n {
            break;
        }
    }
}

#[test]
fn a_vehicle_that_dies_mid_run_aborts_the_run_cleanly() {
    let dir = tmp("dies");
    let key = dir.join("key");
    std::fs::write(&key, "another passphrase\n").unwrap();
    let port = free_port();
    let mut v = vehicle(port, &key, &dir.join("vehicle.jsonl"));
    let out = dir.join("run");
    let mut run = spawn_multi_goal(port, &key, &out, &["--abort-after", "2"]);
    // let it get going, then kill the boat
    let log = out.join("log.jsonl");
    wait_for_decisions(&log, 5);
    let _ = v.0.kill();
    let _ = v.0.wait();
    let status = run.wait().unwrap();
    assert_eq!(status.code(), Some(3), "a lost link past the abort timeout is exit 3");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary["ended"].as_str().unwrap().starts_with("aborted"), "{summary}");
    let log = lines(&log);
    assert!(log.len() >= 5);
    let last = log.last().unwrap();
    assert!(
        last["events"].as_array().unwrap().iter().any(|e| e["kind"] == "abort"),
        "{last}"
    );
    // passed: the outputs go (a failing test leaves them to look at)
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn asv_runs_refuse_bad_links_and_missing_keys() {
    let run = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_guidec"))
            .args(["run", "missions/paper/waypoint.yaml", "--target", "asv", "-q", "--out"])
            .arg(tmp("bad"))
            .args(args)
            .output()
            .unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let (code, err) = run(&[]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--link"), "{err}");
    let (code, err) = run(&["--link", "udpout:127.0.0.1:1"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("signing is on by default"), "{err}");
    let (code, err) = run(&["--link", "carrier-pigeon:1", "--insecure"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("udpin"), "{err}");
    let _ = std::fs::remove_dir_all(tmp("bad"));
}

/// A fig3 run (tracker) against a vehicle whose 5th fix is reported 40 m
/// east of the boat, with `extra` run flags: the run's log, its summary,
/// and where the 5th fix was reported and where the boat was.
fn fig3_with_a_glitch(name: &str, extra: &[&str]) -> (Vec<serde_json::Value>, serde_json::Value, [f64; 2], [f64; 2]) {
    let dir = tmp(name);
    let key = dir.join("key");
    std::fs::write(&key, "a glitchy passphrase\n").unwrap();
    let port = free_port();
    let vlog = dir.join("vehicle.jsonl");
    let v = vehicle_with(port, &key, &vlog, &["--gps-glitch", "5@40,0"]);
    let out = dir.join("run");
    let run = Command::new(env!("CARGO_BIN_EXE_guidec"))
        .args(["run", "missions/paper/fig3-fountains.yaml", "--target", "asv", "-q"])
        .args(["--policy", "tracker", "--link", &format!("udpout:127.0.0.1:{port}")])
        .arg("--signing-key")
        .arg(&key)
        .arg("--out")
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    drop(v);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(matches!(run.status.code(), Some(0 | 1)), "the run ends: {stderr}");
    let log = lines(&out.join("log.jsonl"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let report = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert_eq!(
        report.contains("kept from the estimate by the gate"),
        summary.get("fixes_gated").is_some(),
        "the report says what the summary says"
    );
    let vehicle_log = lines(&vlog);
    let glitch = vehicle_log
        .iter()
        .find(|l| l.get("glitch").is_some())
        .expect("the vehicle served a 5th fix");
    assert_eq!(glitch["fix"], 5);
    let reported = [glitch["x"].as_f64().unwrap(), glitch["y"].as_f64().unwrap()];
    let boat = [reported[0] - 40.0, reported[1]];
    // Every fix served is in the log, the gated one included.
    assert_eq!(
        vehicle_log.iter().filter(|l| l.get("fix").is_some()).count(),
        fixes_in(&log)
    );
    let _ = std::fs::remove_dir_all(&dir);
    (log, summary, reported, boat)
}

/// The decision at which the n-th exact fix (counting the start fix as the
/// first) arrived.
fn line_of_fix(log: &[serde_json::Value], n: usize) -> &serde_json::Value {
    log.iter()
        .filter(|l| l["fix"] == true)
        .nth(n - 2)
        .expect("that many fixes")
}

#[test]
fn on_a_boat_a_fix_40_m_off_is_gated_and_the_estimate_stays_put() {
    let dist = |l: &serde_json::Value, p: [f64; 2]| {
        (l["estimate"]["x"].as_f64().unwrap() - p[0]).hypot(l["estimate"]["y"].as_f64().unwrap() - p[1])
    };
    let (log, summary, reported, boat) = fig3_with_a_glitch("gated", &[]);
    let events: Vec<&serde_json::Value> = log
        .iter()
        .flat_map(|l| l["events"].as_array().into_iter().flatten())
        .filter(|e| e["kind"] == "fix_gated" || e["kind"] == "estimate_reset")
        .collect();
    assert_eq!(events.len(), 1, "{events:?}");
    assert_eq!(events[0]["kind"], "fix_gated");
    let at = events[0]["at"].as_array().unwrap();
    assert!(
        (at[0].as_f64().unwrap() - reported[0]).hypot(at[1].as_f64().unwrap() - reported[1]) < 0.05,
        "{at:?} against {reported:?}"
    );
    let message = events[0]["message"].as_str().unwrap();
    let off: f64 = message
        .strip_prefix("a fix ")
        .and_then(|m| m.split(' ').next())
        .and_then(|d| d.parse().ok())
        .unwrap_or_else(|| panic!("{message}"));
    assert!((35.0..45.0).contains(&off), "{message}");
    assert!(message.contains(" m from the estimate was not applied"), "{message}");
    assert_eq!(summary["fixes_gated"], 1, "{summary}");
    let line = line_of_fix(&log, 5);
    assert!(
        line["events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["kind"] == "fix_gated")
    );
    assert!(dist(line, boat) < 5.0, "the estimate stays with the boat: {line}");

    // The same with the fixes asked for as GLOBAL_POSITION_INT.
    let (log, summary, _, boat) = fig3_with_a_glitch("gated-global", &["--fix-message", "global-position-int"]);
    assert_eq!(summary["fixes_gated"], 1, "{summary}");
    let line = line_of_fix(&log, 5);
    assert!(dist(line, boat) < 5.0, "the estimate stays with the boat: {line}");

    // Without the gate the same fix drags the estimate off the boat.
    let (log, summary, _, boat) = fig3_with_a_glitch("ungated", &["--no-fix-gate"]);
    assert!(summary.get("fixes_gated").is_none(), "{summary}");
    let line = line_of_fix(&log, 5);
    assert!(dist(line, boat) > 10.0, "{line}");
}

#[test]
fn a_pilot_switching_the_boat_to_manual_aborts_the_run_and_guidec_lets_go() {
    use guidec::exec::link::{LinkAddress, read_key};
    use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, HEARTBEAT_DATA, MavCmd, MavMessage, MavType};
    use mavlink::{MavConnection, MavHeader, SigningConfig};
    let dir = tmp("pilot");
    let key = dir.join("key");
    std::fs::write(&key, "the pilot's passphrase\n").unwrap();
    let port = free_port();
    let vlog = dir.join("vehicle.jsonl");
    let v = vehicle(port, &key, &vlog);
    let out = dir.join("run");
    let mut run = spawn_multi_goal(port, &key, &out, &[]);
    let log = out.join("log.jsonl");
    wait_for_decisions(&log, 5);
    // The pilot's ground station (signed with the same key) says MANUAL.
    let mut pilot = LinkAddress::parse(&format!("udpout:127.0.0.1:{port}"))
        .unwrap()
        .open()
        .unwrap();
    pilot.setup_signing(Some(SigningConfig::new(read_key(&key).unwrap(), 2, true, false)));
    let h = MavHeader {
        system_id: 255,
        component_id: 191,
        sequence: 0,
    };
    for _ in 0..3 {
        let _ = pilot.send(
            &h,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                mavtype: MavType::MAV_TYPE_GCS,
                ..HEARTBEAT_DATA::DEFAULT
            }),
        );
        let _ = pilot.send(
            &h,
            &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command: MavCmd::MAV_CMD_DO_SET_MODE,
                param1: 1.0,
                param2: 0.0,
                target_system: 1,
                target_component: 1,
                ..COMMAND_LONG_DATA::DEFAULT
            }),
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let status = run.wait().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    drop(v);
    assert_eq!(status.code(), Some(3), "a take-over aborts the run");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let ended = summary["ended"].as_str().unwrap();
    assert!(
        ended.starts_with("aborted: taken over: the vehicle is in MANUAL"),
        "{summary}"
    );
    let last = lines(&log).pop().unwrap();
    assert!(
        last["events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["kind"] == "abort" && e["message"].as_str().unwrap().contains("taken over")),
        "{last}"
    );
    // The last mode the boat was put in is the pilot's: guidec let go.
    let vehicle_log = lines(&vlog);
    let last_mode = vehicle_log.iter().rev().find(|l| l["command"] == "mode").unwrap();
    assert_eq!(last_mode["mode"], "manual", "{last_mode}");
    let _ = std::fs::remove_dir_all(&dir);
}
