//! The command line (`guidec …`): argument parsing with clap and the glue
//! from validated options to library calls. Commands return an exit code;
//! nothing here computes anything the library does not.

pub mod check;
pub mod clip;
pub mod compile;
pub mod eval;
pub mod map;
pub mod run;
pub mod train;
pub mod vehicle;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "guidec",
    version,
    about = "Mission-spec compiler and executor for autonomous surface vehicles that ration precise localization"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Lint missions: diagnostics with spans; exit 1 on any error.
    Check(check::CheckArgs),
    /// Compile a mission into a plan artifact (IR, legs, TSUM, hashes) and a TSUM heatmap.
    Compile(compile::CompileArgs),
    /// Run a mission or plan on the simulator or a boat; write the log, summary, plots and report.
    Run(run::RunArgs),
    /// Evaluate methods on the seven task types of Table I; write table.md, table.json, chart.png, fixes.png.
    Eval(eval::EvalArgs),
    /// Train a policy (g-sac, sac, sac-p, b-sac, cvar, g-ppo): progress, periodic evaluation, curve, checkpoints, --resume.
    Train(train::TrainArgs),
    /// Generate procedural lakes and draw maps.
    #[command(subcommand)]
    Map(map::MapCommand),
    /// The domain CLIP: dataset, training, evaluation, fine-tuning (DESIGN §5).
    #[command(subcommand)]
    Clip(clip::ClipCommand),
    /// Run the language server on stdin/stdout (for editors; see docs/editors.md).
    Lsp,
    /// Serve the simulator as a MAVLink 2 boat (ArduPilot Rover conventions) for `--target asv`.
    Vehicle(vehicle::VehicleArgs),
    /// Explain a diagnostic code (what, why, example, fix).
    Explain {
        /// A code such as `unknown-landmark`.
        code: String,
    },
}

/// The command line parsed, or the exit code of a usage error (printed)
/// or of `--help` / `--version`.
pub fn parse() -> Result<Cli, ExitCode> {
    Cli::try_parse().map_err(|e| {
        let code = if e.use_stderr() { 2 } else { 0 };
        let _ = e.print();
        ExitCode::from(code)
    })
}

/// The environment variable candle reads, on every matrix product, for
/// the number of threads its CPU backend uses (rayon's own name).
pub const COMPUTE_THREADS_VAR: &str = "RAYON_NUM_THREADS";

impl Cli {
    /// The value the binary should give [`COMPUTE_THREADS_VAR`] before the
    /// command runs, if any: `guidec train`'s `--threads`, else 1 for
    /// `guidec train` when the variable is unset; `None` for every other
    /// command, and when the user's own setting should stand. candle
    /// reads the variable itself, so it can only be set process-wide, and
    /// that is sound only before any thread exists: the binary does it
    /// first thing (`main.rs`), never the library.
    pub fn compute_threads(&self, env_set: bool) -> Option<usize> {
        match &self.command {
            Command::Train(a) => a.threads.map(usize::from).or((!env_set).then_some(1)),
            _ => None,
        }
    }
}

/// Runs a parsed command line; returns the process exit code.
pub fn dispatch(cli: Cli) -> ExitCode {
    match cli.command {
        Command::Check(args) => check::run(&args),
        Command::Lsp => crate::lsp::run_stdio(),
        Command::Map(cmd) => map::run(&cmd),
        Command::Compile(args) => compile::run(&args),
        Command::Run(args) => run::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Train(args) => train::run(&args),
        Command::Vehicle(args) => vehicle::run(&args),
        Command::Clip(cmd) => clip::run(&cmd),
        Command::Explain { code } => match crate::diagnostic::Code::from_name(&code) {
            Some(c) => {
                println!(
                    "{} ({}): {}\n\n{}",
                    c.as_str(),
                    c.default_severity().as_str(),
                    c.summary(),
                    c.explanation()
                );
                ExitCode::SUCCESS
            }
            None => {
                let names: Vec<&str> = crate::diagnostic::Code::ALL.iter().map(|c| c.as_str()).collect();
                eprintln!("error: unknown code `{code}`; codes are: {}", names.join(", "));
                ExitCode::from(2)
            }
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cli(args: &[&str]) -> Cli {
        Cli::try_parse_from(std::iter::once("guidec").chain(args.iter().copied())).unwrap()
    }

    /// `guidec train` gets one compute thread unless told otherwise: its
    /// `--threads` wins, a `RAYON_NUM_THREADS` the user set stands, and no
    /// other command touches the variable.
    #[test]
    fn training_gets_one_compute_thread_unless_told_otherwise() {
        let train = cli(&["train", "--algo", "g-sac", "--out", "m"]);
        assert_eq!(train.compute_threads(false), Some(1));
        assert_eq!(train.compute_threads(true), None);
        let four = cli(&["train", "--algo", "g-sac", "--out", "m", "--threads", "4"]);
        assert_eq!(four.compute_threads(false), Some(4));
        assert_eq!(four.compute_threads(true), Some(4));
        assert_eq!(cli(&["eval"]).compute_threads(false), None);
        assert!(Cli::try_parse_from(["guidec", "train", "--algo", "g-sac", "--out", "m", "--threads", "0"]).is_err());
    }
}
