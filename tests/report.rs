//! Run reports: the trajectory plot (PNG and SVG) and the HTML report
//! written for a paper mission and a synthetic log, checked pixel by pixel,
//! tag by tag, and in headless Chromium.
//!
//! The browser test needs Debian's `chromium` (`.ci/install-chromium`
//! installs it); `GUIDEC_SKIP_BROWSER=1` skips it where no browser can be
//! installed.

use guidec::map::Map;
use guidec::map::geometry::Vec2;
use guidec::map::render::to_pixel;
use guidec::mission::{self, CheckOptions, MapCache};
use guidec::plan::{Plan, TsumSource};
use guidec::report::log::{ActionRec, EstimateRec, Event, EventKind, LogLine, Summary, TruthRec};
use guidec::report::plot::{self, COLLISION_RGB, FIX_RGB, PATH_RGB, PlotOptions};
use guidec::report::{html, write_outputs, write_outputs_with};
use guidec::world::completion::Verdict;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A comment a user might write: it must come out of the report inert.
const HOSTILE: &str = "# <script>console.error('injected')</script> & \"quoted\" <img src=x onerror=alert(1)>\n";

/// The paper's avoid mission, with a hostile comment line in front.
fn compile() -> (Plan, Map) {
    let text = std::fs::read_to_string("missions/paper/avoid.yaml").unwrap();
    let text = format!("{HOSTILE}{text}");
    let mut maps = MapCache::default();
    let c = mission::check_source(
        "missions/paper/avoid.yaml",
        text.as_bytes(),
        Some(Path::new("missions/paper")),
        &CheckOptions::default(),
        &mut maps,
    );
    let m = c.mission.unwrap_or_else(|| panic!("{:#?}", c.report.diagnostics));
    let map = c.map.unwrap();
    (Plan::compile(m, &map, TsumSource::Reference), (*map).clone())
}

fn line(t: f64, p: Vec2, fix: bool, events: Vec<Event>) -> LogLine {
    LogLine {
        t,
        estimate: EstimateRec {
            x: p.x + 1.5,
            y: p.y - 1.0,
            heading: 0.0,
            speed: 1.0,
            yaw_rate: 0.0,
            r95: 3.0,
        },
        truth: Some(TruthRec {
            x: p.x,
            y: p.y,
            heading: 0.0,
            speed: 1.0,
        }),
        u: 3.0,
        u_tau: 5.0,
        action: ActionRec {
            throttle: 40.0,
            heading: 0.0,
            exact_fix: fix,
        },
        mode: "guided".into(),
        leg: 0,
        fix,
        reward: -0.1,
        events,
    }
}

/// Where things are in the synthetic run.
struct Run {
    lines: Vec<LogLine>,
    fix_at: Vec2,
    collision_at: Vec2,
}

/// A run along a straight transit from the berth north-east, a fix at the
/// fifth decision, a collision at the eighth (reported at a point off the
/// path), and a constraint violation citing the mission text.
fn synthetic(plan: &Plan) -> Run {
    let start = Vec2::new(40.0, 20.5);
    let step = Vec2::new(2.0, 3.0);
    let fix_at = start + step * 4.0;
    let collision_at = Vec2::new(60.0, 40.0);
    let avoid = plan.mission.constraints[0].span;
    let lines = (0..12)
        .map(|i| {
            let p = start + step * i as f64;
            let mut events = Vec::new();
            if i == 7 {
                events.push(Event {
                    kind: EventKind::Collision,
                    message: "hull touched an obstacle".into(),
                    span: None,
                    at: Some([collision_at.x, collision_at.y]),
                });
                events.push(Event {
                    kind: EventKind::ConstraintViolated,
                    message: "came within 1.2 m of the central fountain <b>".into(),
                    span: Some(avoid),
                    at: Some([collision_at.x, collision_at.y]),
                });
            }
            line(i as f64, p, i == 4, events)
        })
        .collect();
    Run {
        lines,
        fix_at,
        collision_at,
    }
}

/// The IR element's kind name ("visit", "avoid", ...), as the evaluator
/// names it.
fn kind_name<T: serde::Serialize>(k: &T) -> String {
    serde_json::to_value(k).unwrap()["type"].as_str().unwrap().to_string()
}

/// Every objective met at the end, the constraint violated at the
/// collision.
fn summary(plan: &Plan, lines: &[LogLine]) -> Summary {
    let m = &plan.mission;
    let mut criteria: Vec<Verdict> = m
        .objectives
        .iter()
        .enumerate()
        .map(|(i, o)| Verdict {
            role: "objective",
            index: i,
            kind: kind_name(&o.kind),
            span: o.span,
            met: true,
            detail: "reached within 0.8 m".into(),
            at: Some((10.0, Vec2::new(75.0, 90.0))),
        })
        .collect();
    criteria.extend(m.constraints.iter().enumerate().map(|(i, c)| Verdict {
        role: "constraint",
        index: i,
        kind: kind_name(&c.kind),
        span: c.span,
        met: false,
        detail: "came within 1.2 m (needed 3.0 m) <i>".into(),
        at: Some((7.0, Vec2::new(60.0, 40.0))),
    }));
    let met = criteria.iter().filter(|v| v.met).count();
    Summary {
        options: serde_json::Value::Null,
        model: None,
        mission: m.name.clone(),
        target: "sim".into(),
        policy: "scripted".into(),
        seed: 7,
        success: false,
        tcr: met as f64 / criteria.len() as f64,
        reward: -1.2,
        fixes: 1,
        fixes_gated: 0,
        collisions: 1,
        impacts: 0,
        decisions: lines.len() as u64,
        duration_s: 11.0,
        wall_s: 0.02,
        ended: "time_limit".into(),
        exit_code: 1,
        criteria,
    }
}

fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("report-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The output pixel holding an ENU point at scale `k`.
fn pixel(map: &Map, p: Vec2, k: f64) -> (u32, u32) {
    let (x, y) = to_pixel(map, p);
    ((x * k).floor() as u32, (y * k).floor() as u32)
}

#[test]
fn outputs_are_written_and_markers_land_where_they_happened() {
    let (plan, map) = compile();
    let run = synthetic(&plan);
    let dir = out_dir("markers");
    write_outputs(&dir, &plan, &map, &summary(&plan, &run.lines), &run.lines).unwrap();
    for f in ["trajectory.png", "trajectory.svg", "report.html"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let img = image::open(dir.join("trajectory.png")).unwrap().to_rgb8();
    // with the TSUM veil the same figure, darker where the task is strict
    let tsum_dir = out_dir("markers-tsum");
    let opts = PlotOptions { scale: 3, tsum: true };
    write_outputs_with(&tsum_dir, &plan, &map, &summary(&plan, &run.lines), &run.lines, &opts).unwrap();
    let veiled = image::open(tsum_dir.join("trajectory.png")).unwrap().to_rgb8();
    assert_eq!(veiled.dimensions(), img.dimensions());
    let fountain = pixel(&map, Vec2::new(56.0, 56.0 - 4.5), 3.0);
    let lum = |p: [u8; 3]| p.iter().map(|&v| v as u32).sum::<u32>();
    assert!(
        lum(veiled.get_pixel(fountain.0, fountain.1).0) < lum(img.get_pixel(fountain.0, fountain.1).0),
        "the TSUM veil does not darken the avoided fountain's surroundings"
    );
    assert_eq!(
        veiled
            .get_pixel(pixel(&map, run.fix_at, 3.0).0, pixel(&map, run.fix_at, 3.0).1)
            .0,
        FIX_RGB
    );
    let k = PlotOptions::default().scale as f64;
    assert_eq!(img.dimensions(), (map.size_px.0 * 3, map.size_px.1 * 3));
    let at = |p: Vec2| img.get_pixel(pixel(&map, p, k).0, pixel(&map, p, k).1).0;
    assert_eq!(at(run.fix_at), FIX_RGB, "no red dot at the fix");
    assert_eq!(at(run.collision_at), COLLISION_RGB, "no pink diamond at the collision");
    // the path itself, half-way between two decisions without markers
    assert_eq!(
        at(Vec2::new(40.0 + 2.0 * 9.5, 20.5 + 3.0 * 9.5)),
        PATH_RGB,
        "no path line"
    );
    // exactly one dot and one diamond: count the pixels of each colour in
    // connected blobs by their bounding boxes
    let bbox = |c: [u8; 3]| {
        let mut b = (u32::MAX, u32::MAX, 0u32, 0u32);
        for (x, y, p) in img.enumerate_pixels() {
            // the legend's swatches sit in the top-left corner
            if p.0 == c && y > 200 {
                b = (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y));
            }
        }
        b
    };
    let (x0, y0, x1, y1) = bbox(FIX_RGB);
    assert!(
        x1 - x0 < 12 && y1 - y0 < 12,
        "red beyond one dot: {:?}",
        (x0, y0, x1, y1)
    );
    let (x0, y0, x1, y1) = bbox(COLLISION_RGB);
    assert!(
        x1 - x0 < 16 && y1 - y0 < 16,
        "pink beyond one diamond: {:?}",
        (x0, y0, x1, y1)
    );
    // the dock is outlined in green
    let dock = map.features.iter().find(|f| f.name == "dock").unwrap();
    let c = pixel(&map, dock.shape.center(), k);
    let r = (dock.shape.bounding_radius() / map.resolution * k) as u32 + 4;
    let green = (c.0 - r..c.0 + r)
        .flat_map(|x| (c.1 - r..c.1 + r).map(move |y| (x, y)))
        .filter(|&(x, y)| {
            let p = img.get_pixel(x, y).0;
            p[1] > 180 && p[0] < 120 && p[2] < 140
        })
        .count();
    assert!(green > 40, "dock not marked ({green} green pixels)");
}

/// Tags of an XML document balance (a small well-formedness check: no DTD,
/// quoted attributes may hold `>`).
fn assert_balanced_xml(s: &str) {
    let mut stack: Vec<String> = Vec::new();
    let mut rest = s;
    while let Some(i) = rest.find('<') {
        rest = &rest[i + 1..];
        let mut end = None;
        let mut quote = None;
        for (j, ch) in rest.char_indices() {
            match (quote, ch) {
                (None, '"' | '\'') => quote = Some(ch),
                (Some(q), c) if c == q => quote = None,
                (None, '>') => {
                    end = Some(j);
                    break;
                }
                _ => {}
            }
        }
        let end = end.unwrap_or_else(|| panic!("unterminated tag near {:?}", &rest[..rest.len().min(40)]));
        let tag = &rest[..end];
        rest = &rest[end + 1..];
        let name: String = tag
            .trim_start_matches('/')
            .chars()
            .take_while(|c| !c.is_whitespace() && *c != '/')
            .collect();
        if let Some(closing) = tag.strip_prefix('/') {
            assert_eq!(stack.pop().as_deref(), Some(closing.trim()), "mismatched </{closing}>");
        } else if !tag.ends_with('/') && !tag.starts_with('?') && !tag.starts_with('!') {
            stack.push(name);
        }
    }
    assert!(stack.is_empty(), "unclosed: {stack:?}");
}

/// The SVG without its embedded image data.
fn without_data(svg: &str) -> String {
    let mut out = String::new();
    let mut rest = svg;
    while let Some(i) = rest.find("base64,") {
        out.push_str(&rest[..i]);
        rest = &rest[i..];
        rest = &rest[rest.find('"').unwrap_or(rest.len())..];
    }
    out.push_str(rest);
    out
}

fn polylines<'a>(svg: &'a str, class: &str) -> Vec<&'a str> {
    let key = format!(r#"<polyline class="{class}" points=""#);
    svg.match_indices(&key)
        .map(|(i, _)| {
            let rest = &svg[i + key.len()..];
            &rest[..rest.find('"').unwrap()]
        })
        .collect()
}

#[test]
fn svg_is_self_contained_and_in_the_png_frame() {
    let (plan, map) = compile();
    let run = synthetic(&plan);
    let svg = plot::trajectory_svg(&plan, &map, &run.lines, &PlotOptions::default());
    assert!(svg.starts_with("<svg "), "{}", &svg[..80]);
    assert_balanced_xml(&svg);
    assert!(svg.contains(r#"width="672" height="672" viewBox="0 0 672 672""#));
    // the overhead image, embedded and decodable
    let key = "href=\"data:image/png;base64,";
    let at = svg.find(key).unwrap() + key.len();
    let b64 = &svg[at..at + svg[at..].find('"').unwrap()];
    use base64::Engine as _;
    let png = base64::engine::general_purpose::STANDARD.decode(b64).unwrap();
    let base = image::load_from_memory(&png).unwrap();
    assert_eq!((base.width(), base.height()), map.size_px);
    // one path polyline through every decision, and the estimate beside it
    let path = polylines(&svg, "path");
    assert_eq!(path.len(), 1);
    assert_eq!(path[0].split(' ').count(), run.lines.len());
    assert_eq!(polylines(&svg, "estimate")[0].split(' ').count(), run.lines.len());
    // the fix dot at the PNG's coordinates
    let (x, y) = to_pixel(&map, run.fix_at);
    assert!(svg.contains(&format!(
        r#"<circle class="fix" cx="{:.2}" cy="{:.2}""#,
        x * 3.0,
        y * 3.0
    )));
    assert_eq!(svg.matches(r#"class="collision""#).count(), 1);
    // no external references besides the XML namespaces
    let without_ns = svg
        .replace("http://www.w3.org/2000/svg", "")
        .replace("http://www.w3.org/1999/xlink", "");
    assert!(!without_ns.contains("http://") && !without_ns.contains("https://"));
}

#[test]
fn odd_logs_draw_without_panicking() {
    let (plan, map) = compile();
    let opts = PlotOptions { scale: 2, tsum: true };
    let mut odd = synthetic(&plan).lines;
    odd[2].truth = Some(TruthRec {
        x: f64::NAN,
        y: 3.0,
        heading: 0.0,
        speed: 0.0,
    });
    odd[3].estimate.x = f64::INFINITY;
    odd[5].truth = Some(TruthRec {
        x: -500.0,
        y: 1e300,
        heading: 0.0,
        speed: 0.0,
    });
    odd[6].truth = Some(TruthRec {
        x: 300.0,
        y: -40.0,
        heading: 0.0,
        speed: 0.0,
    });
    odd[7].events[0].at = Some([f64::NEG_INFINITY, 0.0]);
    for lines in [Vec::new(), odd[..1].to_vec(), odd] {
        let img = plot::trajectory_png(&plan, &map, &lines, &opts);
        assert_eq!(img.dimensions(), (map.size_px.0 * 2, map.size_px.1 * 2));
        let svg = plot::trajectory_svg(&plan, &map, &lines, &opts);
        assert_balanced_xml(&svg);
        let plain = without_data(&svg);
        assert!(
            !plain.contains("NaN") && !plain.contains("inf"),
            "a non-finite number in the SVG"
        );
        let html = html::report(&plan, &map, &summary(&plan, &lines), &lines, &[]);
        assert!(html.ends_with("</html>\n"));
    }
    // a NaN at decision 2 breaks the path into 0–1 and 3–11
    let lines = {
        let mut l = synthetic(&plan).lines;
        l[2].truth.as_mut().unwrap().x = f64::NAN;
        l
    };
    let svg = plot::trajectory_svg(&plan, &map, &lines, &PlotOptions::default());
    let counts: Vec<usize> = polylines(&svg, "path").iter().map(|p| p.split(' ').count()).collect();
    assert_eq!(counts, vec![2, 9]);
}

#[test]
fn html_highlights_the_cited_spans_and_escapes_the_mission_text() {
    let (plan, map) = compile();
    let run = synthetic(&plan);
    let s = summary(&plan, &run.lines);
    let html = html::report(&plan, &map, &s, &run.lines, b"\x89PNG fake");
    let text = &plan.mission.source.text;
    let avoid = plan.mission.text_of(plan.mission.constraints[0].span);
    assert!(!avoid.is_empty() && text.contains("<script>"));
    assert_eq!(plan.mission.objectives.len(), 2, "start and visit");
    // the spans, each in a mark of its verdict's colour with the verdict as
    // its tooltip
    for (i, o) in plan.mission.objectives.iter().enumerate() {
        let words = plan.mission.text_of(o.span);
        assert!(!words.is_empty());
        let met = format!(">{words}</mark>");
        let at = html.find(&met).unwrap_or_else(|| panic!("no mark around {words:?}"));
        let open = &html[html[..at].rfind("<mark").unwrap()..at];
        let title = format!("objective {} ({}): met", i + 1, kind_name(&o.kind));
        assert!(
            open.starts_with(r#"<mark class="met""#) && open.contains(&title),
            "{open}"
        );
    }
    let bad = format!(">{avoid}</mark>");
    let i = html.find(&bad).unwrap_or_else(|| panic!("no mark around {avoid:?}"));
    let open = &html[html[..i].rfind("<mark").unwrap()..i];
    assert!(open.starts_with(r#"<mark class="unmet""#), "{open}");
    assert!(
        open.contains("constraint 1 (avoid): violated at t = 7 s, (60.0, 40.0)"),
        "{open}"
    );
    assert!(open.contains("&lt;i&gt;"), "the tooltip is not escaped: {open}");
    // the mission text is inert
    assert!(!html.contains("<script"), "a <script> came through");
    assert!(!html.contains("<img src=x"), "an <img> came through");
    assert!(html.contains("# &lt;script&gt;console.error(&#39;injected&#39;)&lt;/script&gt; &amp; &quot;quoted&quot;"));
    assert!(html.contains("came within 1.2 m of the central fountain &lt;b&gt;"));
    // self-contained
    assert!(!html.contains("http://") && !html.contains("https://"));
    assert!(html.contains(r#"<img src="data:image/png;base64,iVBORyBmYWtl""#));
    // summary, criteria and events
    for want in [
        "task completion rate",
        "67 % (2 of 3)",
        "time_limit",
        "1 of 3 criteria not met",
        r#"<span class="badge unmet">violated</span>"#,
        r#"<span class="badge bad">collision</span>"#,
        "<h2>Events (2)</h2>",
        r##"<a href="#crit-2">"##,
    ] {
        assert!(html.contains(want), "missing {want:?}");
    }
    assert_eq!(html.matches("<mark").count(), html.matches("</mark>").count());
}

// ---- headless Chromium ----

fn chromium() -> Option<PathBuf> {
    ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.is_file())
}

/// Runs Chromium headless on `page` with extra arguments; returns stdout and
/// stderr. Killed after a minute.
fn run_chromium(bin: &Path, work: &Path, page: &Path, extra: &[String]) -> (String, String) {
    let profile = work.join("profile");
    let mut child = Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(format!("file://{}", page.display()))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out_pipe = child.stdout.take().unwrap();
    let err_pipe = child.stderr.take().unwrap();
    let read = |mut p: Box<dyn std::io::Read + Send>| {
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = p.read_to_string(&mut s);
            s
        })
    };
    let (out, err) = (read(Box::new(out_pipe)), read(Box::new(err_pipe)));
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("chromium did not finish within 60 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    (out.join().unwrap(), err.join().unwrap())
}

fn console_lines(stderr: &str) -> Vec<&str> {
    stderr.lines().filter(|l| l.contains("CONSOLE")).collect()
}

#[test]
fn report_opens_in_headless_chromium_without_console_errors() {
    if std::env::var("GUIDEC_SKIP_BROWSER").as_deref() == Ok("1") {
        eprintln!("GUIDEC_SKIP_BROWSER=1: skipping the headless Chromium check");
        return;
    }
    let Some(bin) = chromium() else {
        panic!(
            "chromium is not installed: run `.ci/install-chromium` (Debian's chromium package), \
             or set GUIDEC_SKIP_BROWSER=1 to skip this check"
        );
    };
    let (plan, map) = compile();
    let run = synthetic(&plan);
    let dir = out_dir("browser");
    write_outputs(&dir, &plan, &map, &summary(&plan, &run.lines), &run.lines).unwrap();
    let page = dir.join("report.html").canonicalize().unwrap();

    // the check can fail: a page that logs to the console is caught
    let control = dir.join("control.html");
    std::fs::write(
        &control,
        "<!DOCTYPE html><title>c</title><script>console.error('control error')</script>",
    )
    .unwrap();
    let (_, err) = run_chromium(&bin, &dir, &control, &["--dump-dom".into()]);
    assert!(
        console_lines(&err).iter().any(|l| l.contains("control error")),
        "console messages are not captured from chromium's stderr:\n{err}"
    );

    let shot = dir.join("screenshot.png");
    let (_, err) = run_chromium(
        &bin,
        &dir,
        &page,
        &[
            format!("--screenshot={}", shot.display()),
            "--window-size=1200,1600".into(),
        ],
    );
    let console = console_lines(&err);
    assert!(console.is_empty(), "console messages:\n{}", console.join("\n"));
    let img = image::open(&shot)
        .unwrap_or_else(|e| panic!("no screenshot ({e}); chromium said:\n{err}"))
        .to_rgb8();
    assert_eq!(img.dimensions(), (1200, 1600));
    let colours: std::collections::HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    assert!(
        colours.len() > 2000,
        "the screenshot looks blank: {} colours",
        colours.len()
    );

    // the DOM chromium built: every highlight a <mark>, no script element
    let (dom, err) = run_chromium(&bin, &dir, &page, &["--dump-dom".into()]);
    assert!(console_lines(&err).is_empty(), "{err}");
    assert!(dom.contains("</html>"), "no DOM dumped:\n{err}");
    assert!(!dom.contains("<script"), "a script element exists in the DOM");
    let marks = dom.matches("<mark class=\"met").count() + dom.matches("<mark class=\"unmet").count();
    assert!(marks >= 2, "{marks} highlights in the DOM");
}

#[test]
fn a_long_run_draws_every_decision() {
    let (plan, map) = compile();
    // 1000 decisions sweeping the lake, a fix every 20, a collision every 100
    let lines: Vec<LogLine> = (0..1000)
        .map(|i| {
            let t = i as f64;
            let p = Vec2::new(56.0 + 35.0 * (t / 37.0).sin(), 56.0 + 35.0 * (t / 101.0).cos());
            let events = if i % 100 == 50 {
                vec![Event {
                    kind: EventKind::Collision,
                    message: format!("collision {i}"),
                    span: None,
                    at: Some([p.x, p.y]),
                }]
            } else {
                Vec::new()
            };
            line(t, p, i % 20 == 10, events)
        })
        .collect();
    let started = Instant::now();
    let opts = PlotOptions::default();
    let png = plot::png_bytes(&plot::trajectory_png(&plan, &map, &lines, &opts)).unwrap();
    let svg = plot::trajectory_svg(&plan, &map, &lines, &opts);
    let html = html::report(&plan, &map, &summary(&plan, &lines), &lines, &png);
    eprintln!(
        "1000 decisions: PNG + SVG + HTML in {:.0} ms ({} + {} + {} bytes)",
        started.elapsed().as_secs_f64() * 1e3,
        png.len(),
        svg.len(),
        html.len()
    );
    assert_eq!(polylines(&svg, "path")[0].split(' ').count(), 1000);
    assert_eq!(svg.matches(r#"class="fix""#).count(), 50);
    assert_eq!(svg.matches(r#"class="collision""#).count(), 10);
    assert!(html.contains("<h2>Events (10)</h2>"));
}
