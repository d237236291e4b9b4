//! The MAVLink boundary shared by both ends of the link (`exec::mavlink`, the
//! ground station, and `exec::vehicle`, the software-in-the-loop boat): link
//! addresses as the user writes them, signing keys, the ArduPilot Rover
//! constants both ends agree on, and the frame conversions.
//!
//! **Frames are converted here and nowhere else** (DESIGN §3): inside
//! `guidec` positions are local ENU metres and headings ψ are radians
//! counter-clockwise from east; on the wire, as ArduPilot has them, yaw is
//! clockwise from north (NED), yaw rates are positive clockwise, and positions
//! are WGS-84 latitude/longitude in 1e-7 degrees through the map's
//! [`EnuFrame`].
//!
//! **Key files.** `--signing-key FILE` holds either 64 hexadecimal digits (the
//! 32-byte key itself) or a passphrase whose SHA-256 is the key, as
//! MAVProxy's `signing setup PASSPHRASE` and Mission Planner derive it.
//! Surrounding whitespace (a trailing newline) is ignored.

use crate::map::geo::{EnuFrame, LatLon};
use crate::map::geometry::Vec2;
use crate::world::{wrap_2pi, wrap_pi};
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{Connectable, Connection, SerialConfig, TcpConfig, TcpMode, UdpConfig, UdpMode};
use sha2::{Digest, Sha256};
use std::f64::consts::FRAC_PI_2;
use std::fmt;
use std::path::Path;
use std::time::Duration;

/// ArduPilot Rover's custom mode number of MANUAL.
pub const MODE_MANUAL: u32 = 0;
/// ArduPilot Rover's custom mode number of HOLD (also its failsafe action).
pub const MODE_HOLD: u32 = 4;
/// ArduPilot Rover's custom mode number of GUIDED.
pub const MODE_GUIDED: u32 = 15;

/// ArduPilot Rover's name for a custom mode.
pub fn rover_mode_name(mode: u32) -> String {
    let name = match mode {
        MODE_MANUAL => "MANUAL",
        1 => "ACRO",
        3 => "STEERING",
        MODE_HOLD => "HOLD",
        5 => "LOITER",
        6 => "FOLLOW",
        7 => "SIMPLE",
        8 => "DOCK",
        9 => "CIRCLE",
        10 => "AUTO",
        11 => "RTL",
        12 => "SMART_RTL",
        MODE_GUIDED => "GUIDED",
        16 => "INITIALISING",
        other => return format!("mode {other}"),
    };
    name.to_string()
}

/// The vehicle's MAVLink system id.
pub const VEHICLE_SYSTEM: u8 = 1;
/// The vehicle's component id (MAV_COMP_ID_AUTOPILOT1).
pub const VEHICLE_COMPONENT: u8 = 1;
/// The ground station's system id (255, as Mission Planner and MAVProxy).
pub const GCS_SYSTEM: u8 = 255;
/// The ground station's component id (MAV_COMP_ID_MISSIONPLANNER).
pub const GCS_COMPONENT: u8 = 190;

/// The GPS_RAW_INT message id (what MAV_CMD_REQUEST_MESSAGE asks for).
pub const GPS_RAW_INT_ID: u32 = 24;
/// The GLOBAL_POSITION_INT message id (the other fix a request may ask for).
pub const GLOBAL_POSITION_INT_ID: u32 = 33;

/// Which message an exact fix is asked for as (DESIGN §7: GPS_RAW_INT or
/// GLOBAL_POSITION_INT).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FixMessage {
    /// The receiver's own fix: fix type and stated accuracy (`h_acc`, or
    /// HDOP) come with it.
    #[default]
    GpsRawInt,
    /// The autopilot's fused position, for a vehicle that offers no raw
    /// GPS: no fix type (ArduPilot sends 0, 0 when it has no position) and
    /// no stated accuracy.
    GlobalPositionInt,
}

impl FixMessage {
    /// The message id MAV_CMD_REQUEST_MESSAGE asks for.
    pub fn id(self) -> u32 {
        match self {
            FixMessage::GpsRawInt => GPS_RAW_INT_ID,
            FixMessage::GlobalPositionInt => GLOBAL_POSITION_INT_ID,
        }
    }

    /// The fix message a request names by its id, if it is one.
    pub fn of_id(id: u32) -> Option<FixMessage> {
        [FixMessage::GpsRawInt, FixMessage::GlobalPositionInt]
            .into_iter()
            .find(|m| m.id() == id)
    }
}

/// ArduPilot Rover's GCS failsafe timeout (FS_TIMEOUT default): no GCS
/// heartbeat for this long → HOLD.
pub const FAILSAFE_TIMEOUT_S: f64 = 1.5;

/// How long a blocking read on a serial port waits before giving control
/// back, so the loops stay responsive.
const SERIAL_READ_TIMEOUT: Duration = Duration::from_millis(5);

/// A MAVLink connection of the dialect both ends speak.
pub type MavConn = Connection<MavMessage>;

/// Why a link could not be opened or a key read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    /// The address is not one of the accepted forms.
    #[error(
        "bad link address `{address}`: {why} (expected udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT, tcpout:HOST:PORT or serial:DEVICE:BAUD)"
    )]
    Address {
        /// The address as given.
        address: String,
        /// What is wrong with it.
        why: String,
    },
    /// The address is fine but opening it failed.
    #[error("cannot open link `{address}`: {why}")]
    Open {
        /// The address as given.
        address: String,
        /// The operating system's reason.
        why: String,
    },
    /// The signing key file is missing or unusable.
    #[error("bad signing key file {path}: {why}")]
    Key {
        /// The file.
        path: String,
        /// What is wrong with it.
        why: String,
    },
}

/// How the link is carried.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Transport {
    /// Listen for UDP datagrams on HOST:PORT; reply to the last sender.
    UdpIn,
    /// Send UDP datagrams to HOST:PORT from an ephemeral port.
    UdpOut,
    /// Accept one TCP connection on HOST:PORT.
    TcpIn,
    /// Connect to a TCP server at HOST:PORT.
    TcpOut,
    /// A serial device at a baud rate.
    Serial {
        /// Baud rate.
        baud: u32,
    },
}

/// A parsed `--link` / `--listen` address.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkAddress {
    /// The transport.
    pub transport: Transport,
    /// `HOST:PORT` for the network transports, the device path for serial.
    pub target: String,
    text: String,
}

impl fmt::Display for LinkAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

impl std::str::FromStr for LinkAddress {
    type Err = LinkError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        LinkAddress::parse(s)
    }
}

impl LinkAddress {
    /// Parses `udpin:HOST:PORT | udpout:HOST:PORT | tcpin:HOST:PORT |
    /// tcpout:HOST:PORT | serial:DEVICE:BAUD`. An IPv6 host is written in
    /// brackets (`udpin:[::1]:14550`).
    pub fn parse(s: &str) -> Result<LinkAddress, LinkError> {
        let bad = |why: &str| LinkError::Address {
            address: s.to_string(),
            why: why.to_string(),
        };
        let Some((scheme, rest)) = s.split_once(':') else {
            return Err(bad("no `KIND:` prefix"));
        };
        let Some((head, tail)) = rest.rsplit_once(':') else {
            return Err(bad(if scheme == "serial" {
                "no `:BAUD` after the device"
            } else {
                "no `:PORT` after the host"
            }));
        };
        if head.is_empty() {
            return Err(bad(if scheme == "serial" {
                "the device is empty"
            } else {
                "the host is empty"
            }));
        }
        let transport = match scheme {
            "udpin" => Transport::UdpIn,
            "udpout" => Transport::UdpOut,
            "tcpin" => Transport::TcpIn,
            "tcpout" => Transport::TcpOut,
            "serial" => {
                let baud = tail
                    .parse::<u32>()
                    .ok()
                    .filter(|b| *b > 0)
                    .ok_or_else(|| bad(&format!("baud rate `{tail}` is not a positive integer")))?;
                return Ok(LinkAddress {
                    transport: Transport::Serial { baud },
                    target: head.to_string(),
                    text: s.to_string(),
                });
            }
            other => return Err(bad(&format!("unknown kind `{other}`"))),
        };
        if tail.parse::<u16>().is_err() {
            return Err(bad(&format!("port `{tail}` is not a number from 0 to 65535")));
        }
        let host = head.strip_prefix('[').and_then(|h| h.strip_suffix(']')).unwrap_or(head);
        if host.is_empty() || host.contains(['[', ']', '/', ' ']) || (head == host && host.contains(':')) {
            return Err(bad(&format!("host `{head}` is not a host name or address")));
        }
        Ok(LinkAddress {
            transport,
            target: format!("{head}:{tail}"),
            text: s.to_string(),
        })
    }

    /// Whether this end waits for the peer to speak first (udpin, tcpin).
    pub fn is_listener(&self) -> bool {
        matches!(self.transport, Transport::UdpIn | Transport::TcpIn)
    }

    /// Opens the link. `tcpin` blocks until a peer connects.
    pub fn open(&self) -> Result<MavConn, LinkError> {
        let r = match &self.transport {
            Transport::UdpIn => UdpConfig::new(self.target.clone(), UdpMode::Udpin).connect::<MavMessage>(),
            Transport::UdpOut => UdpConfig::new(self.target.clone(), UdpMode::Udpout).connect::<MavMessage>(),
            Transport::TcpIn => TcpConfig::new(self.target.clone(), TcpMode::TcpIn).connect::<MavMessage>(),
            Transport::TcpOut => TcpConfig::new(self.target.clone(), TcpMode::TcpOut).connect::<MavMessage>(),
            Transport::Serial { baud } => SerialConfig::new(self.target.clone(), *baud)
                .timeout(SERIAL_READ_TIMEOUT)
                .connect::<MavMessage>(),
        };
        r.map_err(|e| LinkError::Open {
            address: self.text.clone(),
            why: e.to_string(),
        })
    }
}

/// Opens a `udpin` link on an already bound socket (tests bind port 0 and
/// read the port the system chose before serving on it).
pub fn udpin_on(socket: std::net::UdpSocket) -> Result<MavConn, LinkError> {
    let address = socket
        .local_addr()
        .map_or_else(|_| "udpin:?".into(), |a| format!("udpin:{a}"));
    UdpConfig::from_socket(socket, UdpMode::Udpin)
        .and_then(|c| c.connect::<MavMessage>())
        .map_err(|e| LinkError::Open {
            address,
            why: e.to_string(),
        })
}

/// Opens a `tcpin` link on an already bound listener, accepting one peer
/// (blocks until it connects).
pub fn tcpin_on(listener: std::net::TcpListener) -> Result<MavConn, LinkError> {
    let address = listener
        .local_addr()
        .map_or_else(|_| "tcpin:?".into(), |a| format!("tcpin:{a}"));
    TcpConfig::from_listener(listener)
        .and_then(|c| c.connect::<MavMessage>())
        .map_err(|e| LinkError::Open {
            address,
            why: e.to_string(),
        })
}

/// Reads a signing key file (64 hex digits, or a passphrase hashed with
/// SHA-256; see the module docs).
pub fn read_key(path: &Path) -> Result<[u8; 32], LinkError> {
    let err = |why: String| LinkError::Key {
        path: path.display().to_string(),
        why,
    };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let text = std::str::from_utf8(&bytes).map_err(|_| err("not UTF-8 text".into()))?;
    key_from_text(text).map_err(err)
}

/// The key a key file's text stands for.
pub fn key_from_text(text: &str) -> Result<[u8; 32], String> {
    let t = text.trim();
    if t.is_empty() {
        return Err("empty (expected 64 hex digits or a passphrase)".into());
    }
    if t.len() == 64 && t.bytes().all(|b| b.is_ascii_hexdigit()) {
        let mut key = [0u8; 32];
        for (i, k) in key.iter_mut().enumerate() {
            let pair = t.get(2 * i..2 * i + 2).ok_or("not hexadecimal")?;
            *k = u8::from_str_radix(pair, 16).map_err(|e| e.to_string())?;
        }
        return Ok(key);
    }
    Ok(Sha256::digest(t.as_bytes()).into())
}

/// ENU heading ψ (rad, CCW from east) → NED yaw (rad, CW from north), in
/// (−π, π] as ArduPilot reports it.
pub fn enu_heading_to_ned_yaw(psi: f64) -> f64 {
    wrap_pi(FRAC_PI_2 - psi)
}

/// NED yaw (rad, CW from north) → ENU heading ψ (rad, CCW from east) in (−π, π].
pub fn ned_yaw_to_enu_heading(yaw: f64) -> f64 {
    wrap_pi(FRAC_PI_2 - yaw)
}

/// A yaw rate in either frame → the other (the sense flips).
pub fn flip_yaw_rate(rate: f64) -> f64 {
    -rate
}

/// The attitude quaternion (w, x, y, z) of a level vehicle with NED yaw `yaw`.
pub fn quaternion_from_yaw(yaw: f64) -> [f32; 4] {
    let h = yaw / 2.0;
    [h.cos() as f32, 0.0, 0.0, h.sin() as f32]
}

/// The NED yaw (rad, [0, 2π)) of a quaternion (w, x, y, z); `None` when it
/// is not finite or has no length.
pub fn yaw_from_quaternion(q: [f32; 4]) -> Option<f64> {
    let [w, x, y, z] = q.map(f64::from);
    let n = w * w + x * x + y * y + z * z;
    if !n.is_finite() || n < 1e-12 {
        return None;
    }
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    yaw.is_finite().then(|| wrap_2pi(yaw))
}

/// Local ENU metres → (lat, lon) in 1e-7 degrees, as GPS_RAW_INT carries them.
pub fn enu_to_e7(frame: &EnuFrame, p: Vec2) -> (i32, i32) {
    let g = frame.to_geodetic(p);
    (deg_to_e7(g.lat), deg_to_e7(g.lon))
}

/// (lat, lon) in 1e-7 degrees → local ENU metres.
pub fn e7_to_enu(frame: &EnuFrame, lat: i32, lon: i32) -> Vec2 {
    frame.to_local(LatLon {
        lat: f64::from(lat) * 1e-7,
        lon: f64::from(lon) * 1e-7,
    })
}

fn deg_to_e7(d: f64) -> i32 {
    // Latitudes and longitudes fit in an i32 at 1e-7 degrees (±1.8e9).
    (d * 1e7).round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn addresses_parse_into_their_transport() {
        let a = LinkAddress::parse("udpin:127.0.0.1:14550").expect("valid");
        assert_eq!(a.transport, Transport::UdpIn);
        assert_eq!(a.target, "127.0.0.1:14550");
        assert!(a.is_listener());
        assert_eq!(
            LinkAddress::parse("tcpout:localhost:5760").expect("valid").transport,
            Transport::TcpOut
        );
        assert_eq!(LinkAddress::parse("udpout:[::1]:9").expect("valid").target, "[::1]:9");
        let s = LinkAddress::parse("serial:/dev/ttyUSB0:57600").expect("valid");
        assert_eq!(s.transport, Transport::Serial { baud: 57600 });
        assert_eq!(s.target, "/dev/ttyUSB0");
    }

    #[test]
    fn bad_addresses_say_what_is_wrong() {
        for (bad, says) in [
            ("", "no `KIND:` prefix"),
            ("udp:127.0.0.1:1", "unknown kind `udp`"),
            ("udpin:127.0.0.1", "no `:PORT`"),
            ("udpin::14550", "the host is empty"),
            ("udpout:127.0.0.1:99999", "port `99999`"),
            ("tcpout:127.0.0.1:http", "port `http`"),
            ("udpin:::1:5", "not a host name"),
            ("serial:/dev/ttyS0:fast", "baud rate `fast`"),
            ("serial:/dev/ttyS0:0", "baud rate `0`"),
            ("serial:/dev/ttyS0", "no `:BAUD`"),
        ] {
            let e = LinkAddress::parse(bad).expect_err(bad).to_string();
            assert!(e.contains(says), "{bad}: {e}");
            assert!(e.contains("expected udpin:HOST:PORT"), "{bad}: {e}");
        }
    }

    #[test]
    fn keys_are_hex_or_hashed_passphrases() {
        let hex = "00".repeat(31) + "ff";
        let k = key_from_text(&format!("{hex}\n")).expect("hex key");
        assert_eq!(k[31], 0xff);
        assert_eq!(k[0], 0);
        let p = key_from_text("correct horse\n").expect("passphrase");
        assert_eq!(p, <[u8; 32]>::from(Sha256::digest(b"correct horse")));
        assert!(key_from_text(" \n").is_err());
        let missing = read_key(Path::new("/nonexistent/key"))
            .expect_err("missing")
            .to_string();
        assert!(missing.contains("bad signing key file /nonexistent/key"), "{missing}");
    }

    #[test]
    fn headings_turn_the_right_way() {
        // East in ENU is yaw 90° in NED; north is 0 in NED and π/2 in ENU.
        assert!((enu_heading_to_ned_yaw(0.0) - FRAC_PI_2).abs() < 1e-12);
        assert!(enu_heading_to_ned_yaw(FRAC_PI_2).abs() < 1e-12);
        // West (π) is yaw −90°, south (−π/2) is yaw 180°.
        assert!((enu_heading_to_ned_yaw(PI) + FRAC_PI_2).abs() < 1e-12);
        assert!((enu_heading_to_ned_yaw(-FRAC_PI_2).abs() - PI).abs() < 1e-12);
        for k in 0..64 {
            let psi = wrap_pi(-PI + k as f64 * 0.1);
            let back = ned_yaw_to_enu_heading(enu_heading_to_ned_yaw(psi));
            assert!(wrap_pi(back - psi).abs() < 1e-12, "{psi}");
            let q = quaternion_from_yaw(enu_heading_to_ned_yaw(psi));
            let yaw = yaw_from_quaternion(q).expect("unit quaternion");
            assert!(wrap_pi(ned_yaw_to_enu_heading(yaw) - psi).abs() < 1e-6, "{psi}");
        }
        // Turning left (CCW, positive in ENU) is a negative NED yaw rate.
        assert_eq!(flip_yaw_rate(0.2), -0.2);
        assert_eq!(yaw_from_quaternion([0.0; 4]), None);
        assert_eq!(yaw_from_quaternion([f32::NAN, 0.0, 0.0, 0.0]), None);
    }

    #[test]
    fn positions_survive_the_e7_round_trip() {
        let frame = EnuFrame::new(LatLon {
            lat: 25.7561,
            lon: -80.3742,
        });
        for p in [Vec2::new(0.0, 0.0), Vec2::new(40.0, 20.5), Vec2::new(111.9, 0.3)] {
            let (lat, lon) = enu_to_e7(&frame, p);
            let q = e7_to_enu(&frame, lat, lon);
            // 1e-7 degrees is about 1.1 cm.
            assert!(p.dist(q) < 0.02, "{p:?} → {q:?}");
        }
        let (lat, lon) = enu_to_e7(&frame, Vec2::new(0.0, 0.0));
        assert_eq!((lat, lon), (257_561_000, -803_742_000));
    }
}
