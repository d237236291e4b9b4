//! `guidec vehicle`: serve the simulator as a MAVLink boat (software in the
//! loop) for `guidec run --target asv`, tests and dry runs.

use crate::exec::link::{self, LinkAddress};
use crate::exec::vehicle::{self, Vehicle, VehicleOptions};
use crate::map::geometry::Vec2;
use crate::world::Pose;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

#[derive(clap::Args, Debug)]
pub struct VehicleArgs {
    /// Where to listen: udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT,
    /// tcpout:HOST:PORT or serial:DEVICE:BAUD.
    #[arg(long)]
    pub listen: String,
    /// A map name under maps/ or a path to a map folder or map.yaml.
    #[arg(long)]
    pub map: String,
    /// Seed of the world (disturbances, sensor errors).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Start pose X,Y[,HEADING_DEG] in map metres, heading in degrees
    /// counter-clockwise from east (default: the first dock's berth, facing
    /// away from the dock).
    #[arg(long)]
    pub start: Option<String>,
    /// Vehicle time per wall-clock second (like ArduPilot SITL's --speedup).
    #[arg(long, default_value_t = 1.0)]
    pub speedup: f64,
    /// MAVLink 2 signing key file: 64 hex digits, or a passphrase whose
    /// SHA-256 is the key (as MAVProxy's `signing setup`).
    #[arg(long, conflicts_with = "insecure")]
    pub signing_key: Option<PathBuf>,
    /// Run without message signing (accept unsigned messages).
    #[arg(long)]
    pub insecure: bool,
    /// Command log: one JSON line per command received and fix served.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Stop after this many seconds of vehicle time.
    #[arg(long)]
    pub duration: Option<f64>,
    /// A window FROM..TO of vehicle time (s) in which the receiver has no
    /// lock and answers fix requests with NO_FIX; may be repeated.
    #[arg(long = "gps-outage", value_name = "FROM..TO")]
    pub gps_outages: Vec<String>,
    /// Report the N-th fix served (from 1) moved by DX,DY metres (east,
    /// north), as multipath does; may be repeated.
    #[arg(long = "gps-glitch", value_name = "N@DX,DY")]
    pub gps_glitches: Vec<String>,
}

/// Parses `N@DX,DY` (the N-th fix, from 1; an offset in metres of at most
/// 10 km).
pub fn parse_glitch(s: &str) -> Result<(u64, Vec2), String> {
    let bad = || format!("--gps-glitch `{s}`: expected N@DX,DY (the N-th fix from 1, metres east and north)");
    let (n, off) = s.split_once('@').ok_or_else(bad)?;
    let (dx, dy) = off.split_once(',').ok_or_else(bad)?;
    let num = |p: &str| p.trim().parse::<f64>().ok().filter(|x| x.is_finite());
    match (n.trim().parse::<u64>().ok(), num(dx), num(dy)) {
        (Some(n), Some(dx), Some(dy)) if n >= 1 && dx.hypot(dy) <= 10_000.0 => Ok((n, Vec2::new(dx, dy))),
        _ => Err(bad()),
    }
}

/// Parses `FROM..TO` (seconds of vehicle time, FROM ≥ 0, TO > FROM).
pub fn parse_outage(s: &str) -> Result<(f64, f64), String> {
    let bad = || format!("--gps-outage `{s}`: expected FROM..TO in seconds, 0 ≤ FROM < TO");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let num = |p: &str| p.trim().parse::<f64>().ok().filter(|x| x.is_finite());
    match (num(a), num(b)) {
        (Some(from), Some(to)) if from >= 0.0 && from < to => Ok((from, to)),
        _ => Err(bad()),
    }
}

/// Parses `X,Y[,HEADING_DEG]`.
pub fn parse_start(s: &str) -> Result<Pose, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if !(2..=3).contains(&parts.len()) {
        return Err(format!("--start `{s}`: expected X,Y or X,Y,HEADING_DEG"));
    }
    let mut v = [0.0f64; 3];
    for (i, p) in parts.iter().enumerate() {
        v[i] = p
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("--start `{s}`: `{p}` is not a number"))?;
    }
    Ok(Pose::new(v[0], v[1], v[2].to_radians()))
}

pub fn run(args: &VehicleArgs) -> ExitCode {
    let fail = |msg: String| {
        eprintln!("error: {msg}");
        ExitCode::from(2)
    };
    let address = match LinkAddress::parse(&args.listen) {
        Ok(a) => a,
        Err(e) => return fail(e.to_string()),
    };
    let key = match (&args.signing_key, args.insecure) {
        (Some(f), false) => match link::read_key(f) {
            Ok(k) => Some(k),
            Err(e) => return fail(e.to_string()),
        },
        (None, true) => None,
        _ => {
            return fail(
                "message signing is on by default: give --signing-key FILE, or --insecure to turn it off".into(),
            );
        }
    };
    let map = match super::map::load(&args.map) {
        Ok(m) => m,
        Err(code) => return code,
    };
    let start = match &args.start {
        Some(s) => match parse_start(s) {
            Ok(p) => p,
            Err(e) => return fail(e),
        },
        None => match vehicle::default_start(&map) {
            Some(p) => p,
            None => return fail(format!("map `{}` has no dock with a berth: give --start X,Y", map.name)),
        },
    };
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        return fail(format!("--duration {d} must be a positive number of seconds"));
    }
    let conn = match address.open() {
        Ok(c) => c,
        Err(e) => return fail(e.to_string()),
    };
    let mut gps_outages = Vec::new();
    for s in &args.gps_outages {
        match parse_outage(s) {
            Ok(w) => gps_outages.push(w),
            Err(e) => return fail(e),
        }
    }
    let mut gps_glitches = Vec::new();
    for s in &args.gps_glitches {
        match parse_glitch(s) {
            Ok(g) => gps_glitches.push(g),
            Err(e) => return fail(e),
        }
    }
    let options = VehicleOptions {
        speedup: args.speedup,
        key,
        duration_s: args.duration,
        gps_outages,
        gps_glitches,
    };
    let mut v = match Vehicle::new(&map, start, args.seed, conn, options, args.log.as_deref()) {
        Ok(v) => v,
        Err(e) => return fail(e.to_string()),
    };
    eprintln!(
        "vehicle on {address}: map {}, start ({:.1}, {:.1}), speedup {}, signing {}",
        map.name,
        start.position.x,
        start.position.y,
        args.speedup,
        if key.is_some() { "on" } else { "off (--insecure)" }
    );
    let stop = AtomicBool::new(false);
    match v.run(&stop) {
        Ok(stats) => {
            println!(
                "{}",
                serde_json::json!({
                    "fixes_served": stats.fixes_served,
                    "vehicle_time_s": stats.vehicle_time_s,
                    "commands_obeyed": stats.commands_obeyed,
                })
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_poses_parse_or_say_why_not() {
        let p = parse_start("10, 20.5,90").expect("valid");
        assert_eq!((p.position.x, p.position.y), (10.0, 20.5));
        assert!((p.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(parse_start("1,2").is_ok());
        assert!(parse_start("1").unwrap_err().contains("expected X,Y"));
        assert!(parse_start("1,x").unwrap_err().contains("`x` is not a number"));
        assert!(parse_start("1,2,3,4").is_err());
        assert!(parse_start("1,inf").is_err());
    }

    #[test]
    fn glitches_parse_or_say_why_not() {
        assert_eq!(parse_glitch("5@40,0"), Ok((5, Vec2::new(40.0, 0.0))));
        assert_eq!(parse_glitch(" 12 @ -3.5 , 20 "), Ok((12, Vec2::new(-3.5, 20.0))));
        for bad in ["0@1,1", "5", "5@40", "x@1,2", "5@1,NaN", "5@1e9,0", "-1@1,1", "5@1,2,3"] {
            let e = parse_glitch(bad).unwrap_err();
            assert!(e.contains(bad) && e.contains("N@DX,DY"), "{e}");
        }
    }

    #[test]
    fn outages_parse_or_say_why_not() {
        assert_eq!(parse_outage("20..60"), Ok((20.0, 60.0)));
        assert_eq!(parse_outage(" 0 .. 0.5"), Ok((0.0, 0.5)));
        for bad in ["60..20", "5..5", "-1..3", "1..inf", "x..3", "20", "20-60", ""] {
            let e = parse_outage(bad).unwrap_err();
            assert!(e.contains(&format!("`{bad}`: expected FROM..TO")), "{e}");
        }
    }
}
