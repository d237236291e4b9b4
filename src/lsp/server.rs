//! The server loop: a synchronous state machine over an
//! [`lsp_server::Connection`] (the pattern of lsp-server's
//! `examples/minimal_lsp.rs`, with the loop owned here).
//!
//! States: waiting for `initialize` (requests get `ServerNotInitialized`,
//! notifications are dropped, `exit` ends with code 1), running, and shut
//! down (after `shutdown`: requests get `InvalidRequest`, `exit` ends with
//! code 0). End of input counts as `exit`.
//!
//! Documents are kept in full and changed in full or incrementally
//! (ranges converted through [`LineIndex`]). Analysis is lazy: a change only
//! marks the document dirty; dirty documents are analysed and their
//! diagnostics published when no message is waiting (so a burst of
//! keystrokes costs one analysis), or earlier when a request needs them.
//! Before each round, once a map or GeoJSON document changed or closed, the
//! open map and GeoJSON buffers become the overlay maps are read through
//! (`sync_overlay`); when it changed, every mission and map part is
//! analysed again.
//!
//! **Invariant: client input never takes the server down.** Every request
//! and notification handler runs under `catch_unwind`; a failing request is
//! answered with an error response, a failing notification is logged
//! (`window/logMessage` and stderr), and the loop goes on.

use super::analysis::{Analysis, Analyzer, DocKind, Settings, canonical_uri, position_offset};
use super::features;
use super::uri;
use crate::map::Overlay;
use crate::source::{LineIndex, Span};
use lsp_server::{Connection, ErrorCode, Message, Notification, Request, RequestId, Response};
use lsp_types::notification::{self as n, Notification as _};
use lsp_types::request::{self as r, Request as _};
use lsp_types::{
    CodeActionParams, CodeActionProviderCapability, CompletionOptions, CompletionParams, CompletionResponse,
    DidChangeTextDocumentParams, DidCloseTextDocumentParams, DidOpenTextDocumentParams, DidSaveTextDocumentParams,
    GotoDefinitionParams, GotoDefinitionResponse, HoverParams, HoverProviderCapability, InitializeResult,
    LogMessageParams, MessageType, OneOf, PositionEncodingKind, PublishDiagnosticsParams, ServerCapabilities,
    ServerInfo, TextDocumentContentChangeEvent, TextDocumentSyncCapability, TextDocumentSyncKind,
    TextDocumentSyncOptions, TextDocumentSyncSaveOptions, Uri,
};
use serde::de::DeserializeOwned;
use serde_json::Value;
use std::collections::HashMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::str::FromStr;

/// An open document.
struct Document {
    text: String,
    version: i32,
    kind: DocKind,
    /// The URI of the canonical path (to match map files reported by
    /// missions with the same file opened by the editor).
    canonical: Uri,
    analysis: Option<Analysis>,
    dirty: bool,
}

/// A request that cannot be answered with a result.
#[derive(Debug)]
struct Failure {
    code: ErrorCode,
    message: String,
}

impl Failure {
    fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Failure {
            code,
            message: message.into(),
        }
    }
}

struct Server<'c> {
    conn: &'c Connection,
    docs: HashMap<Uri, Document>,
    analyzer: Analyzer,
    shut_down: bool,
    /// Diagnostics last published for files that are not open (a broken
    /// map a mission uses).
    related: HashMap<Uri, Vec<lsp_types::Diagnostic>>,
    /// A map or GeoJSON document closed since the overlay was last built.
    map_part_closed: bool,
}

/// The capabilities announced in the `initialize` response.
pub fn capabilities() -> ServerCapabilities {
    ServerCapabilities {
        position_encoding: Some(PositionEncodingKind::UTF16),
        text_document_sync: Some(TextDocumentSyncCapability::Options(TextDocumentSyncOptions {
            open_close: Some(true),
            change: Some(TextDocumentSyncKind::INCREMENTAL),
            save: Some(TextDocumentSyncSaveOptions::Supported(true)),
            ..TextDocumentSyncOptions::default()
        })),
        hover_provider: Some(HoverProviderCapability::Simple(true)),
        completion_provider: Some(CompletionOptions::default()),
        definition_provider: Some(OneOf::Left(true)),
        code_action_provider: Some(CodeActionProviderCapability::Simple(true)),
        ..ServerCapabilities::default()
    }
}

/// Settings from the `initialize` parameters, read leniently from the raw
/// JSON (a client that omits or garbles a field still gets a server):
/// workspace folders (or the root URI), and `initializationOptions`
/// `{ "map": NAME-OR-PATH, "maps": [FOLDER, ...] }`.
pub fn settings_from(params: &Value) -> Settings {
    let mut s = Settings::default();
    let folder = |v: &Value| {
        v.as_str()
            .and_then(|u| Uri::from_str(u).ok())
            .and_then(|u| uri::to_path(&u))
    };
    if let Some(ws) = params.get("workspaceFolders").and_then(Value::as_array) {
        s.roots
            .extend(ws.iter().filter_map(|w| w.get("uri")).filter_map(folder));
    }
    if s.roots.is_empty() {
        s.roots.extend(params.get("rootUri").and_then(folder));
    }
    if let Some(opts) = params.get("initializationOptions") {
        s.map_override = opts.get("map").and_then(Value::as_str).map(str::to_string);
        if let Some(list) = opts.get("maps").and_then(Value::as_array) {
            s.map_search
                .extend(list.iter().filter_map(Value::as_str).map(PathBuf::from));
        }
    }
    s
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "panic".into())
}

fn params<P: DeserializeOwned>(req: Request) -> Result<P, Failure> {
    serde_json::from_value(req.params).map_err(|e| {
        Failure::new(
            ErrorCode::InvalidParams,
            format!("invalid parameters for {}: {e}", req.method),
        )
    })
}

fn to_json(v: impl serde::Serialize) -> Result<Value, Failure> {
    serde_json::to_value(v).map_err(|e| Failure::new(ErrorCode::InternalError, e.to_string()))
}

/// Applies one `didChange` content change to `text`: a full replacement,
/// or a range (UTF-16 positions, clamped as [`LineIndex::offset_utf16`]
/// says) replaced by the new text.
pub fn apply_change(text: &mut String, change: TextDocumentContentChangeEvent) {
    match change.range {
        None => *text = change.text,
        Some(range) => {
            let index = LineIndex::new(text);
            let a = position_offset(text, &index, range.start);
            let b = position_offset(text, &index, range.end);
            let span = Span::new(a, b).clamp_to(text);
            text.replace_range(span.start..span.end, &change.text);
        }
    }
}

/// Runs the server on `conn` until `exit` or end of input; returns the
/// process exit code: 0 after `shutdown` then `exit`, 1 when the client
/// exits (or goes away) without `shutdown`.
pub fn serve(conn: &Connection) -> u8 {
    let Some(settings) = wait_for_initialize(conn) else {
        return 1;
    };
    let mut server = Server {
        conn,
        docs: HashMap::new(),
        analyzer: Analyzer::new(settings),
        shut_down: false,
        related: HashMap::new(),
        map_part_closed: false,
    };
    server.run()
}

/// Answers requests with `ServerNotInitialized` until `initialize`; `None`
/// when the client exits or goes away first.
fn wait_for_initialize(conn: &Connection) -> Option<Settings> {
    loop {
        match conn.receiver.recv().ok()? {
            Message::Request(req) if req.method == r::Initialize::METHOD => {
                let settings = settings_from(&req.params);
                let result = InitializeResult {
                    capabilities: capabilities(),
                    server_info: Some(ServerInfo {
                        name: "guidec".into(),
                        version: Some(env!("CARGO_PKG_VERSION").into()),
                    }),
                };
                let resp = match serde_json::to_value(result) {
                    Ok(v) => Response {
                        id: req.id,
                        result: Some(v),
                        error: None,
                    },
                    Err(e) => Response::new_err(req.id, ErrorCode::InternalError as i32, e.to_string()),
                };
                conn.sender.send(resp.into()).ok()?;
                return Some(settings);
            }
            Message::Request(req) => {
                let resp = Response::new_err(
                    req.id,
                    ErrorCode::ServerNotInitialized as i32,
                    format!("`{}` before `initialize`", req.method),
                );
                conn.sender.send(resp.into()).ok()?;
            }
            Message::Notification(n) if n.method == n::Exit::METHOD => return None,
            Message::Notification(_) | Message::Response(_) => {}
        }
    }
}

impl Server<'_> {
    fn run(&mut self) -> u8 {
        loop {
            let Ok(msg) = self.conn.receiver.recv() else {
                return if self.shut_down { 0 } else { 1 };
            };
            match msg {
                Message::Request(req) => {
                    let resp = self.request(req);
                    if self.conn.sender.send(resp.into()).is_err() {
                        return 1;
                    }
                }
                Message::Notification(not) => {
                    if not.method == n::Exit::METHOD {
                        return if self.shut_down { 0 } else { 1 };
                    }
                    if !self.shut_down {
                        let method = not.method.clone();
                        if let Err(p) = catch_unwind(AssertUnwindSafe(|| self.notification(not))) {
                            self.log(
                                MessageType::ERROR,
                                format!("internal error handling {method}: {}", panic_message(&*p)),
                            );
                        }
                    }
                }
                Message::Response(_) => {}
            }
            if self.conn.receiver.is_empty() {
                self.flush();
            }
        }
    }

    fn send(&self, msg: impl Into<Message>) {
        // A closed channel means the client is gone; the loop notices on
        // its next receive.
        let _ = self.conn.sender.send(msg.into());
    }

    fn notify<N: n::Notification>(&self, params: N::Params) {
        match serde_json::to_value(params) {
            Ok(p) => self.send(Notification {
                method: N::METHOD.to_string(),
                params: p,
            }),
            Err(e) => eprintln!("guidec lsp: cannot encode {}: {e}", N::METHOD),
        }
    }

    fn log(&self, typ: MessageType, message: String) {
        eprintln!("guidec lsp: {message}");
        self.notify::<n::LogMessage>(LogMessageParams { typ, message });
    }

    fn publish(&self, p: PublishDiagnosticsParams) {
        self.notify::<n::PublishDiagnostics>(p);
    }

    // ------------------------------------------------------------ requests

    fn request(&mut self, req: Request) -> Response {
        let id: RequestId = req.id.clone();
        if self.shut_down {
            return Response::new_err(
                id,
                ErrorCode::InvalidRequest as i32,
                "the server is shutting down".into(),
            );
        }
        let method = req.method.clone();
        match catch_unwind(AssertUnwindSafe(|| self.dispatch(req))) {
            Ok(Ok(result)) => Response {
                id,
                result: Some(result),
                error: None,
            },
            Ok(Err(f)) => Response::new_err(id, f.code as i32, f.message),
            Err(p) => {
                let message = format!("internal error handling {method}: {}", panic_message(&*p));
                self.log(MessageType::ERROR, message.clone());
                Response::new_err(id, ErrorCode::InternalError as i32, message)
            }
        }
    }

    fn dispatch(&mut self, req: Request) -> Result<Value, Failure> {
        match req.method.as_str() {
            r::Shutdown::METHOD => {
                self.shut_down = true;
                Ok(Value::Null)
            }
            r::Initialize::METHOD => Err(Failure::new(
                ErrorCode::InvalidRequest,
                "the server is already initialized",
            )),
            r::HoverRequest::METHOD => {
                let p: HoverParams = params(req)?;
                let tdp = p.text_document_position_params;
                let Some(a) = self.current(&tdp.text_document.uri) else {
                    return Ok(Value::Null);
                };
                to_json(features::hover(a, a.offset(tdp.position)))
            }
            r::GotoDefinition::METHOD => {
                let p: GotoDefinitionParams = params(req)?;
                let tdp = p.text_document_position_params;
                let Some(a) = self.current(&tdp.text_document.uri) else {
                    return Ok(Value::Null);
                };
                let locations = features::definition(a, a.offset(tdp.position));
                if locations.is_empty() {
                    Ok(Value::Null)
                } else {
                    to_json(GotoDefinitionResponse::Array(locations))
                }
            }
            r::Completion::METHOD => {
                let p: CompletionParams = params(req)?;
                let tdp = p.text_document_position;
                let search = self
                    .analyzer
                    .options_for(uri::to_path(&tdp.text_document.uri).as_deref().and_then(|p| p.parent()))
                    .map_search;
                let Some(a) = self.current(&tdp.text_document.uri) else {
                    return Ok(Value::Null);
                };
                let maps = crate::map::available(&search);
                to_json(CompletionResponse::Array(features::completion(
                    a,
                    a.offset(tdp.position),
                    &maps,
                )))
            }
            r::CodeActionRequest::METHOD => {
                let p: CodeActionParams = params(req)?;
                let Some(a) = self.current(&p.text_document.uri) else {
                    return Ok(Value::Null);
                };
                let (start, end) = (a.offset(p.range.start), a.offset(p.range.end));
                to_json(features::code_actions(a, start.min(end), start.max(end)))
            }
            // A handler that panics, to test that the server survives one.
            #[cfg(test)]
            "guidec/test-panic" => panic!("a handler failed"),
            m => Err(Failure::new(
                ErrorCode::MethodNotFound,
                format!("unknown request `{m}`"),
            )),
        }
    }

    /// The analysis of the document's current text (analysing it now if it
    /// changed since); `None` for a document that is not open.
    fn current(&mut self, uri: &Uri) -> Option<&Analysis> {
        // Any change first, not only this document's: a change to a map
        // buffer changes the missions that use it.
        if self.docs.values().any(|d| d.dirty) || self.map_part_closed {
            self.flush();
        }
        self.docs.get(uri).and_then(|d| d.analysis.as_ref())
    }

    // ------------------------------------------------------- notifications

    fn notification(&mut self, not: Notification) {
        match not.method.as_str() {
            n::DidOpenTextDocument::METHOD => {
                let Some(p) = serde_json::from_value::<DidOpenTextDocumentParams>(not.params).ok() else {
                    return self.log(MessageType::WARNING, "ignored didOpen with invalid parameters".into());
                };
                let doc = p.text_document;
                let known: Vec<PathBuf> = self.map_paths();
                let kind = DocKind::of(&doc.uri, &doc.language_id, &known);
                let canonical = canonical_uri(&doc.uri);
                self.docs.insert(
                    doc.uri,
                    Document {
                        text: doc.text,
                        version: doc.version,
                        kind,
                        canonical,
                        analysis: None,
                        dirty: true,
                    },
                );
            }
            n::DidChangeTextDocument::METHOD => {
                let Some(p) = serde_json::from_value::<DidChangeTextDocumentParams>(not.params).ok() else {
                    return self.log(MessageType::WARNING, "ignored didChange with invalid parameters".into());
                };
                let Some(doc) = self.docs.get_mut(&p.text_document.uri) else {
                    return self.log(
                        MessageType::WARNING,
                        format!("didChange for {} which is not open", p.text_document.uri.as_str()),
                    );
                };
                for change in p.content_changes {
                    apply_change(&mut doc.text, change);
                }
                doc.version = p.text_document.version;
                doc.dirty = true;
            }
            n::DidCloseTextDocument::METHOD => {
                let Some(p) = serde_json::from_value::<DidCloseTextDocumentParams>(not.params).ok() else {
                    return self.log(MessageType::WARNING, "ignored didClose with invalid parameters".into());
                };
                if let Some(doc) = self.docs.remove(&p.text_document.uri) {
                    if doc.kind != DocKind::Other {
                        self.publish(PublishDiagnosticsParams {
                            uri: p.text_document.uri,
                            diagnostics: Vec::new(),
                            version: None,
                        });
                    }
                    // A broken map that was open may now need its
                    // diagnostics from the missions that use it: once they
                    // are checked against the disk, for a map part (its
                    // buffer leaves the overlay, and the flush re-checks).
                    if doc.kind.is_map_part() {
                        self.map_part_closed = true;
                    } else {
                        self.sync_related();
                    }
                }
            }
            n::DidSaveTextDocument::METHOD => {
                let Some(p) = serde_json::from_value::<DidSaveTextDocumentParams>(not.params).ok() else {
                    return;
                };
                let is_map = self
                    .docs
                    .get(&p.text_document.uri)
                    .is_some_and(|d| d.kind.is_map_part())
                    || uri::to_path(&p.text_document.uri)
                        .and_then(|p| p.canonicalize().ok())
                        .is_some_and(|p| self.map_paths().contains(&p))
                    || is_geojson(p.text_document.uri.as_str());
                if is_map {
                    self.reload_maps();
                }
            }
            n::DidChangeWatchedFiles::METHOD => {
                let changed_yaml = not.params.get("changes").and_then(Value::as_array).is_some_and(|cs| {
                    cs.iter()
                        .filter_map(|c| c.get("uri").and_then(Value::as_str))
                        .any(|u| u.ends_with(".yaml") || u.ends_with(".yml") || is_geojson(u))
                });
                if changed_yaml {
                    self.reload_maps();
                }
            }
            // `initialized`, `$/cancelRequest` (requests are answered in
            // order, before a cancel could arrive), `$/setTrace`,
            // configuration changes and anything unknown: nothing to do.
            _ => {}
        }
    }

    /// Canonical paths of the maps the open documents use.
    fn map_paths(&self) -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = Vec::new();
        for d in self.docs.values() {
            if let Some(m) = d.analysis.as_ref().and_then(|a| a.map.as_ref())
                && let Ok(p) = std::path::Path::new(&m.source.path).canonicalize()
                && !v.contains(&p)
            {
                v.push(p);
            }
        }
        v
    }

    /// A map (or a GeoJSON file a map names) changed on disk: load maps
    /// afresh and re-check every mission and every open map part.
    fn reload_maps(&mut self) {
        self.analyzer.reload_maps();
        self.recheck_map_users();
    }

    fn recheck_map_users(&mut self) {
        for d in self.docs.values_mut() {
            if d.kind.is_mission() || d.kind.is_map_part() {
                d.dirty = true;
            }
        }
    }

    /// Maps are read through the open map and GeoJSON buffers: when one of
    /// them changed (or opened, or closed), every mission and map part is
    /// checked again.
    fn sync_overlay(&mut self) {
        // Only a map part that changed (it is dirty) or closed can change it.
        if !std::mem::take(&mut self.map_part_closed) && !self.docs.values().any(|d| d.dirty && d.kind.is_map_part()) {
            return;
        }
        let mut overlay = Overlay::default();
        for d in self.docs.values() {
            if d.kind.is_map_part()
                && let Some(p) = uri::to_path(&d.canonical)
            {
                overlay.insert(&p, d.text.clone());
            }
        }
        if self.analyzer.set_overlay(overlay) {
            self.recheck_map_users();
        }
    }

    // ------------------------------------------------------------ analysis

    /// Analyses one dirty document and publishes its diagnostics.
    fn analyze(&mut self, uri: &Uri) {
        let Some(doc) = self.docs.get_mut(uri) else { return };
        doc.dirty = false;
        let analyzer = &mut self.analyzer;
        match catch_unwind(AssertUnwindSafe(|| analyzer.analyze(uri, &doc.text, doc.kind))) {
            Ok(a) => {
                let publish = if doc.kind == DocKind::Other {
                    Vec::new()
                } else {
                    a.publish(Some(doc.version))
                };
                doc.analysis = Some(a);
                // Related files are published by `sync_related`.
                if let Some(own) = publish.into_iter().next() {
                    self.publish(own);
                }
            }
            Err(p) => {
                doc.analysis = None;
                let message = format!("internal error analysing {}: {}", uri.as_str(), panic_message(&*p));
                self.log(MessageType::ERROR, message);
            }
        }
    }

    /// Analyses every dirty document.
    fn flush(&mut self) {
        let mut any = false;
        // A YAML file that turned out to be a map is analysed again as one,
        // and then the missions through its buffer.
        for _ in 0..3 {
            self.sync_overlay();
            // Maps, then missions, then GeoJSON files: a GeoJSON document
            // is checked through the map that names it, which the cache
            // learns of only when that map (or a mission on it) is loaded.
            let mut dirty: Vec<(u8, Uri)> = self
                .docs
                .iter()
                .filter(|(_, d)| d.dirty)
                .map(|(u, d)| (analysis_order(d.kind), u.clone()))
                .collect();
            dirty.sort_by_key(|(rank, _)| *rank);
            let dirty: Vec<Uri> = dirty.into_iter().map(|(_, u)| u).collect();
            if dirty.is_empty() {
                break;
            }
            any = true;
            for u in &dirty {
                self.analyze(u);
            }
            self.reclassify();
        }
        if any {
            self.sync_related();
        }
    }

    /// An open YAML document that an open mission uses as its map is a map
    /// document from now on, and an open `.json` document a map names as
    /// its GeoJSON is a GeoJSON document.
    fn reclassify(&mut self) {
        let maps = self.map_paths();
        for d in self.docs.values_mut() {
            let Some(p) = uri::to_path(&d.canonical) else { continue };
            if d.kind == DocKind::YamlMission && maps.contains(&p) {
                d.kind = DocKind::Map;
                d.dirty = true;
            } else if d.kind == DocKind::Other && is_geojson(d.canonical.as_str()) && self.analyzer.is_named_geojson(&p)
            {
                d.kind = DocKind::GeoJson;
                d.dirty = true;
            }
        }
    }

    /// Publishes the diagnostics open missions found on files that are not
    /// open (a broken map), and clears those no longer reported.
    // `lsp_types::Uri` hashes and compares by its text; the cell inside it
    // is a parse cache that does not change either.
    #[allow(clippy::mutable_key_type)]
    fn sync_related(&mut self) {
        let open: Vec<&Uri> = self.docs.values().map(|d| &d.canonical).collect();
        let mut want: HashMap<Uri, Vec<lsp_types::Diagnostic>> = HashMap::new();
        let mut uris: Vec<&Uri> = self.docs.keys().collect();
        // A stable order, so the same file is always reported from the
        // same mission.
        uris.sort();
        for u in uris {
            let Some(a) = self.docs.get(u).and_then(|d| d.analysis.as_ref()) else {
                continue;
            };
            for p in a.publish(None).into_iter().skip(1) {
                if !open.contains(&&p.uri) && !self.docs.contains_key(&p.uri) {
                    want.entry(p.uri).or_insert(p.diagnostics);
                }
            }
        }
        let mut gone: Vec<Uri> = self
            .related
            .keys()
            .filter(|u| !want.contains_key(*u))
            .cloned()
            .collect();
        gone.sort();
        for u in gone {
            self.related.remove(&u);
            if !self.docs.contains_key(&u) && !open.contains(&&u) {
                self.publish(PublishDiagnosticsParams {
                    uri: u,
                    diagnostics: Vec::new(),
                    version: None,
                });
            }
        }
        for (u, diags) in want {
            if self.related.get(&u) != Some(&diags) {
                self.publish(PublishDiagnosticsParams {
                    uri: u.clone(),
                    diagnostics: diags.clone(),
                    version: None,
                });
                self.related.insert(u, diags);
            }
        }
    }
}

/// Whether a URI names a file a map's `geojson:` may name (a map's
/// features may live in one, so saving it changes the map).
fn is_geojson(uri: &str) -> bool {
    let u = uri.to_ascii_lowercase();
    u.ends_with(".geojson") || u.ends_with(".json")
}

/// Where a dirty document comes in a round of analysis (see `flush`).
fn analysis_order(kind: DocKind) -> u8 {
    match kind {
        DocKind::Map => 0,
        DocKind::YamlMission | DocKind::PlainMission => 1,
        DocKind::GeoJson => 2,
        DocKind::Other => 3,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn request(client: &Connection, id: i32, method: &str, params: Value) -> Response {
        client
            .sender
            .send(Request::new(id.into(), method.to_string(), params).into())
            .expect("send");
        loop {
            match client
                .receiver
                .recv_timeout(std::time::Duration::from_secs(10))
                .expect("a reply")
            {
                Message::Response(r) if r.id == id.into() => return r,
                _ => {}
            }
        }
    }

    #[test]
    fn a_panicking_handler_is_an_error_response_and_the_server_goes_on() {
        let (server, client) = Connection::memory();
        let handle = std::thread::spawn(move || serve(&server));
        let init = request(&client, 1, "initialize", json!({ "capabilities": {} }));
        assert!(init.error.is_none());
        client
            .sender
            .send(Notification::new("initialized".into(), json!({})).into())
            .expect("send");
        let failed = request(&client, 2, "guidec/test-panic", Value::Null);
        let err = failed.error.expect("an error");
        assert_eq!(err.code, ErrorCode::InternalError as i32);
        assert!(err.message.contains("a handler failed"), "{}", err.message);
        let hover = request(
            &client,
            3,
            "textDocument/hover",
            json!({ "textDocument": { "uri": "file:///x.yaml" }, "position": { "line": 0, "character": 0 } }),
        );
        assert!(hover.error.is_none(), "{hover:?}");
        assert!(request(&client, 4, "shutdown", Value::Null).error.is_none());
        client
            .sender
            .send(Notification::new("exit".into(), Value::Null).into())
            .expect("send");
        assert_eq!(handle.join().expect("server thread"), 0);
    }

    #[test]
    fn incremental_changes_convert_utf16_positions() {
        let mut t = "a🚤b\nçx".to_string();
        let at = |line, character| lsp_types::Position { line, character };
        let change = |s, e, text: &str| TextDocumentContentChangeEvent {
            range: Some(lsp_types::Range { start: s, end: e }),
            range_length: None,
            text: text.into(),
        };
        // After the boat (two units): before `b`.
        apply_change(&mut t, change(at(0, 3), at(0, 4), "B"));
        assert_eq!(t, "a🚤B\nçx");
        // Inside the surrogate pair: the boat's start.
        apply_change(&mut t, change(at(0, 2), at(0, 2), "_"));
        assert_eq!(t, "a_🚤B\nçx");
        // Past the end of the line and of the text.
        apply_change(&mut t, change(at(1, 9), at(7, 0), "!"));
        assert_eq!(t, "a_🚤B\nçx!");
        // A reversed range is the same range.
        apply_change(&mut t, change(at(1, 1), at(0, 0), ""));
        assert_eq!(t, "x!");
    }
}
