//! The `guidec` binary: all logic lives in the library (`guidec::cli`).

fn main() -> std::process::ExitCode {
    // Like other Unix tools, end quietly when the reader of our output goes
    // away (`guidec eval | head`): Rust ignores SIGPIPE, so a closed pipe
    // would otherwise turn the next `println!` into a panic.
    #[cfg(unix)]
    // SAFETY: restoring a signal's default disposition at start-up, before
    // any thread exists, has no preconditions.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    guidec::cli::run()
}
