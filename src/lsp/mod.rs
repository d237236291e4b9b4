//! `guidec lsp`: the language server for mission files (DESIGN §8).
//!
//! Diagnostics on open and change for `.yaml`/`.yml` and `.mission`
//! documents (the same codes, messages, severities and help lines as
//! `guidec check`; a broken map's diagnostics on the map file, a broken
//! GeoJSON's on the GeoJSON file; maps read through the editor's open map
//! and GeoJSON buffers), hover on a
//! landmark or region (what it resolved to), completion of verbs, the map's
//! names and aliases and region phrases, go-to-definition into the map file,
//! and "did you mean" quick fixes. See `docs/editors.md` for wiring it into
//! VS Code, Neovim and Helix.
//!
//! The layers, each depending only on those before it:
//!
//! * [`uri`]: `file:` URIs ↔ paths;
//! * [`analysis`]: one document's text → the front end → LSP diagnostics
//!   (the per-change work, benchmarked in `benches/lsp.rs`);
//! * [`features`]: hover, definition, completion, code actions on an
//!   analysis;
//! * [`server`]: the synchronous message loop and the open documents;
//! * [`transport`]: `Content-Length` framing on stdio, tolerant of
//!   malformed input.
//!
//! **Architecture invariant:** only this module knows about LSP and
//! JSON-RPC; it calls the front end through [`crate::mission::check_source`]
//! and [`crate::map::Map::from_text_with`] like every other client. Byte spans
//! become UTF-16 positions only through [`crate::source::LineIndex`].

pub mod analysis;
pub mod features;
pub mod server;
pub mod transport;
pub mod uri;

pub use analysis::{Analysis, Analyzer, DocKind, Settings};
pub use server::{apply_change, serve};

use std::process::ExitCode;

/// Runs the language server on stdin/stdout until the client exits.
/// Returns 0 after `shutdown` and `exit`, 1 when the client exits (or
/// closes stdin) without `shutdown`, 2 when the transport cannot start.
pub fn run_stdio() -> ExitCode {
    let (conn, threads) = match transport::stdio() {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: cannot start the language server: {e}");
            return ExitCode::from(2);
        }
    };
    let code = serve(&conn);
    // Dropping the connection closes the writer's channel; joining it
    // flushes every queued message before the process exits.
    drop(conn);
    if let Err(e) = threads.join() {
        eprintln!("guidec lsp: {e}");
    }
    ExitCode::from(code)
}
