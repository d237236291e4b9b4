//! `--target asv`: a boat (or `guidec vehicle`) over MAVLink 2, driven the
//! way a ground station drives ArduPilot Rover in GUIDED mode.
//!
//! `start` connects, waits for the vehicle's HEARTBEAT, arms it
//! (MAV_CMD_COMPONENT_ARM_DISARM), puts it in GUIDED (MAV_CMD_DO_SET_MODE,
//! custom mode 15) and takes one exact fix for the start pose. Each `step`
//! sends the heading + throttle setpoint as SET_ATTITUDE_TARGET (NED yaw in
//! the quaternion, thrust = throttle / 85, body rates ignored) and collects
//! the ATTITUDE / VFR_HUD stream until one second of the vehicle's own clock
//! (ATTITUDE.time_boot_ms) has passed; when the action asks for an exact fix
//! it then sends MAV_CMD_REQUEST_MESSAGE(GPS_RAW_INT) and waits for the one
//! GPS_RAW_INT that answers it, retrying a bounded number of times
//! ([`AsvOptions::fix_message`] asks for GLOBAL_POSITION_INT, the
//! autopilot's fused position, instead). The stream never carries a
//! position: a fix is a round trip that really costs.
//!
//! **Fix quality.** An answer is an exact fix only if the receiver has a
//! position (fix type 2-D or better; for GLOBAL_POSITION_INT, which has no
//! fix type, anything but latitude and longitude 0, what ArduPilot sends
//! without a position), the position is on the Earth, and it
//! lies within [`AsvOptions::fix_area`] (the map's box plus
//! [`FIX_MARGIN_M`] when `guidec run` drives it). Anything else is a
//! [`FixRefused`] in the step's [`Sensed`], as is a COMMAND_ACK refusing the
//! request, and the request is retried as if no answer had come: a receiver
//! without lock, or one that glitches to (0, 0), never moves the estimate.
//!
//! **Time.** Samples are timed by the vehicle (time_boot_ms), so a step is
//! one second of vehicle time however fast the vehicle runs; lost samples
//! widen the next sample's `dt`. Link health is judged in wall time: 1.5 s
//! without any message is [`LinkState::Lost`], and the abort timeout
//! (default 10 s) ends the run with [`TargetError::LinkLost`].
//!
//! **Heartbeats and failsafe.** The ground station sends its HEARTBEAT at
//! every decision and again every 0.5 s of vehicle or wall time, whichever
//! comes first, repeating the setpoint with it. When the vehicle reports a
//! HOLD that is its failsafe's, the target sends a heartbeat and puts it
//! back in GUIDED once the link is back (again after 0.3 s of wall or 0.5 s
//! of vehicle time, whichever comes first), and reports the step's mode as
//! [`VehicleMode::Hold`]. A HOLD is the failsafe's when Rover says so — a
//! heartbeat with system status CRITICAL (`failsafe.triggered`), or a
//! STATUSTEXT naming a failsafe ("GCS Failsafe", "GCS Failsafe Cleared") —
//! or when the vehicle's clock jumped by more than the failsafe timeout
//! (none of our heartbeats got through either); the evidence holds until a
//! heartbeat says GUIDED again. Such a jump is reported as HOLD too, but
//! GUIDED is asked back only once a heartbeat says HOLD: in the gap someone
//! else may have taken the vehicle.
//!
//! **Take-over.** Any other mode, a HOLD with no failsafe behind it (a
//! pilot's or another station's pause: Rover's heartbeat says STANDBY, not
//! CRITICAL, and no failsafe text came), or a disarmed vehicle, in
//! [`OVERRIDE_BEATS`] heartbeats in a row is someone else's decision (a
//! pilot's RC switch, another ground station, the vehicle's battery
//! failsafe going to RTL): the step is a [`TargetError::Override`] naming
//! the mode, and from then on the target sends no setpoint, no mode change
//! and no HOLD at the stop. When the evidence is missing though the HOLD
//! was a failsafe's (a failsafe that triggered and cleared between two of
//! the vehicle's 1 Hz heartbeats, its text lost), the run ends with the
//! boat held: the error is on the side of not taking a vehicle back from
//! whoever paused it.

use super::link::{
    self, FixMessage, GCS_COMPONENT, GCS_SYSTEM, LinkAddress, MODE_GUIDED, MODE_HOLD, MavConn, VEHICLE_COMPONENT,
    VEHICLE_SYSTEM,
};
use super::target::{Command, FixRefused, LinkState, Refusals, Sensed, Target, TargetError, VehicleMode};
use crate::map::geo::EnuFrame;
use crate::map::geometry::Aabb;
use crate::world::sensors::{GpsFix, ImuSample};
use crate::world::{Action, Pose, THROTTLE_MAX, wrap_2pi};
use ::mavlink::dialects::ardupilotmega::{
    AttitudeTargetTypemask, COMMAND_LONG_DATA, GLOBAL_POSITION_INT_DATA, GPS_RAW_INT_DATA, GpsFixType, HEARTBEAT_DATA,
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult, MavState, MavType, SET_ATTITUDE_TARGET_DATA,
};
use ::mavlink::error::MessageReadError;
use ::mavlink::{MavConnection, MavHeader, SigningConfig};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Wall time without any message after which the link counts as lost.
pub const LINK_LOST_S: f64 = 1.5;
/// The nominal sample period of the vehicle's stream (ms).
const SAMPLE_MS: u32 = 100;
/// The ground station's heartbeat period, in vehicle and in wall time (ms).
const HEARTBEAT_MS: u32 = 500;
/// COMMAND_ACKs kept for [`AsvTarget::command`] to look through.
const MAX_ACKS: usize = 32;
/// How far outside the map a fix may lie before it is refused (m).
pub const FIX_MARGIN_M: f64 = 1000.0;
/// The stated accuracy assumed for a fix that states none (m), the
/// simulator's receiver noise.
const UNSTATED_SIGMA_M: f64 = 0.5;

/// How to reach and drive the vehicle.
#[derive(Clone, Debug)]
pub struct AsvOptions {
    /// Where the vehicle is.
    pub link: LinkAddress,
    /// The MAVLink 2 signing key; `None` only with `--insecure`.
    pub key: Option<[u8; 32]>,
    /// The map's frame (ENU ↔ WGS-84).
    pub frame: EnuFrame,
    /// How long `start` waits for the vehicle's first heartbeat.
    pub start_timeout: Duration,
    /// Wall time without any message after which a step fails with
    /// [`TargetError::LinkLost`].
    pub abort_timeout: Duration,
    /// Extra fix requests within a step when an answer does not come.
    pub fix_retries: u32,
    /// Where a fix may lie: the map's box, and how far outside it (m). A
    /// fix beyond that is refused ([`FixRefused::OffMap`]); `None` takes
    /// any position on the Earth.
    pub fix_area: Option<(Aabb, f64)>,
    /// The message a fix is asked for as (default GPS_RAW_INT).
    pub fix_message: FixMessage,
}

impl AsvOptions {
    /// Defaults: 10 s to find the vehicle, 10 s abort timeout, 3 retries,
    /// any fix on the Earth.
    pub fn new(link: LinkAddress, key: Option<[u8; 32]>, frame: EnuFrame) -> AsvOptions {
        AsvOptions {
            link,
            key,
            frame,
            start_timeout: Duration::from_secs(10),
            abort_timeout: Duration::from_secs(10),
            fix_retries: 3,
            fix_area: None,
            fix_message: FixMessage::GpsRawInt,
        }
    }
}

/// One sample of the stream as it arrived.
#[derive(Clone, Copy, Debug)]
struct RawSample {
    t_ms: u32,
    heading: f64,
    yaw_rate: f64,
    water_speed: f64,
}

/// The ground-station side of the MAVLink link.
pub struct AsvTarget {
    options: AsvOptions,
    conn: Option<MavConn>,
    /// The vehicle's last reported Rover mode.
    mode: Option<u32>,
    hold_seen: bool,
    /// The vehicle said (or its clock showed) that a failsafe put it in
    /// HOLD, since it last said GUIDED: a HOLD now is undone, not a
    /// take-over.
    failsafe_hold: bool,
    /// Samples received and not yet handed out, in time order.
    pending: VecDeque<RawSample>,
    last_sample_ms: Option<u32>,
    speed: f64,
    heading: Option<f64>,
    /// Vehicle time at the end of the last step (ms), and at the start.
    step_end_ms: u32,
    t0_ms: u32,
    last_heard: Instant,
    max_silence: f64,
    last_hb_wall: Option<Instant>,
    last_hb_ms: u32,
    setpoint: Option<(f32, f32)>,
    /// When GUIDED was last asked back (wall time, vehicle time in ms).
    restore_sent: Option<(Instant, u32)>,
    acks: Vec<(MavCmd, MavResult)>,
    want_fix: bool,
    fix: Option<GpsFix>,
    /// Answers refused since the last step began.
    refused: Refusals,
    fix_requests: u64,
    fixes_received: u64,
    last_heading_sp: f64,
    /// Between a successful start and the stop: the target has the vehicle.
    driving: bool,
    /// Heartbeats in a row, while driving, of a vehicle disarmed or in a
    /// mode other than GUIDED and HOLD, and the last of them (mode, armed).
    foreign_beats: u32,
    foreign: Option<(u32, bool)>,
    /// Why the target let go of the vehicle, once someone else took it.
    overridden: Option<String>,
}

/// Heartbeats in a row that show the vehicle disarmed or in another mode
/// before the target counts it as taken over (one may be stale, sent
/// before a mode change it then acked).
pub const OVERRIDE_BEATS: u32 = 2;

impl AsvTarget {
    /// A target that will connect on [`Target::start`].
    pub fn new(options: AsvOptions) -> AsvTarget {
        AsvTarget {
            options,
            conn: None,
            mode: None,
            hold_seen: false,
            failsafe_hold: false,
            pending: VecDeque::new(),
            last_sample_ms: None,
            speed: 0.0,
            heading: None,
            step_end_ms: 0,
            t0_ms: 0,
            last_heard: Instant::now(),
            max_silence: 0.0,
            last_hb_wall: None,
            last_hb_ms: 0,
            setpoint: None,
            restore_sent: None,
            acks: Vec::new(),
            want_fix: false,
            fix: None,
            refused: Refusals::default(),
            fix_requests: 0,
            fixes_received: 0,
            last_heading_sp: 0.0,
            driving: false,
            foreign_beats: 0,
            foreign: None,
            overridden: None,
        }
    }

    /// Why the target let go of the vehicle mid-run (a pilot or another
    /// ground station took it over), if it did.
    pub fn overridden(&self) -> Option<&str> {
        self.overridden.as_deref()
    }

    /// Fix requests sent (MAV_CMD_REQUEST_MESSAGE for GPS_RAW_INT), the
    /// start fix and retries included.
    pub fn fix_requests(&self) -> u64 {
        self.fix_requests
    }

    /// Fixes received and used (the start fix included).
    pub fn fixes_received(&self) -> u64 {
        self.fixes_received
    }

    /// The vehicle's last reported mode.
    pub fn mode(&self) -> VehicleMode {
        match self.mode {
            Some(MODE_GUIDED) => VehicleMode::Guided,
            Some(MODE_HOLD) => VehicleMode::Hold,
            _ => VehicleMode::Other,
        }
    }

    fn conn(&self) -> Result<&MavConn, TargetError> {
        self.conn
            .as_ref()
            .ok_or_else(|| TargetError::Io("the target was not started".into()))
    }

    fn send(&self, msg: &MavMessage) -> Result<(), TargetError> {
        let header = MavHeader {
            system_id: u32::from(GCS_SYSTEM),
            component_id: GCS_COMPONENT,
            sequence: 0,
        };
        match self.conn()?.send(&header, msg) {
            Ok(_) => Ok(()),
            // A datagram that could not go out is a lost packet; the link
            // health check notices if nothing gets through.
            Err(::mavlink::error::MessageWriteError::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::ConnectionRefused
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                Ok(())
            }
            Err(e) => Err(TargetError::Io(format!("cannot send {}: {e}", msg_name(msg)))),
        }
    }

    fn heartbeat(&mut self) -> Result<(), TargetError> {
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            ..HEARTBEAT_DATA::DEFAULT
        }))?;
        self.last_hb_wall = Some(Instant::now());
        self.last_hb_ms = self.last_sample_ms.unwrap_or(0);
        Ok(())
    }

    fn send_setpoint(&self) -> Result<(), TargetError> {
        let Some((yaw, thrust)) = self.setpoint else {
            return Ok(());
        };
        self.send(&MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: self.last_sample_ms.unwrap_or(0),
            q: link::quaternion_from_yaw(f64::from(yaw)),
            thrust,
            target_system: VEHICLE_SYSTEM,
            target_component: VEHICLE_COMPONENT,
            type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
            ..SET_ATTITUDE_TARGET_DATA::DEFAULT
        }))
    }

    fn command_long(&self, command: MavCmd, p1: f32, p2: f32, confirmation: u8) -> Result<(), TargetError> {
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            command,
            target_system: VEHICLE_SYSTEM,
            target_component: VEHICLE_COMPONENT,
            confirmation,
            ..COMMAND_LONG_DATA::DEFAULT
        }))
    }

    /// Sends a command and waits for its COMMAND_ACK, retrying.
    fn command(
        &mut self,
        command: MavCmd,
        p1: f32,
        p2: f32,
        tries: u8,
        wait: Duration,
    ) -> Result<MavResult, TargetError> {
        for attempt in 0..tries {
            self.acks.clear();
            self.command_long(command, p1, p2, attempt)?;
            let until = Instant::now() + wait;
            while Instant::now() < until {
                self.pump(Duration::from_millis(10))?;
                if let Some((_, r)) = self.acks.iter().find(|(c, _)| *c == command) {
                    return Ok(*r);
                }
            }
        }
        Err(TargetError::Io(format!(
            "no COMMAND_ACK for {command:?} after {tries} tries"
        )))
    }

    fn request_fix(&mut self) -> Result<(), TargetError> {
        self.want_fix = true;
        self.fix = None;
        self.fix_requests += 1;
        let id = self.options.fix_message.id();
        self.command_long(MavCmd::MAV_CMD_REQUEST_MESSAGE, id as f32, 0.0, 0)
    }

    /// Waits for the fix asked for, retrying; `None` when none came.
    fn await_fix(&mut self) -> Result<Option<GpsFix>, TargetError> {
        self.request_fix()?;
        let mut tries = 0;
        loop {
            let started = Instant::now();
            let from_ms = self.last_sample_ms.unwrap_or(0);
            while self.fix.is_none() {
                self.pump(Duration::from_millis(5))?;
                self.check_abort()?;
                // The answer is due within a few samples of vehicle time, or
                // half a second of wall time when the stream is not flowing.
                let waited_ms = self.last_sample_ms.unwrap_or(0).saturating_sub(from_ms);
                if waited_ms >= 3 * SAMPLE_MS || started.elapsed() >= Duration::from_millis(500) {
                    break;
                }
            }
            if let Some(f) = self.fix.take() {
                self.want_fix = false;
                return Ok(Some(f));
            }
            if tries >= self.options.fix_retries {
                self.want_fix = false;
                return Ok(None);
            }
            tries += 1;
            self.request_fix()?;
        }
    }

    fn check_abort(&mut self) -> Result<(), TargetError> {
        if let Some(why) = &self.overridden {
            return Err(TargetError::Override(why.clone()));
        }
        if self.driving
            && self.foreign_beats >= OVERRIDE_BEATS
            && let Some((mode, armed)) = self.foreign
        {
            // Someone else has the vehicle: stop sending it anything, and
            // do not take it back (no GUIDED restore, no HOLD at the stop).
            let why = if armed && mode == MODE_HOLD {
                "the vehicle was put in HOLD, and no failsafe did it: a pilot or another ground station paused it"
                    .to_string()
            } else if armed {
                format!(
                    "the vehicle is in {} (not GUIDED): a pilot or another ground station took it over",
                    link::rover_mode_name(mode)
                )
            } else {
                format!(
                    "the vehicle disarmed (in {}): a pilot, another ground station or its own safety did it",
                    link::rover_mode_name(mode)
                )
            };
            self.setpoint = None;
            self.driving = false;
            self.overridden = Some(why.clone());
            return Err(TargetError::Override(why));
        }
        let silence = self.last_heard.elapsed().as_secs_f64();
        self.max_silence = self.max_silence.max(silence);
        if silence >= self.options.abort_timeout.as_secs_f64() {
            return Err(TargetError::LinkLost(format!(
                "nothing heard from the vehicle for {silence:.1} s (abort timeout {:.1} s)",
                self.options.abort_timeout.as_secs_f64()
            )));
        }
        Ok(())
    }

    /// Receives for up to `wait` (returning early once something arrived),
    /// keeping the heartbeat and setpoint going and GUIDED restored.
    fn pump(&mut self, wait: Duration) -> Result<(), TargetError> {
        let until = Instant::now() + wait;
        loop {
            let mut got = false;
            for _ in 0..512 {
                let r = self.conn()?.try_recv();
                match r {
                    Ok((h, msg)) => {
                        got = true;
                        self.handle(h, msg);
                    }
                    Err(MessageReadError::Io(e)) => match e.kind() {
                        std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                        | std::io::ErrorKind::ConnectionRefused => break,
                        _ => return Err(TargetError::LinkLost(format!("the link failed: {e}"))),
                    },
                    Err(MessageReadError::Parse(_)) => {}
                }
            }
            let vehicle_due = self
                .last_sample_ms
                .is_some_and(|t| t.saturating_sub(self.last_hb_ms) >= HEARTBEAT_MS);
            let wall_due = self
                .last_hb_wall
                .is_none_or(|w| w.elapsed() >= Duration::from_millis(u64::from(HEARTBEAT_MS)));
            if vehicle_due || wall_due {
                self.heartbeat()?;
                self.send_setpoint()?;
            }
            self.restore_guided()?;
            if got || Instant::now() >= until {
                return Ok(());
            }
            std::thread::sleep(Duration::from_micros(300));
        }
    }

    fn restore_guided(&mut self) -> Result<(), TargetError> {
        let link_up = self.last_heard.elapsed().as_secs_f64() < LINK_LOST_S;
        if self.mode == Some(MODE_HOLD)
            && self.failsafe_hold
            && self.setpoint.is_some()
            && link_up
            && self.restore_sent.is_none_or(|(wall, ms)| {
                // Again after 0.3 s of wall time or 0.5 s of the vehicle's,
                // whichever comes first (a fast vehicle must not wait long).
                wall.elapsed() >= Duration::from_millis(300)
                    || self.last_sample_ms.unwrap_or(0).saturating_sub(ms) >= 500
            })
        {
            // A heartbeat first: the mode change must not meet a failsafe
            // that still sees the ground station as gone.
            self.heartbeat()?;
            self.command_long(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, MODE_GUIDED as f32, 0)?;
            self.restore_sent = Some((Instant::now(), self.last_sample_ms.unwrap_or(0)));
        }
        Ok(())
    }

    fn handle(&mut self, header: MavHeader, msg: MavMessage) {
        if header.system_id != u32::from(VEHICLE_SYSTEM) {
            return;
        }
        self.last_heard = Instant::now();
        match msg {
            MavMessage::HEARTBEAT(hb) if hb.mavtype != MavType::MAV_TYPE_GCS => {
                self.mode = Some(hb.custom_mode);
                if hb.custom_mode == MODE_GUIDED {
                    self.failsafe_hold = false;
                } else if hb.system_status == MavState::MAV_STATE_CRITICAL {
                    // Rover's status while `failsafe.triggered` is set
                    self.failsafe_hold = true;
                }
                if hb.custom_mode == MODE_HOLD {
                    self.hold_seen = true;
                }
                let armed = hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                if self.driving {
                    let ours = hb.custom_mode == MODE_GUIDED || (hb.custom_mode == MODE_HOLD && self.failsafe_hold);
                    if armed && ours {
                        self.foreign_beats = 0;
                    } else {
                        self.foreign_beats += 1;
                        self.foreign = Some((hb.custom_mode, armed));
                    }
                }
            }
            // Rover's "<kind> Failsafe" when one triggers, "<kind> Failsafe
            // Cleared" when it ends; either says the HOLD is a failsafe's.
            MavMessage::STATUSTEXT(t)
                if t.text
                    .to_str()
                    .is_ok_and(|s| s.to_ascii_lowercase().contains("failsafe")) =>
            {
                self.failsafe_hold = true;
            }
            MavMessage::VFR_HUD(v) if v.airspeed.is_finite() => self.speed = f64::from(v.airspeed),
            MavMessage::ATTITUDE(a) => {
                // Stale (reordered) or duplicated samples are dropped: the
                // stream is ordered by the vehicle's clock.
                if self.last_sample_ms.is_some_and(|t| a.time_boot_ms <= t)
                    || !a.yaw.is_finite()
                    || !a.yawspeed.is_finite()
                {
                    return;
                }
                // A gap in the vehicle's clock longer than its failsafe timeout
                // means our heartbeats did not get through either: it is in
                // HOLD, or about to say so, and the step reports it. GUIDED
                // is restored once a heartbeat says HOLD, never on the guess:
                // in the gap someone else may have taken the vehicle (a
                // pilot's MANUAL), and a restore would take it back.
                if self
                    .last_sample_ms
                    .is_some_and(|t| f64::from(a.time_boot_ms.saturating_sub(t)) / 1000.0 > link::FAILSAFE_TIMEOUT_S)
                    && self.setpoint.is_some()
                {
                    self.hold_seen = true;
                    self.failsafe_hold = true;
                }
                let heading = link::ned_yaw_to_enu_heading(f64::from(a.yaw));
                self.heading = Some(heading);
                self.last_sample_ms = Some(a.time_boot_ms);
                self.pending.push_back(RawSample {
                    t_ms: a.time_boot_ms,
                    heading,
                    yaw_rate: link::flip_yaw_rate(f64::from(a.yawspeed)),
                    water_speed: self.speed,
                });
            }
            MavMessage::GPS_RAW_INT(g)
                if self.want_fix && self.fix.is_none() && self.options.fix_message == FixMessage::GpsRawInt =>
            {
                let judged = self.judge_fix(&g);
                self.take_fix(judged);
            }
            MavMessage::GLOBAL_POSITION_INT(g)
                if self.want_fix && self.fix.is_none() && self.options.fix_message == FixMessage::GlobalPositionInt =>
            {
                let judged = self.judge_global(&g);
                self.take_fix(judged);
            }
            MavMessage::COMMAND_ACK(a) => {
                if a.command == MavCmd::MAV_CMD_REQUEST_MESSAGE
                    && self.want_fix
                    && self.fix.is_none()
                    && !matches!(
                        a.result,
                        MavResult::MAV_RESULT_ACCEPTED | MavResult::MAV_RESULT_IN_PROGRESS
                    )
                {
                    self.refused.push(FixRefused::Denied {
                        result: format!("{:?}", a.result),
                    });
                }
                // Only `command` waits for acks, and it clears them first; a
                // vehicle acking on and on between its calls costs no memory.
                if self.acks.len() >= MAX_ACKS {
                    self.acks.remove(0);
                }
                self.acks.push((a.command, a.result));
            }
            _ => {}
        }
    }

    /// The answer to a fix request: the fix, or one more refusal.
    fn take_fix(&mut self, judged: Result<GpsFix, FixRefused>) {
        match judged {
            Ok(fix) => {
                self.fixes_received += 1;
                self.fix = Some(fix);
            }
            Err(why) => self.refused.push(why),
        }
    }

    /// A GPS_RAW_INT as an exact fix, or why it cannot be one: no position
    /// (fix type below 2-D), or a place [`AsvTarget::judge_place`] refuses.
    fn judge_fix(&self, g: &GPS_RAW_INT_DATA) -> Result<GpsFix, FixRefused> {
        if matches!(
            g.fix_type,
            GpsFixType::GPS_FIX_TYPE_NO_GPS | GpsFixType::GPS_FIX_TYPE_NO_FIX
        ) {
            return Err(FixRefused::NoPosition {
                fix_type: format!("{:?}", g.fix_type),
            });
        }
        let position = self.judge_place(g.lat, g.lon)?;
        // Stated accuracy: h_acc (mm, MAVLink 2 only; 0 = none), else HDOP ×
        // a typical 1 m UERE (eph in cm; UINT16_MAX = unknown).
        let sigma = if g.h_acc > 0 && g.h_acc != u32::MAX {
            f64::from(g.h_acc) / 1000.0
        } else if g.eph > 0 && g.eph != u16::MAX {
            (f64::from(g.eph) / 100.0).max(0.5)
        } else {
            UNSTATED_SIGMA_M
        };
        Ok(GpsFix {
            t: self.rel(g.time_usec as f64 / 1e6),
            position,
            sigma,
        })
    }

    /// A GLOBAL_POSITION_INT as an exact fix: it has no fix type, and
    /// ArduPilot sends latitude and longitude 0 while it has no position,
    /// so (0, 0) is no position; it states no accuracy.
    fn judge_global(&self, g: &GLOBAL_POSITION_INT_DATA) -> Result<GpsFix, FixRefused> {
        if g.lat == 0 && g.lon == 0 {
            return Err(FixRefused::NoPosition {
                fix_type: "GLOBAL_POSITION_INT at latitude 0, longitude 0".into(),
            });
        }
        let position = self.judge_place(g.lat, g.lon)?;
        Ok(GpsFix {
            t: self.rel(f64::from(g.time_boot_ms) / 1000.0),
            position,
            sigma: UNSTATED_SIGMA_M,
        })
    }

    /// A latitude and longitude (1e-7 degrees) in the map's frame, or why
    /// it is no fix: off the Earth, or farther off the map than
    /// [`AsvOptions::fix_area`] allows.
    fn judge_place(&self, lat: i32, lon: i32) -> Result<crate::map::geometry::Vec2, FixRefused> {
        let (lat_deg, lon_deg) = (f64::from(lat) * 1e-7, f64::from(lon) * 1e-7);
        if lat_deg.abs() > 90.0 || lon_deg.abs() > 180.0 {
            return Err(FixRefused::NotOnEarth { lat_deg, lon_deg });
        }
        let position = link::e7_to_enu(&self.options.frame, lat, lon);
        if let Some((area, margin_m)) = self.options.fix_area {
            let distance_m = area.distance_to(position);
            // NaN on either side refuses too.
            if !matches!(
                distance_m.partial_cmp(&margin_m),
                Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
            ) {
                return Err(FixRefused::OffMap { distance_m, margin_m });
            }
        } else if !position.is_finite() {
            return Err(FixRefused::NotOnEarth { lat_deg, lon_deg });
        }
        Ok(position)
    }

    fn rel(&self, t_s: f64) -> f64 {
        t_s - f64::from(self.t0_ms) / 1000.0
    }
}

impl Target for AsvTarget {
    fn name(&self) -> &'static str {
        "asv"
    }

    fn start(&mut self) -> Result<Option<Pose>, TargetError> {
        // Whatever goes wrong before the first step is a failure to start.
        self.start_inner().map(Some).map_err(|e| match e {
            TargetError::Start(s) => TargetError::Start(s),
            other => TargetError::Start(other.to_string()),
        })
    }

    fn step(&mut self, cmd: &Command) -> Result<Sensed, TargetError> {
        self.step_inner(cmd)
    }

    fn stop(&mut self) -> Result<(), TargetError> {
        self.stop_inner()
    }
}

impl AsvTarget {
    fn start_inner(&mut self) -> Result<Pose, TargetError> {
        let mut conn = self
            .options
            .link
            .open()
            .map_err(|e| TargetError::Start(e.to_string()))?;
        if let Some(key) = self.options.key {
            conn.setup_signing(Some(SigningConfig::new(key, 1, true, false)));
        }
        self.conn = Some(conn);
        let started = Instant::now();
        self.last_heard = Instant::now();
        while self.mode.is_none() {
            self.pump(Duration::from_millis(20))?;
            if started.elapsed() >= self.options.start_timeout {
                return Err(TargetError::Start(format!(
                    "no heartbeat from a vehicle on {} within {:.1} s{}",
                    self.options.link,
                    self.options.start_timeout.as_secs_f64(),
                    if self.options.key.is_some() {
                        " (is it running with the same signing key?)"
                    } else {
                        ""
                    }
                )));
            }
        }
        let wait = Duration::from_millis(300);
        let start_err = |what: &str, r: Result<MavResult, TargetError>| match r {
            Ok(MavResult::MAV_RESULT_ACCEPTED) => Ok(()),
            Ok(other) => Err(TargetError::Start(format!("the vehicle refused {what}: {other:?}"))),
            Err(e) => Err(TargetError::Start(format!("{what}: {e}"))),
        };
        let r = self.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 10, wait);
        start_err("to arm", r)?;
        let r = self.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, MODE_GUIDED as f32, 10, wait);
        start_err("GUIDED mode", r)?;
        self.mode = Some(MODE_GUIDED);
        self.hold_seen = false;
        self.failsafe_hold = false;
        // One exact fix and a heading for the start pose.
        self.refused.clear();
        let mut fix = None;
        for _ in 0..3 {
            fix = self.await_fix()?;
            if fix.is_some() {
                break;
            }
        }
        let Some(fix) = fix else {
            return Err(TargetError::Start(match self.refused.last() {
                Some(why) => format!(
                    "no usable GPS fix for the start pose: {} answer(s) refused, the last because {why}",
                    self.refused.total()
                ),
                None => "the vehicle answered no request for a GPS fix".into(),
            }));
        };
        self.refused.clear();
        let until = Instant::now() + self.options.start_timeout;
        while self.heading.is_none() {
            self.pump(Duration::from_millis(20))?;
            if Instant::now() >= until {
                return Err(TargetError::Start("the vehicle streams no ATTITUDE".into()));
            }
        }
        let heading = self.heading.unwrap_or(0.0);
        self.t0_ms = self.last_sample_ms.unwrap_or(0);
        self.step_end_ms = self.t0_ms;
        self.pending.clear();
        self.last_heading_sp = wrap_2pi(heading);
        self.driving = true;
        self.foreign_beats = 0;
        Ok(Pose::new(fix.position.x, fix.position.y, heading))
    }

    fn step_inner(&mut self, cmd: &Command) -> Result<Sensed, TargetError> {
        self.conn()?;
        if let Some(why) = &self.overridden {
            return Err(TargetError::Override(why.clone()));
        }
        let a: Action = cmd.action.sanitized(self.last_heading_sp);
        self.last_heading_sp = a.heading;
        let thrust = if cmd.hold { 0.0 } else { a.throttle / THROTTLE_MAX };
        self.setpoint = Some((link::enu_heading_to_ned_yaw(a.heading) as f32, thrust as f32));
        self.hold_seen = self.mode == Some(MODE_HOLD);
        self.max_silence = 0.0;
        self.refused.clear();
        self.heartbeat()?;
        self.send_setpoint()?;
        let start_ms = self.step_end_ms;
        let end_ms = start_ms.saturating_add(1000);
        let mut prev_ms = start_ms;
        let mut samples = Vec::new();
        let mut lost = 0u32;
        'collect: loop {
            while let Some(s) = self.pending.pop_front() {
                if s.t_ms <= prev_ms {
                    continue;
                }
                let dt_ms = s.t_ms - prev_ms;
                // Samples are 100 ms apart; a wider gap is samples lost on the way.
                lost += ((dt_ms + SAMPLE_MS / 2) / SAMPLE_MS).saturating_sub(1);
                samples.push(ImuSample {
                    t: self.rel(f64::from(s.t_ms) / 1000.0),
                    dt: f64::from(dt_ms) / 1000.0,
                    heading: s.heading,
                    yaw_rate: s.yaw_rate,
                    water_speed: s.water_speed,
                });
                prev_ms = s.t_ms;
                if s.t_ms >= end_ms {
                    break 'collect;
                }
            }
            self.pump(Duration::from_millis(10))?;
            self.check_abort()?;
        }
        self.step_end_ms = prev_ms;
        let gps = if a.exact_fix { self.await_fix()? } else { None };
        if a.exact_fix && gps.is_none() {
            lost += 1;
        }
        let silence = self.max_silence;
        let link = if silence >= LINK_LOST_S {
            LinkState::Lost { silence_s: silence }
        } else if lost > 0 {
            LinkState::Degraded { lost_samples: lost }
        } else {
            LinkState::Ok
        };
        let mode = if self.hold_seen { VehicleMode::Hold } else { self.mode() };
        Ok(Sensed {
            t: self.rel(f64::from(prev_ms) / 1000.0),
            samples,
            gps,
            collisions: Vec::new(),
            truth: None,
            mode,
            link,
            fix_refused: std::mem::take(&mut self.refused),
        })
    }

    fn stop_inner(&mut self) -> Result<(), TargetError> {
        self.driving = false;
        // A vehicle someone else took over is theirs: no setpoint, no HOLD.
        if self.conn.is_none() || self.overridden.is_some() {
            return Ok(());
        }
        self.setpoint = Some((link::enu_heading_to_ned_yaw(self.last_heading_sp) as f32, 0.0));
        self.send_setpoint()?;
        // HOLD, not a restore target any more: with no setpoint the pump
        // does not put the vehicle back in GUIDED when its heartbeat says
        // HOLD while the ack is awaited.
        self.setpoint = None;
        let r = self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            1.0,
            MODE_HOLD as f32,
            3,
            Duration::from_millis(300),
        );
        match r {
            Ok(MavResult::MAV_RESULT_ACCEPTED) => {
                self.mode = Some(MODE_HOLD);
                Ok(())
            }
            Ok(other) => Err(TargetError::Io(format!("the vehicle refused HOLD: {other:?}"))),
            Err(e) => Err(TargetError::Io(format!("could not put the vehicle in HOLD: {e}"))),
        }
    }
}

fn msg_name(m: &MavMessage) -> &'static str {
    use ::mavlink::Message;
    m.message_name()
}
