//! The `guidec` binary: all logic lives in the library (`guidec::cli`).

use guidec::cli::{self, COMPUTE_THREADS_VAR};

// mimalloc rather than the system allocator: candle allocates a fresh
// buffer for every tensor operation, and glibc's malloc returned and refetched
// those pages from the kernel often enough to cost a 256-256 SAC update up
// to a third of its time in page faults (session 35, ARCHITECTURE.md).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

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
    let cli = match cli::parse() {
        Ok(c) => c,
        Err(code) => return code,
    };
    if let Some(n) = cli.compute_threads(std::env::var_os(COMPUTE_THREADS_VAR).is_some()) {
        // SAFETY: parsing spawns no thread, so none exists yet to read the
        // environment while it changes. candle reads this variable for
        // its thread count and offers no other way to set it.
        unsafe {
            std::env::set_var(COMPUTE_THREADS_VAR, n.to_string());
        }
    }
    cli::dispatch(cli)
}
