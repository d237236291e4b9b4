//! `guidec vehicle`: the simulator (`crate::world`, the one copy of the
//! dynamics) served behind the MAVLink interface an ArduPilot Rover boat
//! offers, a software-in-the-loop boat for tests and dry runs.
//!
//! The vehicle runs in vehicle time at `speedup` × real time, one IMU sample
//! window (0.1 s, [`World::sense`]) per tick. Each tick it applies the latest
//! setpoint, streams VFR_HUD (through-water speed) and ATTITUDE (heading, yaw
//! rate), and once a second a HEARTBEAT with its Rover mode. It answers
//! COMMAND_LONG (arm/disarm, set mode, request message) with COMMAND_ACK and
//! serves a GPS_RAW_INT (or a GLOBAL_POSITION_INT, whichever a request
//! names) only when asked, counting every fix it served. It runs
//! Rover's GCS failsafe: no GCS heartbeat for 1.5 s of vehicle time while
//! GUIDED → HOLD, throttle 0, and reports it as Rover does: a STATUSTEXT
//! "GCS Failsafe", heartbeats with system status CRITICAL while it lasts,
//! and at the next GCS heartbeat "GCS Failsafe Cleared" (the mode stays
//! HOLD, status STANDBY, as for a HOLD anyone asked for). Until a ground
//! station is first heard the boat lies moored at its start (vehicle time
//! does not run), so a slow client does not find it drifted off.
//!
//! With a signing key, messages that are unsigned or signed with another key
//! are dropped by the MAVLink reader before they reach this code: they are
//! never obeyed. Everything it was commanded, and every fix it served, is a
//! JSON line in the command log (`--log`), flushed per line.

use super::link::{
    self, FAILSAFE_TIMEOUT_S, FixMessage, LinkError, MODE_GUIDED, MODE_HOLD, MODE_MANUAL, MavConn, VEHICLE_COMPONENT,
    VEHICLE_SYSTEM,
};
use crate::map::Map;
use crate::map::geo::EnuFrame;
use crate::map::geometry::Vec2;
use crate::world::{Action, Pose, THROTTLE_MAX, World, wrap_2pi};
use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, AttitudeTargetTypemask, COMMAND_ACK_DATA, COMMAND_LONG_DATA, GLOBAL_POSITION_INT_DATA,
    GPS_RAW_INT_DATA, GpsFixType, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult,
    MavSeverity, MavState, MavType, SET_ATTITUDE_TARGET_DATA, STATUSTEXT_DATA, VFR_HUD_DATA,
};
use mavlink::error::MessageReadError;
use mavlink::{MavConnection, MavHeader, SigningConfig};
use serde_json::json;
use std::fs::File;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Vehicle time per tick (one IMU sample window).
const TICK_S: f64 = 0.1;
/// Ticks per heartbeat (1 Hz).
const TICKS_PER_HEARTBEAT: u64 = 10;

/// How the vehicle is served.
#[derive(Clone, Debug)]
pub struct VehicleOptions {
    /// Vehicle time per wall-clock second (ArduPilot SITL's `--speedup`).
    pub speedup: f64,
    /// The MAVLink 2 signing key; `None` runs unsigned (`--insecure`).
    pub key: Option<[u8; 32]>,
    /// Stop after this much vehicle time (s); `None` runs until stopped.
    pub duration_s: Option<f64>,
    /// Windows of vehicle time `[from, to)` (s) in which the receiver has
    /// no lock: a fix request is answered with a GPS_RAW_INT of fix type
    /// NO_FIX and no position, as a real receiver answers under a bridge
    /// (a GLOBAL_POSITION_INT at latitude and longitude 0).
    pub gps_outages: Vec<(f64, f64)>,
    /// Fixes reported off where the boat is, as multipath or a receiver
    /// glitch reports them: the n-th fix served (counting from 1) is sent
    /// moved by the offset (m east, m north).
    pub gps_glitches: Vec<(u64, Vec2)>,
}

/// What a finished vehicle run did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleStats {
    /// GPS fixes served (each GPS_RAW_INT or GLOBAL_POSITION_INT sent with
    /// a position).
    pub fixes_served: u64,
    /// Vehicle time run (s).
    pub vehicle_time_s: f64,
    /// Commands obeyed (arm, mode, fix requests, setpoints applied).
    pub commands_obeyed: u64,
}

/// Why the vehicle could not be set up or went down.
#[derive(Debug, thiserror::Error)]
pub enum VehicleError {
    /// The link or key.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The start pose or options.
    #[error("{0}")]
    Setup(String),
    /// The log file.
    #[error("command log {path}: {why}")]
    Log {
        /// The log file.
        path: String,
        /// The OS's reason.
        why: String,
    },
    /// Receiving failed for good (a TCP peer hung up, a serial port vanished).
    #[error("link failed: {0}")]
    Io(String),
}

/// The default start pose on `map`: the first dock's berth, heading from the
/// dock toward the berth (out to open water). `None` when the map has no dock
/// with a berth.
pub fn default_start(map: &Map) -> Option<Pose> {
    let dock = map.features.iter().find(|f| f.berth.is_some())?;
    let berth = dock.berth?;
    let c = dock.shape.center();
    let d = berth - c;
    let heading = if d.x.hypot(d.y) > 1e-9 { d.y.atan2(d.x) } else { 0.0 };
    Some(Pose::new(berth.x, berth.y, heading))
}

/// The software-in-the-loop boat.
pub struct Vehicle {
    world: World,
    frame: EnuFrame,
    conn: MavConn,
    log: Option<(File, String)>,
    options: VehicleOptions,
    mode: u32,
    armed: bool,
    throttle: f64,
    heading: f64,
    last_gcs_heartbeat: Option<f64>,
    /// The GCS failsafe has triggered and no GCS heartbeat came since.
    failsafe: bool,
    moored: bool,
    ticks: u64,
    commands_obeyed: u64,
}

impl Vehicle {
    /// A vehicle on `map` at `start` with world seed `seed`, on an open link.
    pub fn new(
        map: &Map,
        start: Pose,
        seed: u64,
        mut conn: MavConn,
        options: VehicleOptions,
        log: Option<&Path>,
    ) -> Result<Vehicle, VehicleError> {
        if !(options.speedup.is_finite() && options.speedup > 0.0 && options.speedup <= 1000.0) {
            return Err(VehicleError::Setup(format!(
                "speedup {} must be a number in (0, 1000]",
                options.speedup
            )));
        }
        if let Some(&(from, to)) = options
            .gps_outages
            .iter()
            .find(|&&(from, to)| !(from.is_finite() && to.is_finite() && from >= 0.0 && from < to))
        {
            return Err(VehicleError::Setup(format!(
                "GPS outage {from}..{to} must run from a time ≥ 0 s to a later one"
            )));
        }
        if let Some(&(n, off)) = options
            .gps_glitches
            .iter()
            .find(|&&(n, off)| n == 0 || !off.is_finite() || off.x.hypot(off.y) > 10_000.0)
        {
            return Err(VehicleError::Setup(format!(
                "GPS glitch {n}@{},{} must name a fix from 1 on and an offset of at most 10 km",
                off.x, off.y
            )));
        }
        let world = World::new(map, start, seed).map_err(|e| VehicleError::Setup(e.to_string()))?;
        if let Some(key) = options.key {
            conn.setup_signing(Some(SigningConfig::new(key, 0, true, false)));
        }
        let log = match log {
            Some(p) => Some((
                File::create(p).map_err(|e| VehicleError::Log {
                    path: p.display().to_string(),
                    why: e.to_string(),
                })?,
                p.display().to_string(),
            )),
            None => None,
        };
        Ok(Vehicle {
            heading: wrap_2pi(start.heading),
            world,
            frame: map.frame(),
            conn,
            log,
            options,
            mode: MODE_MANUAL,
            armed: false,
            throttle: 0.0,
            last_gcs_heartbeat: None,
            failsafe: false,
            moored: true,
            ticks: 0,
            commands_obeyed: 0,
        })
    }

    /// GPS fixes served so far.
    pub fn fixes_served(&self) -> u64 {
        self.world.gps_fixes()
    }

    /// The simulated world (truth, for tests and logs).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Serves until `stop` is set or the configured duration has run.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<VehicleStats, VehicleError> {
        let tick = Duration::from_secs_f64(TICK_S / self.options.speedup);
        let mut next = Instant::now();
        let mut last_moored_heartbeat: Option<Instant> = None;
        while !stop.load(Ordering::Relaxed) {
            if let Some(d) = self.options.duration_s
                && self.world.time() >= d
            {
                break;
            }
            // Receive until the tick is due (commands act within one tick).
            loop {
                self.drain()?;
                let now = Instant::now();
                if now >= next {
                    break;
                }
                std::thread::sleep((next - now).min(Duration::from_micros(500)));
            }
            next += tick;
            if Instant::now() > next + tick * 20 {
                // Far behind (a loaded machine): resynchronise rather than burst.
                next = Instant::now() + tick;
            }
            if self.moored {
                // Wall-clock heartbeats while nobody listens yet.
                if last_moored_heartbeat.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
                    self.send(&self.heartbeat())?;
                    last_moored_heartbeat = Some(Instant::now());
                }
                continue;
            }
            self.tick()?;
        }
        Ok(VehicleStats {
            fixes_served: self.world.gps_fixes(),
            vehicle_time_s: self.world.time(),
            commands_obeyed: self.commands_obeyed,
        })
    }

    fn tick(&mut self) -> Result<(), VehicleError> {
        let t = self.world.time();
        if self.mode == MODE_GUIDED
            && self
                .last_gcs_heartbeat
                .is_none_or(|h| t - h > FAILSAFE_TIMEOUT_S + 1e-9)
        {
            self.mode = MODE_HOLD;
            self.throttle = 0.0;
            self.failsafe = true;
            self.log_line(json!({"t": t, "event": "failsafe", "mode": "hold", "why": "no GCS heartbeat for 1.5 s"}));
            // Tell the ground station at once, as on any mode change.
            self.send(&status_text(MavSeverity::MAV_SEVERITY_WARNING, "GCS Failsafe"))?;
            self.send(&self.heartbeat())?;
        }
        let throttle = if self.armed && self.mode == MODE_GUIDED {
            self.throttle
        } else {
            0.0
        };
        let sample = self.world.sense(Action::new(throttle, self.heading, false));
        self.ticks += 1;
        let time_boot_ms = ms(sample.t);
        self.send(&MavMessage::VFR_HUD(VFR_HUD_DATA {
            airspeed: sample.water_speed as f32,
            groundspeed: self.world.truth().ground_velocity.norm() as f32,
            heading: (link::enu_heading_to_ned_yaw(sample.heading)
                .to_degrees()
                .rem_euclid(360.0)) as i16,
            throttle: (throttle / THROTTLE_MAX * 100.0).round() as u16,
            ..VFR_HUD_DATA::DEFAULT
        }))?;
        self.send(&MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms,
            yaw: link::enu_heading_to_ned_yaw(sample.heading) as f32,
            yawspeed: link::flip_yaw_rate(sample.yaw_rate) as f32,
            ..ATTITUDE_DATA::DEFAULT
        }))?;
        if self.ticks.is_multiple_of(TICKS_PER_HEARTBEAT) {
            self.send(&self.heartbeat())?;
        }
        Ok(())
    }

    fn heartbeat(&self) -> MavMessage {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        if self.mode == MODE_GUIDED {
            base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.mode,
            mavtype: MavType::MAV_TYPE_SURFACE_BOAT,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: base,
            // as Rover's vehicle_system_status()
            system_status: if self.failsafe {
                MavState::MAV_STATE_CRITICAL
            } else if self.mode == MODE_HOLD {
                MavState::MAV_STATE_STANDBY
            } else {
                MavState::MAV_STATE_ACTIVE
            },
            ..HEARTBEAT_DATA::DEFAULT
        })
    }

    fn send(&self, msg: &MavMessage) -> Result<(), VehicleError> {
        let header = MavHeader {
            system_id: u32::from(VEHICLE_SYSTEM),
            component_id: VEHICLE_COMPONENT,
            sequence: 0,
        };
        // A send that fails (no peer yet, a full socket buffer) is a lost
        // packet, as on a radio: the protocol is built to survive it.
        let _ = self.conn.send(&header, msg);
        Ok(())
    }

    fn drain(&mut self) -> Result<(), VehicleError> {
        // Bounded, so a flood cannot starve the simulation.
        for _ in 0..256 {
            match self.conn.try_recv() {
                Ok((h, msg)) => self.handle(h, msg)?,
                Err(MessageReadError::Io(e)) => {
                    return match e.kind() {
                        std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                        | std::io::ErrorKind::ConnectionRefused
                        | std::io::ErrorKind::ConnectionReset => Ok(()),
                        _ => Err(VehicleError::Io(e.to_string())),
                    };
                }
                // A frame with a valid CRC the dialect cannot decode: skip it.
                Err(MessageReadError::Parse(_)) => {}
            }
        }
        Ok(())
    }

    fn handle(&mut self, header: MavHeader, msg: MavMessage) -> Result<(), VehicleError> {
        if header.system_id == u32::from(VEHICLE_SYSTEM) {
            return Ok(());
        }
        let t = self.world.time();
        match msg {
            MavMessage::HEARTBEAT(hb) if hb.mavtype == MavType::MAV_TYPE_GCS => {
                self.last_gcs_heartbeat = Some(t);
                if self.failsafe {
                    self.failsafe = false;
                    self.log_line(json!({"t": t, "event": "failsafe_cleared"}));
                    self.send(&status_text(MavSeverity::MAV_SEVERITY_INFO, "GCS Failsafe Cleared"))?;
                }
                if self.moored {
                    self.moored = false;
                    self.log_line(json!({"t": t, "event": "gcs", "system": header.system_id}));
                }
            }
            MavMessage::COMMAND_LONG(c) if targets_me(c.target_system) => self.command(&c)?,
            MavMessage::SET_ATTITUDE_TARGET(s) if targets_me(s.target_system) => self.setpoint(&s),
            _ => {}
        }
        Ok(())
    }

    fn command(&mut self, c: &COMMAND_LONG_DATA) -> Result<(), VehicleError> {
        let t = self.world.time();
        let result = match c.command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                self.armed = c.param1 >= 0.5;
                self.log_line(json!({"t": t, "command": "arm", "armed": self.armed}));
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let custom = c.param2;
                let mode = [MODE_MANUAL, MODE_HOLD, MODE_GUIDED]
                    .into_iter()
                    .find(|m| (*m as f32 - custom).abs() < 0.01);
                match mode {
                    Some(m) => {
                        self.mode = m;
                        if m != MODE_GUIDED {
                            self.throttle = 0.0;
                        }
                        self.log_line(json!({"t": t, "command": "mode", "mode": mode_name(m)}));
                        self.send(&self.heartbeat())?;
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    None => {
                        self.log_line(json!({"t": t, "command": "mode", "refused": custom}));
                        MavResult::MAV_RESULT_DENIED
                    }
                }
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE
                if let Some(m) = FixMessage::of_id(c.param1.round() as u32)
                    && (c.param1 - m.id() as f32).abs() < 0.01 =>
            {
                self.serve_fix(m)?;
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => MavResult::MAV_RESULT_DENIED,
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        if result == MavResult::MAV_RESULT_ACCEPTED {
            self.commands_obeyed += 1;
        }
        self.send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: c.command,
            result,
            ..COMMAND_ACK_DATA::DEFAULT
        }))
    }

    /// Answers a fix request as `message`. In an outage a GPS_RAW_INT says
    /// NO_FIX and a GLOBAL_POSITION_INT says latitude and longitude 0, as
    /// ArduPilot's does without a position.
    fn serve_fix(&mut self, message: FixMessage) -> Result<(), VehicleError> {
        let t = self.world.time();
        if self
            .options
            .gps_outages
            .iter()
            .any(|&(from, to)| (from..to).contains(&t))
        {
            self.log_line(json!({"t": t, "no_fix": "outage"}));
            if message == FixMessage::GlobalPositionInt {
                return self.send(&MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ms(t),
                    ..GLOBAL_POSITION_INT_DATA::DEFAULT
                }));
            }
            return self.send(&MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                time_usec: (t * 1e6).round() as u64,
                eph: u16::MAX,
                epv: u16::MAX,
                cog: u16::MAX,
                fix_type: GpsFixType::GPS_FIX_TYPE_NO_FIX,
                ..GPS_RAW_INT_DATA::DEFAULT
            }));
        }
        let mut fix = self.world.gps_fix();
        let n = self.world.gps_fixes();
        match self.options.gps_glitches.iter().find(|(k, _)| *k == n) {
            Some(&(_, off)) => {
                fix.position = fix.position + off;
                self.log_line(json!({"t": fix.t, "fix": n, "x": fix.position.x, "y": fix.position.y, "sigma": fix.sigma, "glitch": [off.x, off.y]}));
            }
            None => self
                .log_line(json!({"t": fix.t, "fix": n, "x": fix.position.x, "y": fix.position.y, "sigma": fix.sigma})),
        }
        let (lat, lon) = link::enu_to_e7(&self.frame, fix.position);
        // A fix sent before the answer to the next request is counted served.
        if message == FixMessage::GlobalPositionInt {
            let v = self.world.truth().ground_velocity;
            return self.send(&MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms: ms(fix.t),
                lat,
                lon,
                // NED cm/s
                vx: (v.y * 100.0).round() as i16,
                vy: (v.x * 100.0).round() as i16,
                hdg: (link::enu_heading_to_ned_yaw(self.world.truth().pose.heading)
                    .to_degrees()
                    .rem_euclid(360.0)
                    * 100.0)
                    .round() as u16,
                ..GLOBAL_POSITION_INT_DATA::DEFAULT
            }));
        }
        self.send(&MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
            time_usec: (fix.t * 1e6).round() as u64,
            lat,
            lon,
            eph: 100,
            epv: u16::MAX,
            vel: (self.world.truth().ground_velocity.norm() * 100.0).round() as u16,
            cog: u16::MAX,
            fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
            satellites_visible: 12,
            h_acc: (fix.sigma * 1000.0).round() as u32,
            ..GPS_RAW_INT_DATA::DEFAULT
        }))
    }

    fn setpoint(&mut self, s: &SET_ATTITUDE_TARGET_DATA) {
        let t = self.world.time();
        let obeyed = self.armed && self.mode == MODE_GUIDED;
        let heading = if s
            .type_mask
            .contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
        {
            None
        } else {
            link::yaw_from_quaternion(s.q).map(link::ned_yaw_to_enu_heading)
        };
        let throttle = if s
            .type_mask
            .contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE)
            || !s.thrust.is_finite()
        {
            None
        } else {
            Some(f64::from(s.thrust).clamp(0.0, 1.0) * THROTTLE_MAX)
        };
        if obeyed {
            if let Some(h) = heading {
                self.heading = wrap_2pi(h);
            }
            if let Some(th) = throttle {
                self.throttle = th;
            }
            self.commands_obeyed += 1;
        }
        self.log_line(json!({
            "t": t,
            "command": "setpoint",
            "throttle": throttle,
            "heading": heading,
            "obeyed": obeyed,
        }));
    }

    fn log_line(&mut self, v: serde_json::Value) {
        if let Some((f, _)) = &mut self.log {
            // A log that cannot be written must not stop the boat.
            let _ = writeln!(f, "{v}").and_then(|()| f.flush());
        }
    }
}

/// A STATUSTEXT of one chunk.
fn status_text(severity: MavSeverity, text: &str) -> MavMessage {
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: text.into(),
        ..STATUSTEXT_DATA::DEFAULT
    })
}

fn targets_me(system: u8) -> bool {
    system == 0 || system == VEHICLE_SYSTEM
}

fn ms(t: f64) -> u32 {
    (t * 1000.0).round().clamp(0.0, f64::from(u32::MAX)) as u32
}

/// The Rover mode's name, as the log writes it (`manual`, `hold`,
/// `guided`: the modes the vehicle takes).
pub fn mode_name(m: u32) -> String {
    link::rover_mode_name(m).to_ascii_lowercase()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_start_is_the_berth_facing_open_water() {
        let map = Map::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/lake")).expect("the lake map loads");
        let p = default_start(&map).expect("the lake has a dock with a berth");
        assert_eq!((p.position.x, p.position.y), (40.0, 20.5));
        // The dock lies south of its berth: the boat faces north.
        assert!((p.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert!(map.is_navigable(p.position));
    }
}
