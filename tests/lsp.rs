//! `guidec lsp` end to end: the built binary spoken to over stdio with
//! `Content-Length` framed JSON-RPC, as an editor would. A small client
//! reads the server's stdout on its own thread and every wait has a
//! timeout, so a hung server fails the test instead of hanging it.

use guidec::lsp::{Analyzer, DocKind, Settings};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::str::FromStr;
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

const TIMEOUT: Duration = Duration::from_secs(15);

// ---------------------------------------------------------------- client

struct Client {
    child: Child,
    stdin: Option<ChildStdin>,
    rx: Receiver<Value>,
    /// Messages read while waiting for something else.
    inbox: VecDeque<Value>,
    next_id: i64,
}

fn read_message(r: &mut impl BufRead) -> Option<Value> {
    let mut len = None;
    loop {
        let mut line = String::new();
        if r.read_line(&mut line).ok()? == 0 {
            return None;
        }
        let line = line.trim_end();
        if line.is_empty() {
            break;
        }
        if let Some(v) = line.strip_prefix("Content-Length: ") {
            len = v.parse::<usize>().ok();
        }
    }
    let mut body = vec![0; len?];
    r.read_exact(&mut body).ok()?;
    serde_json::from_slice(&body).ok()
}

impl Client {
    fn start() -> Client {
        let mut child = Command::new(env!("CARGO_BIN_EXE_guidec"))
            .arg("lsp")
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("guidec lsp starts");
        let stdout = child.stdout.take().expect("stdout");
        let stdin = child.stdin.take();
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            let mut r = BufReader::new(stdout);
            while let Some(v) = read_message(&mut r) {
                if tx.send(v).is_err() {
                    break;
                }
            }
        });
        Client {
            child,
            stdin,
            rx,
            inbox: VecDeque::new(),
            next_id: 1,
        }
    }

    fn initialized() -> Client {
        let mut c = Client::start();
        let root = uri_of(Path::new(env!("CARGO_MANIFEST_DIR")));
        let resp = c.request(
            "initialize",
            json!({ "processId": null, "rootUri": root, "capabilities": {} }),
        );
        let caps = &resp["result"]["capabilities"];
        assert_eq!(caps["positionEncoding"], "utf-16", "{resp}");
        assert_eq!(caps["hoverProvider"], true, "{resp}");
        c.notify("initialized", json!({}));
        c
    }

    fn write_raw(&mut self, body: &[u8]) {
        let stdin = self.stdin.as_mut().expect("stdin open");
        let mut frame = format!("Content-Length: {}\r\n\r\n", body.len()).into_bytes();
        frame.extend_from_slice(body);
        stdin.write_all(&frame).expect("write to server");
        stdin.flush().expect("flush");
    }

    fn send(&mut self, v: Value) {
        self.write_raw(v.to_string().as_bytes());
    }

    fn notify(&mut self, method: &str, params: Value) {
        self.send(json!({ "jsonrpc": "2.0", "method": method, "params": params }));
    }

    /// Next message satisfying `pred`, from the inbox or the server;
    /// others are kept in the inbox. Panics after [`TIMEOUT`].
    fn wait_for(&mut self, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
        if let Some(i) = self.inbox.iter().position(&pred) {
            return self.inbox.remove(i).expect("index");
        }
        let deadline = Instant::now() + TIMEOUT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(v) if pred(&v) => return v,
                Ok(v) => self.inbox.push_back(v),
                Err(RecvTimeoutError::Timeout) => panic!("timed out waiting for {what}; got {:?}", self.inbox),
                Err(RecvTimeoutError::Disconnected) => {
                    panic!("server closed stdout while waiting for {what}; got {:?}", self.inbox)
                }
            }
        }
    }

    fn request(&mut self, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        self.send(json!({ "jsonrpc": "2.0", "id": id, "method": method, "params": params }));
        self.wait_for(&format!("the response to {method}"), |v| {
            v["id"] == id && v.get("method").is_none()
        })
    }

    fn diagnostics(&mut self, uri: &str) -> Vec<Value> {
        self.diagnostics_where(uri, |_| true)
    }

    fn diagnostics_where(&mut self, uri: &str, pred: impl Fn(&Value) -> bool) -> Vec<Value> {
        let v = self.wait_for(&format!("diagnostics for {uri}"), |v| {
            v["method"] == "textDocument/publishDiagnostics" && v["params"]["uri"] == uri && pred(&v["params"])
        });
        v["params"]["diagnostics"].as_array().cloned().unwrap_or_default()
    }

    /// The last diagnostics published for `uri` among the messages already
    /// received (all of them, once a later request has been answered),
    /// taking every publish for it out of the inbox.
    fn last_diagnostics(&mut self, uri: &str) -> Option<Vec<Value>> {
        let mut last = None;
        self.inbox.retain(|v| {
            let mine = v["method"] == "textDocument/publishDiagnostics" && v["params"]["uri"] == uri;
            if mine {
                last = v["params"]["diagnostics"].as_array().cloned();
            }
            !mine
        });
        last
    }

    fn open(&mut self, uri: &str, language: &str, text: &str) {
        self.notify(
            "textDocument/didOpen",
            json!({ "textDocument": { "uri": uri, "languageId": language, "version": 1, "text": text } }),
        );
    }

    fn at(&mut self, method: &str, uri: &str, line: u32, character: u32) -> Value {
        self.request(
            method,
            json!({ "textDocument": { "uri": uri }, "position": { "line": line, "character": character } }),
        )
    }

    /// Closes stdin and waits for the process to end.
    fn wait_exit(&mut self) -> ExitStatus {
        self.stdin.take();
        let deadline = Instant::now() + TIMEOUT;
        loop {
            if let Some(s) = self.child.try_wait().expect("wait") {
                return s;
            }
            assert!(Instant::now() < deadline, "server did not exit");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn shutdown_and_exit(&mut self) -> ExitStatus {
        let resp = self.request("shutdown", Value::Null);
        assert!(resp.get("error").is_none(), "{resp}");
        assert_eq!(resp["result"], Value::Null);
        self.notify("exit", Value::Null);
        self.wait_exit()
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

// --------------------------------------------------------------- helpers

fn uri_of(path: &Path) -> String {
    guidec::lsp::uri::from_path(path)
        .expect("file uri")
        .as_str()
        .to_string()
}

/// A document URI in a folder that need not exist (the server reads open
/// documents from the editor, not the disk).
fn doc_uri(name: &str) -> String {
    uri_of(&std::env::temp_dir().join("guidec-lsp-test").join(name))
}

/// UTF-16 position of a byte offset, counted independently of the crate.
fn utf16(text: &str, offset: usize) -> (u32, u32) {
    let before = &text[..offset];
    let line = before.matches('\n').count() as u32;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (line, before[line_start..].encode_utf16().count() as u32)
}

fn range_of(d: &Value) -> (u64, u64, u64, u64) {
    let r = &d["range"];
    let n = |v: &Value| v.as_u64().expect("number");
    (
        n(&r["start"]["line"]),
        n(&r["start"]["character"]),
        n(&r["end"]["line"]),
        n(&r["end"]["character"]),
    )
}

fn labels(items: &Value) -> Vec<String> {
    let list = items
        .as_array()
        .or_else(|| items["items"].as_array())
        .cloned()
        .unwrap_or_default();
    list.iter()
        .filter_map(|i| i["label"].as_str().map(str::to_string))
        .collect()
}

fn invalid(name: &str) -> String {
    std::fs::read_to_string(Path::new("missions/invalid").join(name)).expect("mission")
}

// ----------------------------------------------------------------- tests

#[test]
fn diagnostics_hover_completion_definition_on_an_invalid_mission() {
    let mut c = Client::initialized();
    let uri = doc_uri("x.yaml");
    let text = invalid("unknown-landmark.yaml");
    c.open(&uri, "yaml", &text);

    // The same diagnostic as `guidec check`, at the exact range of
    // `the centrl fountain` on line 4 (0-based 3), characters 12..31.
    let diags = c.diagnostics(&uri);
    assert_eq!(diags.len(), 1, "{diags:?}");
    let d = &diags[0];
    assert_eq!(d["code"], "unknown-landmark");
    assert_eq!(d["severity"], 1);
    assert_eq!(d["source"], "guidec");
    assert_eq!(range_of(d), (3, 12, 3, 31));
    let msg = d["message"].as_str().unwrap_or("");
    assert!(
        msg.starts_with("map `lake` has no landmark or region called `centrl fountain`"),
        "{msg}"
    );
    assert!(
        msg.ends_with("help: did you mean `central fountain` or `left fountain`?"),
        "{msg}"
    );
    assert_eq!(d["relatedInformation"][0]["message"], "unknown name");
    assert_eq!(d["relatedInformation"][0]["location"]["uri"], uri.as_str());

    // A quick fix from "did you mean", keeping the article.
    let actions = c.request(
        "textDocument/codeAction",
        json!({ "textDocument": { "uri": uri }, "range": d["range"], "context": { "diagnostics": [] } }),
    );
    let first = &actions["result"][0];
    assert_eq!(first["title"], "Replace with `the central fountain`", "{actions}");
    let edit = &first["edit"]["changes"][uri.as_str()][0];
    assert_eq!(edit["newText"], "the central fountain");

    // Hover on `the dock` (line 3: "task: Go to the centrl fountain and then return to the dock.").
    let line3 = text.lines().nth(3).expect("line 3");
    let dock_col = line3.find("the dock").expect("the dock") as u32 + 5;
    let hover = c.at("textDocument/hover", &uri, 3, dock_col);
    let value = hover["result"]["contents"]["value"].as_str().unwrap_or("").to_string();
    assert!(value.contains("dock `dock`"), "{hover}");
    assert!(value.contains("map.yaml"), "{hover}");
    assert_eq!(hover["result"]["range"]["start"]["character"], dock_col - 5);

    // Completion: the map's names and aliases, verbs, region phrases.
    let comp = c.at("textDocument/completion", &uri, 3, 12);
    let names = labels(&comp["result"]);
    for want in [
        "central fountain",
        "left fountain",
        "dock",
        "pier",
        "go around",
        "visit",
        "avoid",
        "north half",
        "top-right quadrant",
    ] {
        assert!(names.iter().any(|n| n == want), "no `{want}` in {names:?}");
    }
    // ... replacing what was typed: at `the cen|trl`, `central fountain` replaces `cen`.
    let comp = c.at("textDocument/completion", &uri, 3, 19);
    let items = comp["result"].as_array().cloned().unwrap_or_default();
    let central = items
        .iter()
        .find(|i| i["label"] == "central fountain")
        .expect("central fountain");
    assert_eq!(central["textEdit"]["range"]["start"]["character"], 16, "{central}");
    assert_eq!(central["textEdit"]["range"]["end"]["character"], 19, "{central}");
    // ... and YAML keys at the start of a line.
    let comp = c.at("textDocument/completion", &uri, 1, 0);
    assert!(labels(&comp["result"]).contains(&"constraints".to_string()), "{comp}");

    // Go to definition: the dock's `name:` in the map file.
    let def = c.at("textDocument/definition", &uri, 3, dock_col);
    let loc = &def["result"][0];
    let map_path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("maps/lake/map.yaml")
        .canonicalize()
        .expect("map");
    assert_eq!(loc["uri"], uri_of(&map_path), "{def}");
    let map_text = std::fs::read_to_string(&map_path).expect("map");
    let name_line = map_text
        .lines()
        .position(|l| l.trim() == "- name: dock")
        .expect("dock entry") as u64;
    assert_eq!(range_of(loc).0, name_line, "{def}");
    let line = map_text.lines().nth(name_line as usize).unwrap_or("");
    assert_eq!(range_of(loc).1 as usize, line.find("dock").unwrap_or(0), "{def}");

    // A change that fixes the mission clears the diagnostics.
    let fixed = text.replace("centrl", "central");
    c.notify(
        "textDocument/didChange",
        json!({ "textDocument": { "uri": uri, "version": 2 }, "contentChanges": [{ "text": fixed }] }),
    );
    let diags = c.diagnostics_where(&uri, |p| p["version"] == 2);
    assert!(diags.is_empty(), "{diags:?}");

    // Closing clears them too (and an unknown landmark again first).
    c.notify(
        "textDocument/didChange",
        json!({ "textDocument": { "uri": uri, "version": 3 }, "contentChanges": [{ "text": text }] }),
    );
    assert_eq!(c.diagnostics_where(&uri, |p| p["version"] == 3).len(), 1);
    c.notify("textDocument/didClose", json!({ "textDocument": { "uri": uri } }));
    assert!(c.diagnostics_where(&uri, |p| p["version"].is_null()).is_empty());

    assert_eq!(c.shutdown_and_exit().code(), Some(0));
}

#[test]
fn ranges_after_non_ascii_text_count_utf16_units() {
    let mut c = Client::initialized();
    let uri = doc_uri("unicode.mission");
    let text = "Gö tö the dock 🚤. Go to the centrl fountain, then visit the dock.\n";
    c.open(&uri, "mission", text);
    let diags = c.diagnostics(&uri);
    let codes: Vec<&str> = diags.iter().filter_map(|d| d["code"].as_str()).collect();
    assert_eq!(codes, ["unsupported-phrase", "unknown-landmark"], "{diags:?}");
    // `the centrl fountain` starts after 24 characters, one of them the
    // boat (two UTF-16 units): character 25.
    let start = text.find("the centrl").expect("offset");
    assert_eq!(utf16(text, start), (0, 25));
    assert_eq!(range_of(&diags[1]), (0, 25, 0, 44));
    // `Gö` is two UTF-16 units (three bytes).
    assert_eq!(range_of(&diags[0]).3, 2);

    // Hover on the second `the dock`, after the emoji.
    let dock = text.rfind("the dock").expect("dock");
    let (line, col) = utf16(text, dock + 4);
    let hover = c.at("textDocument/hover", &uri, line, col);
    assert!(
        hover["result"]["contents"]["value"]
            .as_str()
            .unwrap_or("")
            .contains("dock `dock`"),
        "{hover}"
    );
    assert_eq!(hover["result"]["range"]["start"]["character"], utf16(text, dock).1);

    // An incremental change with UTF-16 positions after the emoji:
    // `centrl` (characters 29..35) → `central`.
    let (l, s) = utf16(text, start + 4);
    c.notify(
        "textDocument/didChange",
        json!({ "textDocument": { "uri": uri, "version": 2 }, "contentChanges": [
            { "range": { "start": { "line": l, "character": s }, "end": { "line": l, "character": s + 6 } }, "text": "central" }
        ] }),
    );
    let diags = c.diagnostics_where(&uri, |p| p["version"] == 2);
    let codes: Vec<&str> = diags.iter().filter_map(|d| d["code"].as_str()).collect();
    assert_eq!(codes, ["unsupported-phrase"], "{diags:?}");
    assert_eq!(c.shutdown_and_exit().code(), Some(0));
}

/// The server-independent model of an LSP position → byte offset: past
/// the line end clamps to the line end (before a `\r\n`), inside a
/// surrogate pair to the start of the character, past the last line to
/// the end of the text.
fn model_offset(text: &str, line: u32, col: u32) -> usize {
    let mut start = 0;
    for _ in 0..line {
        match text[start..].find('\n') {
            Some(i) => start += i + 1,
            None => return text.len(),
        }
    }
    let end = text[start..].find('\n').map_or(text.len(), |i| start + i);
    let content = text[start..end].strip_suffix('\r').unwrap_or(&text[start..end]);
    let mut units = 0;
    for (i, ch) in content.char_indices() {
        let w = ch.len_utf16() as u32;
        if units + w > col {
            return start + i;
        }
        units += w;
    }
    start + content.len()
}

fn random_position(rng: &mut ChaCha8Rng, text: &str) -> (u32, u32) {
    let lines: Vec<&str> = text.split('\n').collect();
    let line = rng.random_range(0..lines.len() as u32 + 2);
    let width = lines.get(line as usize).map_or(0, |l| l.encode_utf16().count() as u32);
    (line, rng.random_range(0..width + 4))
}

#[test]
fn a_thousand_random_edits_do_not_crash_the_server() {
    const PIECES: &[&str] = &[
        "dock",
        " the ",
        "🚤",
        "ö",
        "\n",
        "𝄞",
        ", then ",
        "visit (40, 25)",
        ".",
        "",
        "é",
        "map: lake\n",
        "go around the central fountain",
        "\r\n",
        "task: ",
        "  - ",
        "\"",
        ":",
        "avoid the north half",
        "日本",
        "\t",
        "(",
        "fountain",
    ];
    let mut c = Client::initialized();
    let docs = [
        (doc_uri("random.mission"), "mission", DocKind::PlainMission),
        (doc_uri("random.yaml"), "yaml", DocKind::YamlMission),
    ];
    let mut texts = [
        "map: lake\nStart at the dock 🚤, then go around the left fountain.\n".to_string(),
        invalid("unknown-landmark.yaml"),
    ];
    for (i, (uri, lang, _)) in docs.iter().enumerate() {
        c.open(uri, lang, &texts[i]);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(0x6775_6964_6563);
    let mut versions = [1, 1];
    for step in 0..1000 {
        let which = rng.random_range(0..2);
        let text = &mut texts[which];
        let mut insert = String::new();
        for _ in 0..rng.random_range(0..4) {
            insert.push_str(PIECES[rng.random_range(0..PIECES.len())]);
        }
        versions[which] += 1;
        let change = if rng.random_bool(0.02) {
            *text = insert.clone();
            json!({ "text": insert })
        } else {
            // Mostly typing (an insertion or a short replacement on one
            // line), sometimes a range anywhere, sometimes reversed.
            let a = random_position(&mut rng, text);
            let mut b = if rng.random_bool(0.8) {
                (a.0, a.1 + rng.random_range(0..3))
            } else {
                random_position(&mut rng, text)
            };
            let mut a = a;
            if a > b && rng.random_bool(0.9) {
                std::mem::swap(&mut a, &mut b);
            }
            let (x, y) = (model_offset(text, a.0, a.1), model_offset(text, b.0, b.1));
            text.replace_range(x.min(y)..x.max(y), &insert);
            json!({ "range": { "start": { "line": a.0, "character": a.1 }, "end": { "line": b.0, "character": b.1 } }, "text": insert })
        };
        c.notify(
            "textDocument/didChange",
            json!({ "textDocument": { "uri": docs[which].0, "version": versions[which] }, "contentChanges": [change] }),
        );
        // Every tenth edit, requests at random positions (inside surrogate
        // pairs, past line ends) force an analysis of the text as it is.
        if step % 10 == 0 {
            let (line, col) = random_position(&mut rng, &texts[which]);
            for method in [
                "textDocument/hover",
                "textDocument/completion",
                "textDocument/definition",
            ] {
                let resp = c.at(method, &docs[which].0, line, col);
                assert!(resp.get("error").is_none(), "{method} after edit {step}: {resp}");
            }
        }
    }
    // Still alive: a hover is answered (with a result, possibly null).
    for (i, (uri, _, kind)) in docs.iter().enumerate() {
        let hover = c.at("textDocument/hover", uri, 0, 0);
        assert!(hover.get("error").is_none(), "{hover}");
        // The server's text is the model's: its last diagnostics are the
        // ones the same analysis gives on the model text.
        let version = versions[i];
        let got = c.diagnostics_where(uri, |p| p["version"] == version);
        let parsed = lsp_types::Uri::from_str(uri).expect("uri");
        let want = Analyzer::new(Settings::default())
            .analyze(&parsed, &texts[i], *kind)
            .lsp_diagnostics();
        assert_eq!(
            Value::Array(got),
            serde_json::to_value(want).expect("json"),
            "text: {:?}",
            texts[i]
        );
    }
    assert_eq!(c.shutdown_and_exit().code(), Some(0));
}

#[test]
fn a_broken_map_gets_its_diagnostics_on_the_map_file() {
    let dir = std::env::temp_dir().join(format!("guidec-lsp-broken-map-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("swamp")).expect("temp dir");
    let dir = dir.canonicalize().expect("canonical");
    // The lake's files (its images), with a broken `map.yaml`.
    for e in std::fs::read_dir("maps/lake").expect("maps/lake").flatten() {
        std::fs::copy(e.path(), dir.join("swamp").join(e.file_name())).expect("copy");
    }
    let map_file = dir.join("swamp/map.yaml");
    std::fs::write(&map_file, "name: swamp\nresolution: [\n").expect("write map");
    let mut c = Client::initialized();
    let uri = uri_of(&dir.join("m.yaml"));
    c.open(&uri, "yaml", "mission: m\nmap: swamp/map.yaml\ntask: Go to the dock.\n");
    let own = c.diagnostics(&uri);
    assert_eq!(
        own.first().map(|d| d["code"].clone()),
        Some(json!("invalid-map")),
        "{own:?}"
    );
    let map_uri = uri_of(&map_file);
    let on_map = c.diagnostics(&map_uri);
    assert!(!on_map.is_empty());
    assert!(on_map.iter().all(|d| d["code"] == "invalid-map"), "{on_map:?}");
    // Opened in the editor, the map is checked as a map, from the buffer.
    let lake = std::fs::read_to_string("maps/lake/map.yaml").expect("lake");
    c.open(&map_uri, "yaml", &lake);
    let own = c.diagnostics_where(&map_uri, |p| p["version"] == 1);
    assert!(own.is_empty(), "{own:?}");
    c.notify(
        "textDocument/didChange",
        json!({ "textDocument": { "uri": map_uri, "version": 2 }, "contentChanges": [{ "text": "name: swamp\n" }] }),
    );
    let own = c.diagnostics_where(&map_uri, |p| p["version"] == 2);
    assert!(
        !own.is_empty() && own.iter().all(|d| d["code"] == "invalid-map"),
        "{own:?}"
    );
    // Closed again, the mission's report on the file on disk is back.
    c.notify("textDocument/didClose", json!({ "textDocument": { "uri": map_uri } }));
    assert!(c.diagnostics(&map_uri).is_empty());
    assert!(!c.diagnostics(&map_uri).is_empty());
    // Closing the mission clears the map's diagnostics.
    c.notify("textDocument/didClose", json!({ "textDocument": { "uri": uri } }));
    assert!(c.diagnostics(&map_uri).is_empty());
    assert_eq!(c.shutdown_and_exit().code(), Some(0));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_broken_geojson_gets_its_diagnostics_on_the_geojson_file() {
    let dir = std::env::temp_dir().join(format!("guidec-lsp-broken-geojson-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("pond")).expect("temp dir");
    let dir = dir.canonicalize().expect("canonical");
    let map = "name: pond\nsize_px: [224, 224]\nresolution: 0.5\norigin: { lat: 25.7, lon: -80.3 }\n\
               water: [[10, 10], [100, 10], [100, 100], [10, 100]]\ngeojson: f.geojson\n";
    let map_file = dir.join("pond/map.yaml");
    std::fs::write(&map_file, map).expect("write map");
    let gj_file = dir.join("pond/f.geojson");
    std::fs::write(
        &gj_file,
        "{\"type\": \"FeatureCollection\", \"features\": [\n  {\"type\": \"Feature\", \"properties\": {\"name\": \"b\", \"kind\": \"bouy\"},\n   \"geometry\": {\"type\": \"Point\", \"coordinates\": [-80.2995, 25.7004]}}\n]}\n",
    )
    .expect("write geojson");
    let mut c = Client::initialized();
    let uri = uri_of(&dir.join("m.yaml"));
    c.open(&uri, "yaml", "mission: m\nmap: pond/map.yaml\ntask: Go to (50, 50).\n");
    let own = c.diagnostics(&uri);
    assert_eq!(
        own.first().map(|d| d["code"].clone()),
        Some(json!("invalid-map")),
        "{own:?}"
    );
    let gj_uri = uri_of(&gj_file);
    let on_gj = c.diagnostics(&gj_uri);
    assert_eq!(on_gj.len(), 1, "{on_gj:?}");
    assert!(
        on_gj[0]["message"]
            .as_str()
            .is_some_and(|m| m.starts_with("unknown feature kind `bouy`\nhelp: kinds are dock,")),
        "{on_gj:?}"
    );
    // `"bouy"` on line 1 (0-based), from its opening quote.
    assert_eq!(
        on_gj[0]["range"],
        json!({ "start": { "line": 1, "character": 58 }, "end": { "line": 1, "character": 64 } })
    );
    let on_map = c.diagnostics(&uri_of(&map_file));
    assert!(
        on_map.iter().any(|d| d["message"]
            .as_str()
            .is_some_and(|m| m.starts_with("f.geojson has 1 problem\n"))),
        "{on_map:?}"
    );
    // The map opened in the editor reports the GeoJSON's problems too.
    let map_uri = uri_of(&map_file);
    c.open(&map_uri, "yaml", map);
    let own = c.diagnostics_where(&map_uri, |p| p["version"] == 1);
    assert_eq!(own.len(), 1, "{own:?}");
    // The GeoJSON fixed and saved: the mission, the map and the GeoJSON
    // file are clean again.
    std::fs::write(
        &gj_file,
        "{\"type\": \"FeatureCollection\", \"features\": [\n  {\"type\": \"Feature\", \"properties\": {\"name\": \"b\", \"kind\": \"buoy\"},\n   \"geometry\": {\"type\": \"Point\", \"coordinates\": [-80.2995, 25.7004]}}\n]}\n",
    )
    .expect("write geojson");
    c.notify("textDocument/didSave", json!({ "textDocument": { "uri": gj_uri } }));
    let clean = |p: &Value| p["diagnostics"] == json!([]);
    assert!(c.diagnostics_where(&uri, clean).is_empty());
    assert!(c.diagnostics_where(&map_uri, clean).is_empty());
    assert!(c.diagnostics_where(&gj_uri, clean).is_empty());
    // And the mission can name the GeoJSON's buoy.
    c.notify(
        "textDocument/didChange",
        json!({ "textDocument": { "uri": uri, "version": 2 }, "contentChanges": [{ "text": "mission: m\nmap: pond/map.yaml\ntask: Go to the b.\n" }] }),
    );
    assert!(c.diagnostics_where(&uri, |p| p["version"] == 2).is_empty());
    // Its definition is the feature's name in the GeoJSON file.
    let def = c.at("textDocument/definition", &uri, 2, 16);
    assert_eq!(def["result"][0]["uri"], json!(gj_uri), "{def}");
    assert_eq!(
        def["result"][0]["range"],
        json!({ "start": { "line": 1, "character": 45 }, "end": { "line": 1, "character": 48 } }),
        "{def}"
    );
    let hover = c.at("textDocument/hover", &uri, 2, 16);
    let value = hover["result"]["contents"]["value"].as_str().unwrap_or("").to_string();
    assert!(value.contains("f.geojson` line 2"), "{hover}");
    c.notify("textDocument/didClose", json!({ "textDocument": { "uri": uri } }));
    c.notify("textDocument/didClose", json!({ "textDocument": { "uri": map_uri } }));
    assert_eq!(c.shutdown_and_exit().code(), Some(0));
    let _ = std::fs::remove_dir_all(&dir);
}

const POND_MAP: &str = "name: pond\nsize_px: [224, 224]\nresolution: 0.5\norigin: { lat: 25.7, lon: -80.3 }\n\
                        water: [[10, 10], [100, 10], [100, 100], [10, 100]]\ngeojson: f.geojson\n";

/// The pond's GeoJSON: one feature named `b` of the given kind, after
/// `lead` (blank lines move it down).
fn pond_geojson(lead: &str, kind: &str) -> String {
    format!(
        "{lead}{{\"type\": \"FeatureCollection\", \"features\": [\n  {{\"type\": \"Feature\", \"properties\": {{\"name\": \"b\", \"kind\": \"{kind}\"}},\n   \"geometry\": {{\"type\": \"Point\", \"coordinates\": [-80.2995, 25.7004]}}}}\n]}}\n"
    )
}

/// A pond map with a GeoJSON file in a fresh folder; returns the folder.
fn pond(name: &str, geojson_kind: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("guidec-lsp-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("pond")).expect("temp dir");
    let dir = dir.canonicalize().expect("canonical");
    std::fs::write(dir.join("pond/map.yaml"), POND_MAP).expect("write map");
    std::fs::write(dir.join("pond/f.geojson"), pond_geojson("", geojson_kind)).expect("write geojson");
    dir
}

fn change(c: &mut Client, uri: &str, version: i32, text: &str) {
    c.notify(
        "textDocument/didChange",
        json!({ "textDocument": { "uri": uri, "version": version }, "contentChanges": [{ "text": text }] }),
    );
}

#[test]
fn missions_are_checked_against_the_open_map_and_geojson_buffers() {
    let dir = pond("buffers", "buoy");
    let gj_file = dir.join("pond/f.geojson");
    let on_disk = std::fs::read_to_string(&gj_file).expect("read");
    let mut c = Client::initialized();
    let uri = uri_of(&dir.join("m.yaml"));
    c.open(&uri, "yaml", "mission: m\nmap: pond/map.yaml\ntask: Go to the b.\n");
    assert!(c.diagnostics(&uri).is_empty());
    let clean = |p: &Value| p["diagnostics"] == json!([]);
    let broken = |p: &Value| p["diagnostics"] != json!([]);

    // The GeoJSON open, then broken in the editor but not saved: the
    // GeoJSON's own diagnostics follow its buffer, with its version, and
    // the mission's map is the one the editor shows.
    let gj_uri = uri_of(&gj_file);
    c.open(&gj_uri, "json", &on_disk);
    assert!(c.diagnostics_where(&gj_uri, |p| p["version"] == 1).is_empty());
    change(&mut c, &gj_uri, 2, &pond_geojson("", "bouy"));
    let on_gj = c.diagnostics_where(&gj_uri, |p| p["version"] == 2);
    assert_eq!(on_gj.len(), 1, "{on_gj:?}");
    assert!(
        on_gj[0]["message"]
            .as_str()
            .is_some_and(|m| m.starts_with("unknown feature kind `bouy`")),
        "{on_gj:?}"
    );
    assert_eq!(
        on_gj[0]["range"],
        json!({ "start": { "line": 1, "character": 58 }, "end": { "line": 1, "character": 64 } })
    );
    let own = c.diagnostics_where(&uri, broken);
    assert_eq!(own[0]["code"], json!("invalid-map"), "{own:?}");
    assert_eq!(
        std::fs::read_to_string(&gj_file).expect("read"),
        on_disk,
        "nothing was saved"
    );

    // Mended in the buffer, two lines lower: clean without a save, and the
    // definition of `b` is where the buffer has it.
    change(&mut c, &gj_uri, 3, &pond_geojson("\n\n", "buoy"));
    assert!(c.diagnostics_where(&gj_uri, |p| p["version"] == 3).is_empty());
    assert!(c.diagnostics_where(&uri, clean).is_empty());
    let def = c.at("textDocument/definition", &uri, 2, 16);
    assert_eq!(def["result"][0]["uri"], json!(gj_uri), "{def}");
    assert_eq!(
        def["result"][0]["range"]["start"],
        json!({ "line": 3, "character": 45 }),
        "{def}"
    );

    // Closed without saving: the mission is checked against the disk
    // again, where `b` is two lines higher.
    c.notify("textDocument/didClose", json!({ "textDocument": { "uri": gj_uri } }));
    assert!(c.diagnostics_where(&gj_uri, clean).is_empty());
    let def = c.at("textDocument/definition", &uri, 2, 16);
    assert_eq!(
        def["result"][0]["range"]["start"],
        json!({ "line": 1, "character": 45 }),
        "{def}"
    );

    // The map file's buffer: a feature added there, unsaved, can be named
    // by the mission; closing the map without saving takes it away.
    change(&mut c, &uri, 2, "mission: m\nmap: pond/map.yaml\ntask: Go to the c.\n");
    let own = c.diagnostics_where(&uri, |p| p["version"] == 2);
    assert_eq!(own[0]["code"], json!("unknown-landmark"), "{own:?}");
    let map_uri = uri_of(&dir.join("pond/map.yaml"));
    c.open(&map_uri, "yaml", POND_MAP);
    assert!(c.diagnostics_where(&map_uri, |p| p["version"] == 1).is_empty());
    let with_c = format!("{POND_MAP}features:\n  - name: c\n    kind: buoy\n    point: [50, 50]\n");
    change(&mut c, &map_uri, 2, &with_c);
    assert!(c.diagnostics_where(&map_uri, |p| p["version"] == 2).is_empty());
    assert!(c.diagnostics_where(&uri, clean).is_empty());
    c.notify("textDocument/didClose", json!({ "textDocument": { "uri": map_uri } }));
    let own = c.diagnostics_where(&uri, broken);
    assert_eq!(own[0]["code"], json!("unknown-landmark"), "{own:?}");
    assert_eq!(
        std::fs::read_to_string(dir.join("pond/map.yaml")).expect("read"),
        POND_MAP
    );
    assert_eq!(c.shutdown_and_exit().code(), Some(0));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_open_geojson_is_checked_by_the_map_in_its_folder_or_on_its_own() {
    // Nothing else open: the map beside it checks it.
    let dir = pond("alone", "bouy");
    let gj_file = dir.join("pond/f.geojson");
    let mut c = Client::initialized();
    let gj_uri = uri_of(&gj_file);
    c.open(&gj_uri, "json", &pond_geojson("", "bouy"));
    let on_gj = c.diagnostics_where(&gj_uri, |p| p["version"] == 1);
    assert_eq!(on_gj.len(), 1, "{on_gj:?}");
    assert_eq!(on_gj[0]["code"], json!("invalid-map"), "{on_gj:?}");
    // Mended in the editor and saved: clean.
    std::fs::write(&gj_file, pond_geojson("", "buoy")).expect("write");
    change(&mut c, &gj_uri, 2, &pond_geojson("", "buoy"));
    c.notify("textDocument/didSave", json!({ "textDocument": { "uri": gj_uri } }));
    assert!(c.diagnostics_where(&gj_uri, |p| p["version"] == 2).is_empty());
    // A GeoJSON no known map names is checked on its own: its JSON, its
    // features' kinds, a name used twice within it.
    let lone = uri_of(&dir.join("lone.geojson"));
    c.open(&lone, "json", "{ not json");
    let syntax = c.diagnostics_where(&lone, |p| p["version"] == 1);
    assert_eq!(syntax.len(), 1, "{syntax:?}");
    assert_eq!(syntax[0]["range"]["start"]["character"], 2, "{syntax:?}");
    change(&mut c, &lone, 2, &pond_geojson("\n", "bouy"));
    let kind = c.diagnostics_where(&lone, |p| p["version"] == 2);
    assert_eq!(kind.len(), 1, "{kind:?}");
    assert_eq!(kind[0]["range"]["start"]["line"], 2, "{kind:?}");
    assert!(
        kind[0]["message"].as_str().is_some_and(|m| m.contains("`bouy`")),
        "{kind:?}"
    );
    change(&mut c, &lone, 3, &pond_geojson("", "buoy"));
    assert!(c.diagnostics_where(&lone, |p| p["version"] == 3).is_empty());
    let twice = pond_geojson("", "buoy").replace("\n]}", ",\n  {\"type\": \"Feature\", \"properties\": {\"name\": \"B\", \"kind\": \"buoy\"}, \"geometry\": {\"type\": \"Point\", \"coordinates\": [-80.2996, 25.7004]}}\n]}");
    assert_ne!(twice, pond_geojson("", "buoy"));
    change(&mut c, &lone, 4, &twice);
    let dup = c.diagnostics_where(&lone, |p| p["version"] == 4);
    assert_eq!(dup.len(), 1, "{dup:?}");
    assert!(
        dup[0]["message"].as_str().is_some_and(|m| m.contains("used twice")),
        "{dup:?}"
    );
    assert_eq!(c.shutdown_and_exit().code(), Some(0));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_messages_get_error_responses_and_the_server_goes_on() {
    let mut c = Client::start();
    // Before initialize: ServerNotInitialized.
    let early = c.request("textDocument/hover", json!({}));
    assert_eq!(early["error"]["code"], -32002, "{early}");
    let root = uri_of(Path::new(env!("CARGO_MANIFEST_DIR")));
    let init = c.request("initialize", json!({ "rootUri": root, "capabilities": {} }));
    assert!(init["result"]["capabilities"].is_object(), "{init}");
    c.notify("initialized", json!({}));

    // An unknown request: MethodNotFound.
    let unknown = c.request("guidec/frobnicate", json!({}));
    assert_eq!(unknown["error"]["code"], -32601, "{unknown}");
    // Invalid parameters: InvalidParams.
    let bad = c.request("textDocument/hover", json!({ "textDocument": 5 }));
    assert_eq!(bad["error"]["code"], -32602, "{bad}");
    // A body that is not JSON: ParseError with a null id.
    c.write_raw(b"{ this is not json");
    let parse = c.wait_for("a parse error", |v| v["error"]["code"] == -32700);
    assert_eq!(parse["id"], Value::Null);
    // JSON that is no message: InvalidRequest.
    c.write_raw(br#"{"jsonrpc":"2.0","id":78,"params":[]}"#);
    let invalid = c.wait_for("an invalid request", |v| v["error"]["code"] == -32600);
    assert_eq!(invalid["id"], 78, "{invalid}");
    c.write_raw(br#"{"jsonrpc":"2.0","id":79,"method":7}"#);
    let invalid = c.wait_for("an invalid method", |v| v["error"]["code"] == -32600);
    assert_eq!(invalid["id"], 79, "{invalid}");
    c.write_raw(b"[1, 2]");
    let batch = c.wait_for("a refused batch", |v| v["error"]["code"] == -32600);
    assert_eq!(batch["id"], Value::Null, "{batch}");
    // A request id lsp-server cannot represent.
    c.write_raw(br#"{"jsonrpc":"2.0","id":1.5,"method":"textDocument/hover","params":{}}"#);
    let float = c.wait_for("an invalid id", |v| v["error"]["code"] == -32600 && v["id"].is_null());
    assert!(
        float["error"]["message"].as_str().unwrap_or("").contains("id"),
        "{float}"
    );
    // A header block without Content-Length, then garbage glued to the
    // next frame's header: skipped, and the next request is answered.
    let stdin = c.stdin.as_mut().expect("stdin");
    stdin
        .write_all(b"Content-Type: nothing\r\n\r\n{\"junk\": true}")
        .expect("write");
    stdin.flush().expect("flush");
    let hover = c.at("textDocument/hover", "file:///nowhere.yaml", 0, 0);
    assert_eq!(hover["result"], Value::Null, "{hover}");
    // A request for a document that is not open has a null result.
    let def = c.at("textDocument/definition", "file:///nowhere.yaml", 0, 0);
    assert_eq!(def["result"], Value::Null, "{def}");

    // After shutdown, requests are refused; exit then ends with 0.
    let resp = c.request("shutdown", Value::Null);
    assert_eq!(resp["result"], Value::Null, "{resp}");
    let after = c.request("textDocument/hover", json!({}));
    assert_eq!(after["error"]["code"], -32600, "{after}");
    c.notify("exit", Value::Null);
    assert_eq!(c.wait_exit().code(), Some(0));
}

#[test]
fn exit_without_shutdown_is_exit_code_1() {
    let mut c = Client::initialized();
    c.notify("exit", Value::Null);
    assert_eq!(c.wait_exit().code(), Some(1));
    // Closing stdin without shutdown counts as exit without shutdown too.
    let mut c = Client::initialized();
    assert_eq!(c.wait_exit().code(), Some(1));
}

/// Random edits to an open map and its open GeoJSON, with a mission open
/// that uses them: the server never fails, and at the end every document's
/// diagnostics are what a fresh analysis through the same buffers gives.
#[test]
fn random_edits_to_open_map_and_geojson_buffers_do_not_crash_the_server() {
    const PIECES: &[&str] = &[
        "{",
        "}",
        "[",
        "]",
        ",",
        ":",
        "\"",
        "\n",
        "  - ",
        "name: b\n",
        "kind: buoy",
        "\"kind\": \"dock\"",
        "999",
        "-80.3",
        "25.7",
        "1e308",
        "null",
        "true",
        "🚤",
        "geojson: f.geojson\n",
        "features:\n",
        "\"coordinates\": [",
        "\"type\": \"Polygon\"",
        "radius_m",
        "",
        "日本",
        "\t",
    ];
    let dir = pond("random", "buoy");
    let mut c = Client::initialized();
    let mission = uri_of(&dir.join("m.yaml"));
    let mission_text = "mission: m\nmap: pond/map.yaml\ntask: Go to the b, then go to (50, 50).\n";
    c.open(&mission, "yaml", mission_text);
    let files = [dir.join("pond/map.yaml"), dir.join("pond/f.geojson")];
    let uris = [uri_of(&files[0]), uri_of(&files[1])];
    let originals = [POND_MAP.to_string(), pond_geojson("", "buoy")];
    let mut texts = originals.clone();
    c.open(&uris[0], "yaml", &texts[0]);
    c.open(&uris[1], "json", &texts[1]);
    let mut versions = [1, 1];
    let mut rng = ChaCha8Rng::seed_from_u64(0x6d61_7073);
    let mut valid_maps = 0;
    for step in 0..1000 {
        let which = rng.random_range(0..2);
        let text = &mut texts[which];
        // Now and then back to the file as saved (an undo), so edits are
        // often a few keystrokes away from a valid map.
        let undo = rng.random_bool(0.4);
        if undo {
            *text = originals[which].clone();
        }
        let mut insert = String::new();
        for _ in 0..rng.random_range(0..3) {
            insert.push_str(PIECES[rng.random_range(0..PIECES.len())]);
        }
        // A replacement of a few bytes at a character boundary.
        let mut at = rng.random_range(0..=text.len());
        while !text.is_char_boundary(at) {
            at -= 1;
        }
        let mut end = (at + rng.random_range(0..4)).min(text.len());
        while !text.is_char_boundary(end) {
            end += 1;
        }
        if !undo {
            text.replace_range(at..end, &insert);
        }
        versions[which] += 1;
        change(&mut c, &uris[which], versions[which], text);
        if step % 10 == 0 {
            for method in [
                "textDocument/hover",
                "textDocument/definition",
                "textDocument/completion",
            ] {
                let resp = c.at(method, &mission, 2, 16);
                assert!(resp.get("error").is_none(), "{method} after edit {step}: {resp}");
            }
            // The hover on `b` says where the buoy is while the map holds.
            if c.at("textDocument/hover", &mission, 2, 16)["result"].is_object() {
                valid_maps += 1;
            }
        }
    }
    assert!(
        (10..90).contains(&valid_maps),
        "{valid_maps} of 100 probes found the map valid: the edits should break it often, not always"
    );
    let hover = c.at("textDocument/hover", &mission, 2, 16);
    assert!(hover.get("error").is_none(), "{hover}");
    // A fresh analyzer reading maps through the same two buffers.
    let mut fresh = Analyzer::new(Settings::default());
    let mut overlay = guidec::map::Overlay::default();
    overlay.insert(&files[0], texts[0].clone());
    overlay.insert(&files[1], texts[1].clone());
    fresh.set_overlay(overlay);
    let mut want_of = |uri: &str, text: &str, kind| {
        let parsed = lsp_types::Uri::from_str(uri).expect("uri");
        serde_json::to_value(fresh.analyze(&parsed, text, kind).lsp_diagnostics()).expect("json")
    };
    // Every document's last publish (the mission's version stays 1: the
    // maps' edits re-check it) is the fresh analysis of its text. The
    // hover above was answered after every change was analysed, so those
    // publishes came before its answer.
    let got = c.last_diagnostics(&mission).expect("the mission was published");
    assert_eq!(
        Value::Array(got),
        want_of(&mission, mission_text, DocKind::YamlMission),
        "map: {:?}",
        texts
    );
    for (i, kind) in [DocKind::Map, DocKind::GeoJson].into_iter().enumerate() {
        let got = c.last_diagnostics(&uris[i]).expect("published");
        assert_eq!(
            Value::Array(got),
            want_of(&uris[i], &texts[i], kind),
            "text: {:?}",
            texts[i]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(c.shutdown_and_exit().code(), Some(0));
}

/// An open GeoJSON file that a map in another folder names: once that map
/// is opened too, the GeoJSON is checked through it (here a name the map
/// file also uses), not on its own, whichever order the server happens to
/// hold the two documents in. Before, a round that analysed the GeoJSON
/// first kept its lone check until the next edit.
#[test]
fn an_open_geojson_named_from_another_folder_is_checked_through_that_map() {
    for round in 0..4 {
        let dir = std::env::temp_dir().join(format!("guidec-lsp-far-geojson-{}-{round}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("data")).expect("temp dir");
        std::fs::create_dir_all(dir.join("maps/pond")).expect("temp dir");
        let dir = dir.canonicalize().expect("canonical");
        let gj_file = dir.join("data/f.geojson");
        std::fs::write(&gj_file, pond_geojson("", "buoy")).expect("write geojson");
        let map_text = POND_MAP.replace("geojson: f.geojson", "geojson: ../../data/f.geojson")
            + "features:\n  - name: b\n    kind: fountain\n    circle: { center: [50, 50], radius: 2.0 }\n";
        let map_file = dir.join("maps/pond/map.yaml");
        std::fs::write(&map_file, &map_text).expect("write map");
        let mut c = Client::initialized();
        let gj_uri = uri_of(&gj_file);
        c.open(&gj_uri, "json", &pond_geojson("", "buoy"));
        assert!(
            c.diagnostics_where(&gj_uri, |p| p["version"] == 1).is_empty(),
            "alone it is clean"
        );
        let map_uri = uri_of(&map_file);
        c.open(&map_uri, "yaml", &map_text);
        // a request waits for every pending analysis
        let _ = c.request(
            "textDocument/hover",
            json!({ "textDocument": { "uri": map_uri }, "position": { "line": 0, "character": 0 } }),
        );
        let on_gj = c.last_diagnostics(&gj_uri).expect("the GeoJSON's diagnostics again");
        assert_eq!(on_gj.len(), 1, "round {round}: {on_gj:?}");
        assert!(
            on_gj[0]["message"].as_str().is_some_and(|m| m.contains("used twice")),
            "round {round}: {on_gj:?}"
        );
        assert_eq!(c.shutdown_and_exit().code(), Some(0));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
