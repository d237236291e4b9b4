//! The MAVLink target against the software-in-the-loop vehicle over loopback
//! UDP: a clean link, a fault-injecting relay (loss, reordering, duplicates,
//! garbage, a 5 s silence), message signing, bad addresses and keys, and
//! GPS answers that are no fix (no lock, off the Earth, off the map).
//! Every test runs the vehicle faster than real time and stops by itself.

use guidec::exec::link::{self, FixMessage, LinkAddress};
use guidec::exec::mavlink::{AsvOptions, AsvTarget, FIX_MARGIN_M};
use guidec::exec::target::{Command, FixRefused, LinkState, Sensed, Target, TargetError, VehicleMode};
use guidec::exec::vehicle::{self, Vehicle, VehicleOptions, VehicleStats};
use guidec::map::Map;
use guidec::world::{Action, wrap_pi};
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, GPS_RAW_INT_DATA, GpsFixType, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag,
    MavResult, MavType,
};
use mavlink::{MavConnection, MavHeader, SigningConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

const KEY: [u8; 32] = *b"guidec-test-key-0123456789abcdef";

fn lake() -> Map {
    Map::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/lake")).expect("the lake map loads")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("guidec-mavlink-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

struct Sitl {
    port: u16,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<(u64, Result<VehicleStats, String>)>>,
    log: PathBuf,
}

impl Sitl {
    fn spawn(key: Option<[u8; 32]>, speedup: f64, log: &str) -> Sitl {
        Sitl::spawn_with(key, speedup, log, Vec::new())
    }

    /// A vehicle whose receiver has no lock in the windows `gps_outages`.
    fn spawn_with(key: Option<[u8; 32]>, speedup: f64, log: &str, gps_outages: Vec<(f64, f64)>) -> Sitl {
        let socket = UdpSocket::bind("127.0.0.1:0").expect("bind loopback");
        let port = socket.local_addr().expect("local addr").port();
        let conn = link::udpin_on(socket).expect("udpin");
        let map = lake();
        let start = vehicle::default_start(&map).expect("the lake has a berth");
        let log = tmp(log);
        let options = VehicleOptions {
            speedup,
            key,
            duration_s: Some(600.0),
            gps_outages,
            gps_glitches: Vec::new(),
        };
        let mut v = Vehicle::new(&map, start, 3, conn, options, Some(&log)).expect("vehicle");
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let handle = std::thread::spawn(move || {
            let r = v.run(&s).map_err(|e| e.to_string());
            (v.fixes_served(), r)
        });
        Sitl {
            port,
            stop,
            handle: Some(handle),
            log,
        }
    }

    fn finish(mut self) -> (VehicleStats, Vec<serde_json::Value>) {
        self.stop.store(true, Ordering::Relaxed);
        let (served, stats) = self.handle.take().expect("running").join().expect("vehicle thread");
        let stats = stats.expect("the vehicle ran without error");
        assert_eq!(served, stats.fixes_served);
        (stats, read_log(&self.log))
    }
}

impl Drop for Sitl {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

fn read_log(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .expect("command log")
        .lines()
        .map(|l| serde_json::from_str(l).expect("every log line is JSON"))
        .collect()
}

fn target(port: u16, key: Option<[u8; 32]>) -> AsvTarget {
    let address = LinkAddress::parse(&format!("udpout:127.0.0.1:{port}")).expect("address");
    let mut o = AsvOptions::new(address, key, lake().frame());
    o.start_timeout = Duration::from_secs(5);
    AsvTarget::new(o)
}

/// The HEARTBEAT an armed Rover in GUIDED sends (for the hand-written
/// vehicles).
fn rover_guided_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 15,
        mavtype: MavType::MAV_TYPE_SURFACE_BOAT,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
            | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED,
        ..HEARTBEAT_DATA::DEFAULT
    })
}

/// A hand-written vehicle's COMMAND_ACK.
fn send_ack(conn: &mavlink::Connection<MavMessage>, h: &MavHeader, command: MavCmd, result: MavResult) {
    use mavlink::dialects::ardupilotmega::COMMAND_ACK_DATA;
    let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        ..COMMAND_ACK_DATA::DEFAULT
    });
    let _ = conn.send(h, &ack);
}

/// A hand-written vehicle's ATTITUDE at `t_ms` of its clock, heading 0.3.
fn send_attitude(conn: &mavlink::Connection<MavMessage>, h: &MavHeader, t_ms: u32) {
    use mavlink::dialects::ardupilotmega::ATTITUDE_DATA;
    let attitude = MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: t_ms,
        yaw: 0.3,
        ..ATTITUDE_DATA::DEFAULT
    });
    let _ = conn.send(h, &attitude);
}

fn cmd(throttle: f64, heading: f64, fix: bool) -> Command {
    Command {
        action: Action::new(throttle, heading, fix),
        hold: false,
    }
}

#[test]
fn clean_link_streams_samples_follows_heading_and_every_fix_is_served_once() {
    let sitl = Sitl::spawn(Some(KEY), 20.0, "clean.jsonl");
    let mut t = target(sitl.port, Some(KEY));
    let pose = t.start().expect("start").expect("a start pose");
    // The start fix is near the berth (σ = 0.5 m), facing north.
    assert!(
        pose.position.dist(guidec::map::geometry::Vec2::new(40.0, 20.5)) < 2.5,
        "{pose:?}"
    );
    assert!(
        wrap_pi(pose.heading - std::f64::consts::FRAC_PI_2).abs() < 0.1,
        "{pose:?}"
    );
    let heading = 1.2;
    let mut fixes = 0;
    let mut last_t = 0.0;
    let mut out: Vec<Sensed> = Vec::new();
    let mut wall: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for k in 0..12 {
        let want_fix = k % 3 == 2;
        let t0 = Instant::now();
        let s = t.step(&cmd(60.0, heading, want_fix)).expect("step");
        wall[usize::from(want_fix)].push(t0.elapsed().as_secs_f64());
        assert_eq!(s.link, LinkState::Ok, "step {k}");
        assert_eq!(s.mode, VehicleMode::Guided, "step {k}");
        assert_eq!(s.samples.len(), 10, "step {k}");
        let span: f64 = s.samples.iter().map(|x| x.dt).sum();
        assert!((span - 1.0).abs() < 1e-9, "step {k}: {span}");
        assert!((s.t - last_t - 1.0).abs() < 1e-9, "step {k}: {} after {last_t}", s.t);
        last_t = s.t;
        assert_eq!(s.gps.is_some(), want_fix, "step {k}");
        fixes += usize::from(want_fix);
        out.push(s);
    }
    let mean = |v: &[f64]| 1e3 * v.iter().sum::<f64>() / v.len().max(1) as f64;
    // At 20× one second of vehicle time is 50 ms of wall time; a fix adds a round trip.
    eprintln!(
        "step wall time at 20x: {:.1} ms without a fix, {:.1} ms with one",
        mean(&wall[0]),
        mean(&wall[1])
    );
    let last = out.last().and_then(|s| s.samples.last()).expect("samples");
    assert!(
        wrap_pi(last.heading - heading).abs() < 0.1,
        "heading {} vs {heading}",
        last.heading
    );
    assert!(last.water_speed > 1.0, "underway: {}", last.water_speed);
    t.stop().expect("stop");
    let (stats, log) = sitl.finish();
    let served_in_log = log.iter().filter(|l| l.get("fix").is_some()).count() as u64;
    assert_eq!(t.fix_requests(), 1 + fixes as u64);
    assert_eq!(stats.fixes_served, t.fix_requests());
    assert_eq!(served_in_log, stats.fixes_served);
    assert_eq!(t.fixes_received(), stats.fixes_served);
    assert!(log.iter().any(|l| l["command"] == "arm" && l["armed"] == true));
    assert!(log.iter().any(|l| l["command"] == "mode" && l["mode"] == "guided"));
    assert_eq!(
        log.iter().rfind(|l| l["command"] == "mode").map(|l| l["mode"].clone()),
        Some(serde_json::json!("hold")),
        "stop() holds, and nothing puts the vehicle back in GUIDED after it"
    );
    assert!(log.iter().any(|l| l["command"] == "setpoint"
        && l["obeyed"] == true
        && l["throttle"].as_f64().is_some_and(|x| (x - 60.0).abs() < 1e-3)));
}

/// A UDP relay between the ground station and the vehicle that loses,
/// reorders, duplicates and garbles datagrams, and falls silent on demand.
struct Relay {
    port: u16,
    silent: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl Relay {
    fn spawn(vehicle_port: u16, seed: u64) -> Relay {
        let front = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let back = UdpSocket::bind("127.0.0.1:0").expect("bind");
        back.connect(("127.0.0.1", vehicle_port)).expect("connect");
        front.set_nonblocking(true).expect("nonblocking");
        back.set_nonblocking(true).expect("nonblocking");
        let port = front.local_addr().expect("addr").port();
        let silent = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let (si, st) = (silent.clone(), stop.clone());
        let handle = std::thread::spawn(move || {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut gcs: Option<SocketAddr> = None;
            let mut held: [Option<Vec<u8>>; 2] = [None, None];
            let mut buf = [0u8; 2048];
            while !st.load(Ordering::Relaxed) {
                let mut idle = true;
                for (dir, slot) in held.iter_mut().enumerate() {
                    let got = if dir == 0 {
                        front.recv_from(&mut buf).map(|(n, a)| {
                            gcs = Some(a);
                            n
                        })
                    } else {
                        back.recv(&mut buf)
                    };
                    let Ok(n) = got else { continue };
                    idle = false;
                    if si.load(Ordering::Relaxed) {
                        continue;
                    }
                    let send = |d: &[u8]| {
                        if dir == 0 {
                            let _ = back.send(d);
                        } else if let Some(a) = gcs {
                            let _ = front.send_to(d, a);
                        }
                    };
                    let p = buf[..n].to_vec();
                    let r: f64 = rng.random();
                    if r < 0.20 {
                        continue; // lost
                    }
                    if rng.random::<f64>() < 0.05 {
                        let junk: Vec<u8> = (0..rng.random_range(1..40)).map(|_| rng.random()).collect();
                        send(&junk);
                    }
                    if rng.random::<f64>() < 0.08 && slot.is_none() {
                        *slot = Some(p); // sent after the next one: reordered
                        continue;
                    }
                    send(&p);
                    if rng.random::<f64>() < 0.05 {
                        send(&p); // duplicated
                    }
                    if let Some(h) = slot.take() {
                        send(&h);
                    }
                }
                if idle {
                    std::thread::sleep(Duration::from_micros(200));
                }
            }
        });
        Relay {
            port,
            silent,
            stop,
            handle: Some(handle),
        }
    }

    /// Drops everything, both ways, for `d` from now (in the background).
    fn silence(&self, d: Duration) {
        self.silent.store(true, Ordering::Relaxed);
        let s = self.silent.clone();
        std::thread::spawn(move || {
            std::thread::sleep(d);
            s.store(false, Ordering::Relaxed);
        });
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[test]
fn faulty_link_degrades_then_a_5_s_silence_trips_the_failsafe_and_the_run_resumes() {
    let sitl = Sitl::spawn(Some(KEY), 20.0, "faulty.jsonl");
    let relay = Relay::spawn(sitl.port, 7);
    let mut t = target(relay.port, Some(KEY));
    t.start().expect("start through a lossy link");
    let heading = 1.0;
    let mut out: Vec<Sensed> = Vec::new();
    let mut wall = Vec::new();
    for k in 0..16 {
        if k == 6 {
            relay.silence(Duration::from_secs(5));
        }
        let t0 = Instant::now();
        let s = t
            .step(&cmd(50.0, heading, k % 2 == 0))
            .expect("the run survives a 5 s silence");
        wall.push(t0.elapsed());
        eprintln!(
            "step {k}: t {:.1} mode {:?} link {:?} samples {}",
            s.t,
            s.mode,
            s.link,
            s.samples.len()
        );
        out.push(s);
    }
    let degraded = out
        .iter()
        .filter(|s| matches!(s.link, LinkState::Degraded { .. }))
        .count();
    assert!(degraded > 0, "20 % loss shows as degraded steps");
    let lost = out
        .iter()
        .position(|s| matches!(s.link, LinkState::Lost { silence_s } if silence_s >= 4.0))
        .expect("the silence is reported as a lost link");
    assert!(wall[lost] >= Duration::from_secs(4), "the step waited out the silence");
    // The silence trips the failsafe: HOLD comes with the lost link or on
    // the step after it. A lossy link may trip it earlier too (a CI run of
    // session 27 held at step 4, before the silence: 1.5 s of vehicle time
    // without a heartbeat, i.e. three in a row lost at 20 % loss, or a
    // 75 ms stall of the test's threads at its 20x speed-up), as
    // ArduPilot's own failsafe would; that is not what this test pins.
    let hold = (lost..out.len().min(lost + 2))
        .find(|&i| out[i].mode == VehicleMode::Hold)
        .expect("the silence trips the failsafe");
    assert!(
        out[hold + 1..].iter().any(|s| s.mode == VehicleMode::Guided),
        "GUIDED is restored after the silence"
    );
    // Dead reckoning still gets most of its samples, and time only moves on.
    let n: usize = out.iter().map(|s| s.samples.len()).sum();
    assert!(n > 16 * 5, "{n} samples");
    for w in out.windows(2) {
        assert!(w[1].t > w[0].t);
    }
    for s in &out {
        for p in s.samples.windows(2) {
            assert!(p[1].t > p[0].t && (p[1].dt - (p[1].t - p[0].t)).abs() < 1e-9);
        }
    }
    // After the restore the boat follows the setpoint again.
    let last = out.last().and_then(|s| s.samples.last()).expect("samples");
    assert!(wrap_pi(last.heading - heading).abs() < 0.15, "{}", last.heading);
    assert!(last.water_speed > 0.5, "underway again: {}", last.water_speed);
    let _ = t.stop();
    drop(relay);
    let (stats, log) = sitl.finish();
    let fs = log
        .iter()
        .position(|l| l["event"] == "failsafe")
        .expect("the vehicle logged its failsafe");
    assert!(
        log[fs..]
            .iter()
            .any(|l| l["command"] == "mode" && l["mode"] == "guided"),
        "GUIDED was commanded after the failsafe"
    );
    // Each fix used was served; signing rejects duplicated requests as replays.
    assert!(t.fixes_received() <= stats.fixes_served);
    assert!(stats.fixes_served <= t.fix_requests());
}

#[test]
fn a_silence_longer_than_the_abort_timeout_is_link_lost() {
    let sitl = Sitl::spawn(Some(KEY), 20.0, "abort.jsonl");
    let relay = Relay::spawn(sitl.port, 11);
    let address = LinkAddress::parse(&format!("udpout:127.0.0.1:{}", relay.port)).expect("address");
    let mut o = AsvOptions::new(address, Some(KEY), lake().frame());
    o.abort_timeout = Duration::from_secs(2);
    let mut t = AsvTarget::new(o);
    t.start().expect("start");
    for _ in 0..2 {
        t.step(&cmd(40.0, 1.5, false)).expect("step");
    }
    relay.silence(Duration::from_secs(5));
    let t0 = Instant::now();
    let err = loop {
        match t.step(&cmd(40.0, 1.5, false)) {
            Ok(_) => assert!(
                t0.elapsed() < Duration::from_secs(1),
                "steps go on only until the silence starts"
            ),
            Err(e) => break e,
        }
    };
    let waited = t0.elapsed();
    assert!(matches!(err, TargetError::LinkLost(_)), "{err}");
    assert!(err.to_string().contains("abort timeout 2.0 s"), "{err}");
    // the 2 s run from the last message heard, which arrived a little
    // before `t0` (the streams run at the vehicle's 20× speed-up): a
    // CI run measured 1.99995 s
    assert!(
        waited >= Duration::from_millis(1750) && waited < Duration::from_secs(4),
        "{waited:?}"
    );
    assert!(t.stop().is_err(), "no vehicle answers while the link is silent");
    drop(relay);
    let (_, log) = sitl.finish();
    assert!(log.iter().any(|l| l["event"] == "failsafe" && l["mode"] == "hold"));
}

fn rogue(port: u16, key: Option<[u8; 32]>) -> mavlink::Connection<MavMessage> {
    let mut c = LinkAddress::parse(&format!("udpout:127.0.0.1:{port}"))
        .expect("address")
        .open()
        .expect("open");
    if let Some(k) = key {
        c.setup_signing(Some(SigningConfig::new(k, 2, true, false)));
    }
    c
}

fn send_arm(c: &mavlink::Connection<MavMessage>) {
    send_command(c, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0);
}

/// A heartbeat and a command from another ground station (system 255),
/// three times.
fn send_command(c: &mavlink::Connection<MavMessage>, command: MavCmd, param1: f32, param2: f32) {
    let h = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        ..HEARTBEAT_DATA::DEFAULT
    });
    let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command,
        param1,
        param2,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    });
    for _ in 0..3 {
        c.send(&h, &hb).expect("send");
        c.send(&h, &cmd).expect("send");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn with_signing_unsigned_and_wrongly_signed_commands_are_not_obeyed() {
    let sitl = Sitl::spawn(Some(KEY), 20.0, "signing.jsonl");
    send_arm(&rogue(sitl.port, None));
    send_arm(&rogue(sitl.port, Some(*b"not-the-key-not-the-key-not-the!")));
    std::thread::sleep(Duration::from_millis(300));
    let before = read_log(&sitl.log);
    assert!(
        before.is_empty(),
        "nothing unsigned or wrongly signed was obeyed: {before:?}"
    );
    send_arm(&rogue(sitl.port, Some(KEY)));
    std::thread::sleep(Duration::from_millis(300));
    let (stats, log) = sitl.finish();
    assert!(
        log.iter().any(|l| l["command"] == "arm" && l["armed"] == true),
        "{log:?}"
    );
    assert!(stats.commands_obeyed >= 1);
}

#[test]
fn a_target_with_the_wrong_key_never_finds_the_vehicle() {
    let sitl = Sitl::spawn(Some(KEY), 20.0, "wrongkey.jsonl");
    let address = LinkAddress::parse(&format!("udpout:127.0.0.1:{}", sitl.port)).expect("address");
    let mut o = AsvOptions::new(address, Some([7u8; 32]), lake().frame());
    o.start_timeout = Duration::from_millis(600);
    let err = AsvTarget::new(o).start().expect_err("no heartbeat verifies");
    assert!(matches!(err, TargetError::Start(_)), "{err}");
    assert!(err.to_string().contains("same signing key"), "{err}");
    let (_, log) = sitl.finish();
    assert!(log.is_empty(), "{log:?}");
}

#[test]
fn bad_addresses_and_no_vehicle_are_clean_start_errors() {
    for bad in [
        "udp:127.0.0.1:1",
        "udpout:127.0.0.1",
        "tcpout:127.0.0.1:port",
        "serial:/dev/null:x",
    ] {
        let e = LinkAddress::parse(bad).expect_err(bad);
        assert!(e.to_string().contains("bad link address"), "{e}");
    }
    // Nothing listens on this TCP port: connecting fails at start.
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
        l.local_addr().expect("addr").port()
    };
    let address = LinkAddress::parse(&format!("tcpout:127.0.0.1:{port}")).expect("address");
    let err = AsvTarget::new(AsvOptions::new(address, None, lake().frame()))
        .start()
        .expect_err("refused");
    assert!(
        matches!(err, TargetError::Start(_)) && err.to_string().contains("cannot open link"),
        "{err}"
    );
    // UDP out to nobody: no heartbeat within the start timeout.
    let address = LinkAddress::parse("udpout:127.0.0.1:9").expect("address");
    let mut o = AsvOptions::new(address, None, lake().frame());
    o.start_timeout = Duration::from_millis(300);
    let err = AsvTarget::new(o).start().expect_err("nobody there");
    assert!(err.to_string().contains("no heartbeat from a vehicle"), "{err}");
    // Stepping a target that never started is an error, not a panic.
    let address = LinkAddress::parse("udpout:127.0.0.1:9").expect("address");
    let mut t = AsvTarget::new(AsvOptions::new(address, None, lake().frame()));
    assert!(t.step(&cmd(10.0, 0.0, false)).is_err());
    assert!(t.stop().is_ok(), "nothing to stop");
}

fn guidec(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_guidec"))
        .args(args)
        .output()
        .expect("run guidec")
}

#[test]
fn the_vehicle_command_rejects_bad_addresses_keys_and_missing_signing() {
    let key = tmp("empty.key");
    std::fs::write(&key, "\n").expect("write");
    let key = key.to_str().expect("utf-8 path");
    for (args, says) in [
        (
            vec!["--listen", "udpin:127.0.0.1", "--insecure"],
            "bad link address `udpin:127.0.0.1`",
        ),
        (
            vec!["--listen", "udpin:127.0.0.1:0"],
            "message signing is on by default",
        ),
        (
            vec!["--listen", "udpin:127.0.0.1:0", "--signing-key", "/nonexistent.key"],
            "bad signing key file /nonexistent.key",
        ),
        (vec!["--listen", "udpin:127.0.0.1:0", "--signing-key", key], "empty"),
        (
            vec!["--listen", "udpin:127.0.0.1:0", "--insecure", "--start", "1,x"],
            "`x` is not a number",
        ),
        (
            vec!["--listen", "udpin:127.0.0.1:0", "--insecure", "--speedup", "0"],
            "speedup 0",
        ),
        (
            vec!["--listen", "udpin:127.0.0.1:0", "--insecure", "--gps-outage", "30..10"],
            "--gps-outage `30..10`: expected FROM..TO",
        ),
        (
            vec!["--listen", "udpin:127.0.0.1:0", "--insecure", "--gps-outage", "10"],
            "--gps-outage `10`: expected FROM..TO",
        ),
    ] {
        let mut all = vec!["vehicle", "--map", "lake"];
        all.extend(args.iter().copied());
        let out = guidec(&all);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{all:?}: {err}");
        assert!(err.contains(says), "{all:?}: {err}");
    }
}

#[test]
fn the_vehicle_binary_serves_a_short_unsigned_run() {
    let port = UdpSocket::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port();
    let log = tmp("binary.jsonl");
    let listen = format!("udpin:127.0.0.1:{port}");
    let log_s = log.to_str().expect("utf-8 path");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_guidec"))
        .args([
            "vehicle",
            "--listen",
            &listen,
            "--map",
            "lake",
            "--insecure",
            "--speedup",
            "25",
        ])
        .args(["--duration", "12", "--log", log_s])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn guidec vehicle");
    let mut t = target(port, None);
    t.start().expect("start");
    for k in 0..4 {
        let s = t.step(&cmd(30.0, 2.0, k == 1)).expect("step");
        assert!(!s.samples.is_empty());
    }
    let out = child.wait_with_output().expect("the vehicle stops after --duration");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stats: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stats JSON");
    assert_eq!(stats["fixes_served"].as_u64(), Some(t.fix_requests()));
    assert_eq!(t.fix_requests(), 2);
    assert_eq!(read_log(&log).iter().filter(|l| l.get("fix").is_some()).count(), 2);
}

/// A misbehaving "vehicle": samples 50 ms apart, duplicates, a clock that
/// steps back, NaN attitudes and a fix at an impossible latitude.
#[test]
fn odd_vehicle_messages_never_panic_the_target() {
    use mavlink::dialects::ardupilotmega::{ATTITUDE_DATA, GPS_RAW_INT_DATA, GpsFixType, MavResult, VFR_HUD_DATA};
    let good = link::enu_to_e7(&lake().frame(), guidec::map::geometry::Vec2::new(50.0, 50.0));
    let socket = UdpSocket::bind("127.0.0.1:0").expect("bind loopback");
    let port = socket.local_addr().expect("addr").port();
    let conn = link::udpin_on(socket).expect("udpin");
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let fake = std::thread::spawn(move || {
        let h = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        let mut t_ms: u32 = 1000;
        let mut k = 0u32;
        let mut asked = 0u32;
        let until = Instant::now() + Duration::from_secs(8);
        while !s.load(Ordering::Relaxed) && Instant::now() < until {
            while let Ok((_, m)) = conn.try_recv() {
                if let MavMessage::COMMAND_LONG(c) = m {
                    send_ack(&conn, &h, c.command, MavResult::MAV_RESULT_ACCEPTED);
                    if c.command == MavCmd::MAV_CMD_REQUEST_MESSAGE {
                        // Every other answer is garbage (no fix type, off the
                        // Earth); the rest are good positions at odd times.
                        asked += 1;
                        let garbage = asked % 2 == 1;
                        let _ = conn.send(
                            &h,
                            &MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                                lat: if garbage { i32::MAX } else { good.0 },
                                lon: if garbage { i32::MIN } else { good.1 },
                                time_usec: u64::MAX,
                                fix_type: if garbage {
                                    GpsFixType::GPS_FIX_TYPE_3D_FIX
                                } else {
                                    GpsFixType::GPS_FIX_TYPE_RTK_FIXED
                                },
                                eph: if garbage { 0 } else { u16::MAX },
                                h_acc: if garbage { u32::MAX } else { 0 },
                                ..GPS_RAW_INT_DATA::DEFAULT
                            }),
                        );
                    }
                }
            }
            k += 1;
            t_ms = match k % 17 {
                0 => t_ms.saturating_sub(200), // the clock steps back
                5 => t_ms,                     // a duplicate
                3 | 9 => t_ms + 30,            // closer than a sample window
                _ => t_ms + 50,                // twice the usual rate
            };
            let yaw = if k.is_multiple_of(11) { f32::NAN } else { 0.3 };
            let _ = conn.send(
                &h,
                &MavMessage::VFR_HUD(VFR_HUD_DATA {
                    airspeed: if k.is_multiple_of(13) { f32::INFINITY } else { 1.0 },
                    ..VFR_HUD_DATA::DEFAULT
                }),
            );
            let _ = conn.send(
                &h,
                &MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: t_ms,
                    yaw,
                    yawspeed: 0.01,
                    ..ATTITUDE_DATA::DEFAULT
                }),
            );
            if k.is_multiple_of(10) {
                let _ = conn.send(&h, &rover_guided_heartbeat());
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    });
    let mut t = target(port, None);
    let pose = t.start().expect("start").expect("pose");
    assert!(pose.heading.is_finite());
    for _ in 0..3 {
        let s = t.step(&cmd(f64::NAN, f64::INFINITY, true)).expect("step");
        assert!(!s.samples.is_empty());
        for p in &s.samples {
            assert!(
                p.dt > 0.0 && p.heading.is_finite() && p.water_speed.is_finite(),
                "{p:?}"
            );
        }
        // The garbage answer is refused, the good one after it taken, with
        // the nominal accuracy since it states none.
        let g = s.gps.expect("the second answer is good");
        assert!(
            g.position.dist(guidec::map::geometry::Vec2::new(50.0, 50.0)) < 0.01,
            "{g:?}"
        );
        assert_eq!(g.sigma, 0.5, "{g:?}");
        assert!(
            matches!(s.fix_refused.recent()[..], [FixRefused::NotOnEarth { .. }]),
            "{:?}",
            s.fix_refused
        );
    }
    stop.store(true, Ordering::Relaxed);
    fake.join().expect("fake vehicle");
}

#[test]
fn the_same_run_works_over_tcp() {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind loopback");
    let port = listener.local_addr().expect("addr").port();
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let vehicle = std::thread::spawn(move || {
        let conn = link::tcpin_on(listener).map_err(|e| e.to_string())?;
        let map = lake();
        let start = vehicle::default_start(&map).ok_or("no berth")?;
        let options = VehicleOptions {
            speedup: 20.0,
            key: Some(KEY),
            duration_s: Some(120.0),
            gps_outages: Vec::new(),
            gps_glitches: Vec::new(),
        };
        let mut v = Vehicle::new(&map, start, 5, conn, options, None).map_err(|e| e.to_string())?;
        v.run(&s).map_err(|e| e.to_string())
    });
    let address = LinkAddress::parse(&format!("tcpout:127.0.0.1:{port}")).expect("address");
    let mut t = AsvTarget::new(AsvOptions::new(address, Some(KEY), lake().frame()));
    t.start().expect("start over TCP");
    for k in 0..4 {
        let s = t.step(&cmd(40.0, 0.5, k == 2)).expect("step");
        assert_eq!(s.samples.len(), 10);
        assert_eq!(s.link, LinkState::Ok);
    }
    t.stop().expect("stop");
    stop.store(true, Ordering::Relaxed);
    let stats = vehicle.join().expect("vehicle thread").expect("the vehicle ran");
    assert_eq!(stats.fixes_served, 2);
    assert_eq!(t.fixes_received(), 2);
}

/// A target that takes fixes only on the lake map (plus the margin), as
/// `guidec run --target asv` sets it up.
fn fenced_target(port: u16, key: Option<[u8; 32]>) -> AsvTarget {
    fenced_target_asking(port, key, FixMessage::GpsRawInt)
}

/// A fenced target that asks for its fixes as `message`.
fn fenced_target_asking(port: u16, key: Option<[u8; 32]>, message: FixMessage) -> AsvTarget {
    let address = LinkAddress::parse(&format!("udpout:127.0.0.1:{port}")).expect("address");
    let mut o = AsvOptions::new(address, key, lake().frame());
    o.start_timeout = Duration::from_secs(5);
    o.fix_area = Some((lake().bounds(), FIX_MARGIN_M));
    o.fix_message = message;
    AsvTarget::new(o)
}

/// The same with either fix message: a GPS_RAW_INT without lock says
/// NO_FIX, a GLOBAL_POSITION_INT says latitude and longitude 0; either is
/// refused, never moved to, and the run goes on.
#[test]
fn a_receiver_without_lock_is_no_fix_and_the_run_goes_on_through_the_outage() {
    for (message, says) in [
        (FixMessage::GpsRawInt, "GPS_FIX_TYPE_NO_FIX"),
        (
            FixMessage::GlobalPositionInt,
            "GLOBAL_POSITION_INT at latitude 0, longitude 0",
        ),
    ] {
        through_an_outage(message, says);
    }
}

fn through_an_outage(message: FixMessage, says: &str) {
    // no lock from 4 s to 12 s of vehicle time
    let sitl = Sitl::spawn_with(Some(KEY), 20.0, &format!("outage-{message:?}.jsonl"), vec![(4.0, 12.0)]);
    let mut t = fenced_target_asking(sitl.port, Some(KEY), message);
    let pose = t.start().expect("the start fix comes before the outage").expect("pose");
    assert!(lake().bounds().contains(pose.position), "{pose:?}");
    let (mut fixed_before, mut refused_steps, mut fixed_after, mut refused) = (0, 0, 0, 0);
    for _ in 0..20 {
        let s = t
            .step(&cmd(0.0, pose.heading, true))
            .expect("a step through the outage");
        for r in s.fix_refused.recent() {
            assert_eq!(r, &FixRefused::NoPosition { fix_type: says.into() }, "{message:?}");
        }
        refused += s.fix_refused.total();
        match s.gps {
            Some(g) => {
                assert!(lake().bounds().contains(g.position), "{g:?}");
                assert!(s.fix_refused.is_empty() || refused_steps > 0);
                if refused_steps == 0 {
                    fixed_before += 1;
                } else {
                    fixed_after += 1;
                }
            }
            None => {
                assert!(!s.fix_refused.is_empty(), "every request was answered, with no lock");
                assert!(matches!(s.link, LinkState::Degraded { .. }), "{:?}", s.link);
                refused_steps += 1;
            }
        }
    }
    assert!(fixed_before >= 1, "fixes before the outage: {fixed_before}");
    assert!(refused_steps >= 3, "steps without a fix: {refused_steps}");
    assert!(fixed_after >= 3, "fixes after the outage: {fixed_after}");
    // Each step without a fix asked 1 + 3 retries times.
    assert!(
        refused >= 4 * refused_steps,
        "{refused} answers refused in {refused_steps} steps"
    );
    let received = t.fixes_received();
    t.stop().expect("stop");
    let (stats, log) = sitl.finish();
    assert_eq!(stats.fixes_served, received, "every fix served was received");
    let no_fix = log.iter().filter(|l| l.get("no_fix").is_some()).count();
    assert_eq!(no_fix, refused, "every NO_FIX answer the vehicle sent was refused");
    for l in log.iter().filter(|l| l.get("no_fix").is_some()) {
        let at = l["t"].as_f64().expect("t");
        assert!((4.0..12.0).contains(&at), "{l}");
    }
}

#[test]
fn a_receiver_without_lock_at_the_start_is_a_start_error_that_says_so() {
    let sitl = Sitl::spawn_with(None, 20.0, "no-lock.jsonl", vec![(0.0, 1e6)]);
    let mut t = fenced_target(sitl.port, None);
    let err = t.start().expect_err("no start pose without a fix");
    let msg = err.to_string();
    assert!(matches!(err, TargetError::Start(_)), "{err:?}");
    assert!(
        msg.contains("no usable GPS fix for the start pose: 12 answer(s) refused"),
        "{msg}"
    );
    assert!(
        msg.contains("the receiver has no position (GPS_FIX_TYPE_NO_FIX)"),
        "{msg}"
    );
    let (stats, _) = sitl.finish();
    assert_eq!(stats.fixes_served, 0);
}

/// How a fake vehicle answers one request for a GPS_RAW_INT: its
/// COMMAND_ACK's result, then these GPS_RAW_INTs.
type Answer = (MavResult, Vec<GPS_RAW_INT_DATA>);

fn gps_at(lat: i32, lon: i32, fix_type: GpsFixType) -> GPS_RAW_INT_DATA {
    GPS_RAW_INT_DATA {
        lat,
        lon,
        eph: 120,
        fix_type,
        ..GPS_RAW_INT_DATA::DEFAULT
    }
}

/// A fake vehicle on `conn` for up to 8 s (or until `stop`): ATTITUDE
/// every 100 ms of its clock, a Rover heartbeat every 500 ms, and the
/// n-th request for a fix answered with `answers[(n - 1) % len]`.
fn answering_vehicle(
    conn: mavlink::Connection<MavMessage>,
    answers: Vec<Answer>,
    stop: Arc<AtomicBool>,
) -> JoinHandle<()> {
    std::thread::spawn(move || {
        let h = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        let (mut t_ms, mut k, mut asked) = (1000u32, 0u32, 0usize);
        let until = Instant::now() + Duration::from_secs(8);
        while !stop.load(Ordering::Relaxed) && Instant::now() < until {
            while let Ok((_, m)) = conn.try_recv() {
                if let MavMessage::COMMAND_LONG(c) = m {
                    let answer = (c.command == MavCmd::MAV_CMD_REQUEST_MESSAGE).then(|| {
                        asked += 1;
                        &answers[(asked - 1) % answers.len()]
                    });
                    let result = answer.map_or(MavResult::MAV_RESULT_ACCEPTED, |a| a.0);
                    send_ack(&conn, &h, c.command, result);
                    for g in answer.map_or(&[][..], |a| &a.1[..]) {
                        let _ = conn.send(&h, &MavMessage::GPS_RAW_INT(g.clone()));
                    }
                }
            }
            k += 1;
            t_ms += 100;
            send_attitude(&conn, &h, t_ms);
            if k.is_multiple_of(5) {
                let _ = conn.send(&h, &rover_guided_heartbeat());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    })
}

#[test]
fn fixes_off_the_earth_or_far_off_the_map_never_reach_the_estimate() {
    let socket = UdpSocket::bind("127.0.0.1:0").expect("bind loopback");
    let port = socket.local_addr().expect("addr").port();
    let conn = link::udpin_on(socket).expect("udpin");
    let frame = lake().frame();
    let (lat, lon) = link::enu_to_e7(&frame, guidec::map::geometry::Vec2::new(60.0, 70.0));
    // The answers, in turn: off the Earth; a refusal (COMMAND_ACK DENIED,
    // no GPS_RAW_INT); Null Island (a receiver glitch, claiming a 3-D fix);
    // 1.2 km east of the map; a good fix on the lake.
    let east = link::enu_to_e7(
        &frame,
        guidec::map::geometry::Vec2::new(lake().extent().x + 1200.0, 50.0),
    );
    let fix3 = |(lat, lon): (i32, i32)| {
        (
            MavResult::MAV_RESULT_ACCEPTED,
            vec![gps_at(lat, lon, GpsFixType::GPS_FIX_TYPE_3D_FIX)],
        )
    };
    let answers = vec![
        fix3((i32::MAX, i32::MIN)),
        (MavResult::MAV_RESULT_DENIED, Vec::new()),
        fix3((0, 0)),
        fix3(east),
        fix3((lat, lon)),
    ];
    let stop = Arc::new(AtomicBool::new(false));
    let fake = answering_vehicle(conn, answers, stop.clone());
    let address = LinkAddress::parse(&format!("udpout:127.0.0.1:{port}")).expect("address");
    let mut o = AsvOptions::new(address, None, frame);
    o.start_timeout = Duration::from_secs(5);
    o.fix_area = Some((lake().bounds(), FIX_MARGIN_M));
    o.fix_retries = 4;
    let mut t = AsvTarget::new(o);
    let pose = t.start().expect("the fifth answer is good").expect("pose");
    assert!(
        pose.position.dist(guidec::map::geometry::Vec2::new(60.0, 70.0)) < 0.01,
        "{pose:?}"
    );
    let s = t.step(&cmd(0.0, 0.3, true)).expect("step");
    let g = s.gps.expect("the fifth answer again");
    assert!(
        g.position.dist(guidec::map::geometry::Vec2::new(60.0, 70.0)) < 0.01,
        "{g:?}"
    );
    assert!((g.sigma - 1.2).abs() < 1e-9, "HDOP 1.2 × 1 m: {g:?}");
    assert_eq!(s.fix_refused.total(), 4, "{:?}", s.fix_refused);
    assert!(
        matches!(s.fix_refused.recent()[0], FixRefused::NotOnEarth { lat_deg, .. } if lat_deg > 214.0),
        "{:?}",
        s.fix_refused.recent()[0]
    );
    assert_eq!(
        s.fix_refused.recent()[1],
        FixRefused::Denied {
            result: "MAV_RESULT_DENIED".into()
        }
    );
    assert_eq!(
        s.fix_refused.recent()[1].to_string(),
        "the vehicle refused the request (MAV_RESULT_DENIED)"
    );
    for (r, far) in [(&s.fix_refused.recent()[2], 1e6), (&s.fix_refused.recent()[3], 1199.0)] {
        match r {
            FixRefused::OffMap { distance_m, margin_m } => {
                assert!(*distance_m > far && *margin_m == FIX_MARGIN_M, "{r:?}");
            }
            other => panic!("expected off the map, got {other:?}"),
        }
    }
    assert!(
        s.fix_refused.recent()[3]
            .to_string()
            .starts_with("the position is 1200 m off the map"),
        "{}",
        s.fix_refused.recent()[3]
    );
    assert_eq!(t.fixes_received(), 2);
    stop.store(true, Ordering::Relaxed);
    fake.join().expect("fake vehicle");
}

#[test]
fn a_flood_of_answers_without_lock_is_counted_and_only_the_last_few_are_kept() {
    use guidec::exec::target::Refusals;
    let socket = UdpSocket::bind("127.0.0.1:0").expect("bind loopback");
    let port = socket.local_addr().expect("addr").port();
    let conn = link::udpin_on(socket).expect("udpin");
    let frame = lake().frame();
    let (lat, lon) = link::enu_to_e7(&frame, guidec::map::geometry::Vec2::new(60.0, 70.0));
    let good = (
        MavResult::MAV_RESULT_ACCEPTED,
        vec![gps_at(lat, lon, GpsFixType::GPS_FIX_TYPE_3D_FIX)],
    );
    // Every other request is answered by 300 GPS_RAW_INTs without lock.
    let flood = (
        MavResult::MAV_RESULT_ACCEPTED,
        vec![gps_at(0, 0, GpsFixType::GPS_FIX_TYPE_NO_FIX); 300],
    );
    let stop = Arc::new(AtomicBool::new(false));
    let fake = answering_vehicle(conn, vec![good, flood], stop.clone());
    let address = LinkAddress::parse(&format!("udpout:127.0.0.1:{port}")).expect("address");
    let mut o = AsvOptions::new(address, None, frame);
    o.start_timeout = Duration::from_secs(5);
    o.fix_area = Some((lake().bounds(), FIX_MARGIN_M));
    o.fix_retries = 4;
    let mut t = AsvTarget::new(o);
    t.start().expect("the first answer is good").expect("pose");
    let s = t.step(&cmd(0.0, 0.3, true)).expect("step");
    assert!(s.gps.is_some(), "the third answer is good");
    // Loopback keeps them all; a few lost would still be a flood.
    assert!(s.fix_refused.total() >= 200, "{}", s.fix_refused.total());
    assert_eq!(s.fix_refused.recent().len(), Refusals::KEPT);
    assert!(
        s.fix_refused
            .recent()
            .iter()
            .all(|r| matches!(r, FixRefused::NoPosition { fix_type } if fix_type == "GPS_FIX_TYPE_NO_FIX")),
        "{:?}",
        s.fix_refused
    );
    stop.store(true, Ordering::Relaxed);
    fake.join().expect("fake vehicle");
}

/// A pilot (another ground station) switches the boat to MANUAL or HOLD,
/// or disarms it, mid-run: the next step is a take-over error that names it,
/// and the target neither fights for the vehicle (no GUIDED restore) nor
/// puts it in HOLD at the stop.
#[test]
fn a_pilot_taking_over_ends_the_run_and_the_target_lets_go() {
    for (what, command, p1, p2, names) in [
        (
            "manual",
            MavCmd::MAV_CMD_DO_SET_MODE,
            1.0,
            0.0,
            "in MANUAL (not GUIDED)",
        ),
        ("disarm", MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 0.0, "disarmed"),
        (
            "hold",
            MavCmd::MAV_CMD_DO_SET_MODE,
            1.0,
            4.0,
            "put in HOLD, and no failsafe did it",
        ),
    ] {
        let sitl = Sitl::spawn(Some(KEY), 20.0, &format!("takeover-{what}.jsonl"));
        let mut t = target(sitl.port, Some(KEY));
        t.start().expect("start");
        for _ in 0..3 {
            t.step(&cmd(30.0, 0.5, false)).expect("a step before the take-over");
        }
        send_command(&rogue(sitl.port, Some(KEY)), command, p1, p2);
        let mut ended = None;
        for _ in 0..10 {
            match t.step(&cmd(30.0, 0.5, false)) {
                Ok(_) => {}
                Err(e) => {
                    ended = Some(e);
                    break;
                }
            }
        }
        let e = ended.unwrap_or_else(|| panic!("{what}: ten steps after the take-over went on"));
        assert!(matches!(e, TargetError::Override(_)), "{what}: {e}");
        assert!(
            e.to_string().starts_with("taken over: ") && e.to_string().contains(names),
            "{e}"
        );
        assert_eq!(t.overridden(), Some(e.to_string().trim_start_matches("taken over: ")));
        // Later steps say the same, without sending anything.
        assert!(matches!(t.step(&cmd(30.0, 0.5, false)), Err(TargetError::Override(_))));
        t.stop().expect("stopping a vehicle someone else has is no error");
        std::thread::sleep(Duration::from_millis(300));
        let (_, log) = sitl.finish();
        let taken = log
            .iter()
            .rposition(|l| l["command"] == "mode" || l["command"] == "arm")
            .expect("the take-over command is in the vehicle's log");
        let last = &log[taken];
        assert!(
            (what == "manual" && last["mode"] == "manual")
                || (what == "hold" && last["mode"] == "hold")
                || (what == "disarm" && last["armed"] == false),
            "{what}: the last mode or arm command obeyed is the pilot's: {last}"
        );
    }
}

/// How the scripted vehicle of [`pausing_vehicle`] goes to HOLD.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Pause {
    /// Rover's failsafe as its heartbeats show it: status CRITICAL.
    Critical,
    /// A failsafe seen only by its text (the CRITICAL heartbeats lost).
    Text,
    /// Someone else's HOLD: status STANDBY, no failsafe text.
    Pilot,
}

/// A scripted Rover on `conn` for up to 8 s: GUIDED and armed, ATTITUDE
/// every 100 ms of its clock, a heartbeat every 500 ms, every fix request
/// answered on the lake, and HOLD from 3 s of its clock on, the way
/// `pause` says. A DO_SET_MODE to GUIDED while held is obeyed and counted
/// (the count is returned).
fn pausing_vehicle(conn: mavlink::Connection<MavMessage>, pause: Pause, stop: Arc<AtomicBool>) -> JoinHandle<u32> {
    use mavlink::dialects::ardupilotmega::{MavSeverity, MavState, STATUSTEXT_DATA};
    let (lat, lon) = link::enu_to_e7(&lake().frame(), guidec::map::geometry::Vec2::new(60.0, 70.0));
    std::thread::spawn(move || {
        let h = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        let (mut t_ms, mut k, mut restores) = (1000u32, 0u32, 0u32);
        let (mut held, mut paused) = (false, false);
        let until = Instant::now() + Duration::from_secs(8);
        while !stop.load(Ordering::Relaxed) && Instant::now() < until {
            while let Ok((_, m)) = conn.try_recv() {
                let MavMessage::COMMAND_LONG(c) = m else { continue };
                if c.command == MavCmd::MAV_CMD_DO_SET_MODE && c.param2 == 15.0 && held {
                    held = false;
                    restores += 1;
                }
                send_ack(&conn, &h, c.command, MavResult::MAV_RESULT_ACCEPTED);
                if c.command == MavCmd::MAV_CMD_REQUEST_MESSAGE {
                    let _ = conn.send(
                        &h,
                        &MavMessage::GPS_RAW_INT(gps_at(lat, lon, GpsFixType::GPS_FIX_TYPE_3D_FIX)),
                    );
                }
            }
            k += 1;
            t_ms += 100;
            if t_ms >= 4000 && !paused {
                (paused, held) = (true, true);
                if pause == Pause::Text {
                    let text = MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                        severity: MavSeverity::MAV_SEVERITY_INFO,
                        text: "GCS Failsafe Cleared".into(),
                        ..STATUSTEXT_DATA::DEFAULT
                    });
                    let _ = conn.send(&h, &text);
                }
            }
            send_attitude(&conn, &h, t_ms);
            if k.is_multiple_of(5) {
                let mut hb = rover_guided_heartbeat();
                if let MavMessage::HEARTBEAT(b) = &mut hb
                    && held
                {
                    b.custom_mode = 4;
                    b.base_mode.remove(MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED);
                    b.system_status = if pause == Pause::Critical {
                        MavState::MAV_STATE_CRITICAL
                    } else {
                        MavState::MAV_STATE_STANDBY
                    };
                }
                let _ = conn.send(&h, &hb);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        restores
    })
}

/// A HOLD is undone only when a failsafe put the vehicle there: Rover's
/// CRITICAL heartbeats say so, and so does its failsafe text alone. A HOLD
/// with neither is a pilot's or another station's pause: the run ends as a
/// take-over and GUIDED is never asked back.
#[test]
fn a_failsafes_hold_is_undone_and_a_pilots_hold_is_a_take_over() {
    for pause in [Pause::Critical, Pause::Text, Pause::Pilot] {
        let socket = UdpSocket::bind("127.0.0.1:0").expect("bind loopback");
        let port = socket.local_addr().expect("addr").port();
        let conn = link::udpin_on(socket).expect("udpin");
        let stop = Arc::new(AtomicBool::new(false));
        let fake = pausing_vehicle(conn, pause, stop.clone());
        let address = LinkAddress::parse(&format!("udpout:127.0.0.1:{port}")).expect("address");
        let mut o = AsvOptions::new(address, None, lake().frame());
        o.start_timeout = Duration::from_secs(5);
        let mut t = AsvTarget::new(o);
        t.start().expect("start");
        let mut modes = Vec::new();
        let mut ended = None;
        for _ in 0..6 {
            match t.step(&cmd(30.0, 0.3, false)) {
                Ok(s) => modes.push(s.mode),
                Err(e) => {
                    ended = Some(e);
                    break;
                }
            }
        }
        let _ = t.stop();
        stop.store(true, Ordering::Relaxed);
        let restores = fake.join().expect("fake vehicle");
        match pause {
            Pause::Critical | Pause::Text => {
                assert!(ended.is_none(), "{pause:?}: {ended:?}");
                let held = modes.iter().position(|m| *m == VehicleMode::Hold);
                let held = held.unwrap_or_else(|| panic!("{pause:?}: no step held: {modes:?}"));
                assert!(modes[held..].contains(&VehicleMode::Guided), "{pause:?}: {modes:?}");
                assert!(restores >= 1, "{pause:?}: GUIDED was not asked back");
            }
            Pause::Pilot => {
                let e = ended.unwrap_or_else(|| panic!("a pilot's HOLD went on: {modes:?}"));
                assert!(matches!(e, TargetError::Override(_)), "{e}");
                assert!(e.to_string().contains("put in HOLD, and no failsafe did it"), "{e}");
                assert_eq!(restores, 0, "GUIDED was asked back from a pilot's HOLD");
            }
        }
    }
}

/// Fixes asked for as GLOBAL_POSITION_INT (DESIGN §7's other message):
/// each request is served once and received once, at the place the
/// vehicle served (to the centimetre of 1e-7 degrees), with the unstated
/// accuracy taken as 0.5 m.
#[test]
fn fixes_asked_for_as_global_position_int_are_served_once_where_the_vehicle_says() {
    let sitl = Sitl::spawn(Some(KEY), 20.0, "global.jsonl");
    let mut t = fenced_target_asking(sitl.port, Some(KEY), FixMessage::GlobalPositionInt);
    let pose = t.start().expect("start").expect("a start pose");
    assert!(lake().bounds().contains(pose.position), "{pose:?}");
    let mut got = vec![pose.position];
    for k in 0..6 {
        let s = t.step(&cmd(50.0, 1.0, k % 2 == 1)).expect("step");
        assert_eq!(s.gps.is_some(), k % 2 == 1, "step {k}");
        if let Some(g) = s.gps {
            assert_eq!(g.sigma, 0.5);
            got.push(g.position);
        }
    }
    let received = t.fixes_received();
    t.stop().expect("stop");
    let (stats, log) = sitl.finish();
    assert_eq!(t.fix_requests(), 4);
    assert_eq!((stats.fixes_served, received), (4, 4));
    let served: Vec<guidec::map::geometry::Vec2> = log
        .iter()
        .filter(|l| l.get("fix").is_some())
        .map(|l| guidec::map::geometry::Vec2::new(l["x"].as_f64().unwrap(), l["y"].as_f64().unwrap()))
        .collect();
    assert_eq!(served.len(), got.len());
    for (a, b) in served.iter().zip(&got) {
        assert!(a.dist(*b) < 0.02, "served {a:?}, received {b:?}");
    }
}
