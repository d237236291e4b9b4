//! A command line of arbitrary words (one per line of the input), as a
//! user or a script might type it: clap's parse with every value parser
//! of ours (`--max-time`, `--fix-gate`, `--gps-sigma-floor`, `--methods`,
//! `--goal-aim`, …), its error message, and then the checks and parsers a
//! command runs on its flags before it does any work: a run's flags for
//! the other target, `--start`, `--link`/`--listen`, `--gps-outage` and
//! `--gps-glitch`, and the compute threads. None may panic; a refusal
//! must say something.
#![no_main]

use clap::Parser;
use guidec::cli::{Cli, Command, run, vehicle};
use guidec::exec::link::LinkAddress;
use libfuzzer_sys::fuzz_target;

fn refused_with_a_reason<T, E: ToString>(r: Result<T, E>) {
    if let Err(e) = r {
        assert!(!e.to_string().is_empty());
    }
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let words = std::iter::once("guidec").chain(text.split('\n'));
    let cli = match Cli::try_parse_from(words) {
        Ok(cli) => cli,
        Err(e) => {
            assert!(!e.render().to_string().is_empty());
            return;
        }
    };
    let _ = cli.compute_threads(false);
    let _ = cli.compute_threads(true);
    match &cli.command {
        Command::Run(a) => {
            refused_with_a_reason(run::flags_for_other_target(a));
            if let Some(s) = &a.start {
                refused_with_a_reason(vehicle::parse_start(s));
            }
            if let Some(l) = &a.link {
                refused_with_a_reason(LinkAddress::parse(l));
            }
        }
        Command::Vehicle(v) => {
            refused_with_a_reason(LinkAddress::parse(&v.listen));
            if let Some(s) = &v.start {
                refused_with_a_reason(vehicle::parse_start(s));
            }
            for o in &v.gps_outages {
                refused_with_a_reason(vehicle::parse_outage(o));
            }
            for g in &v.gps_glitches {
                refused_with_a_reason(vehicle::parse_glitch(g));
            }
        }
        _ => {}
    }
});
