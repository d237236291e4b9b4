//! The end-of-run report as one self-contained HTML file: the summary, the
//! trajectory plot (embedded as a `data:` URI), a table of the criteria,
//! the events timeline, and the mission text with every objective and
//! constraint span highlighted in the colour of its verdict (met or
//! violated, the verdict as a tooltip).
//!
//! The file loads nothing: no external URLs, inline CSS, no JavaScript, and
//! a Content-Security-Policy that forbids scripts and remote loads, so it
//! opens the same offline, in a mail attachment or in CI. Mission text is
//! user input and every piece of text is escaped; spans are clamped to the
//! text and to character boundaries, and overlapping spans are cut into
//! non-overlapping pieces so the markup always nests.

use super::log::{Event, EventKind, LogLine, Summary};
use crate::map::Map;
use crate::plan::Plan;
use crate::source::{LineIndex, Span};
use crate::world::completion::Verdict;
use base64::Engine as _;
use std::fmt::Write as _;

/// Most events listed in the timeline (the log has them all).
pub const MAX_EVENTS: usize = 2000;

/// Escapes text for HTML and XML (element text and attribute values).
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            // CRLF files show as LF
            '\r' => {}
            // other control characters are not allowed in XML 1.0
            c if (c as u32) < 0x20 && c != '\n' && c != '\t' => out.push('\u{FFFD}'),
            c => out.push(c),
        }
    }
    out
}

const STYLE: &str = r#"
:root { --ink: #1d2329; --muted: #5d6873; --rule: #d8dde2; --met: #1b7a3a; --met-bg: #c9efd4;
  --bad: #b3261e; --bad-bg: #ffd3cf; --cite: #8a6100; --cite-bg: #ffe9a8; }
* { box-sizing: border-box; }
body { margin: 0; padding: 20px 28px 40px; font: 15px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif;
  color: var(--ink); background: #f6f7f9; }
h1 { font-size: 22px; margin: 0 0 4px; }
h2 { font-size: 17px; margin: 26px 0 8px; border-bottom: 1px solid var(--rule); padding-bottom: 3px; }
code, pre { font-family: ui-monospace, "DejaVu Sans Mono", Menlo, monospace; font-size: 13.5px; }
.sub { color: var(--muted); margin: 0 0 14px; }
.verdict { display: inline-block; padding: 4px 12px; border-radius: 4px; font-weight: 600; color: white; }
.verdict.ok { background: var(--met); } .verdict.fail { background: var(--bad); } .verdict.abort { background: #6b4c9a; }
.top { display: flex; flex-wrap: wrap; gap: 24px; align-items: flex-start; }
figure { margin: 0; flex: 0 1 680px; min-width: 280px; }
figure img { width: 100%; height: auto; display: block; border: 1px solid var(--rule); border-radius: 4px; }
figcaption { color: var(--muted); font-size: 13px; margin-top: 4px; }
.side { flex: 1 1 360px; min-width: 300px; }
dl.stats { display: grid; grid-template-columns: max-content 1fr; gap: 4px 16px; margin: 12px 0 0; }
dl.stats dt { color: var(--muted); } dl.stats dd { margin: 0; font-variant-numeric: tabular-nums; }
table { border-collapse: collapse; width: 100%; background: white; font-size: 14px; }
th, td { text-align: left; padding: 5px 8px; border-bottom: 1px solid var(--rule); vertical-align: top; }
th { background: #eef1f4; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
.badge { display: inline-block; padding: 0 7px; border-radius: 3px; font-size: 12.5px; font-weight: 600; white-space: nowrap; }
.badge.met { background: var(--met-bg); color: var(--met); } .badge.unmet { background: var(--bad-bg); color: var(--bad); }
.badge.event { background: #e4e8ec; color: var(--ink); } .badge.bad { background: var(--bad-bg); color: var(--bad); }
.badge.good { background: var(--met-bg); color: var(--met); }
pre.mission { background: white; border: 1px solid var(--rule); border-radius: 4px; padding: 12px 14px;
  white-space: pre-wrap; overflow-wrap: anywhere; line-height: 1.6; }
mark { border-radius: 2px; padding: 1px 0; color: inherit; }
mark.met { background: var(--met-bg); box-shadow: inset 0 -2px var(--met); }
mark.unmet { background: var(--bad-bg); box-shadow: inset 0 -2px var(--bad); }
mark.cited { background: var(--cite-bg); box-shadow: inset 0 -2px var(--cite); }
mark.overlap { outline: 1px dashed var(--muted); }
.key span { margin-right: 14px; }
.none { color: var(--muted); font-style: italic; }
a { color: #0b5cad; }
"#;

/// What a highlight says about its span.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Tone {
    /// Only cited by events, not a criterion.
    Cited,
    Met,
    Unmet,
}

impl Tone {
    fn class(self) -> &'static str {
        match self {
            Tone::Cited => "cited",
            Tone::Met => "met",
            Tone::Unmet => "unmet",
        }
    }
}

/// A span to highlight in the mission text.
struct Highlight {
    span: Span,
    tone: Tone,
    title: String,
    /// Anchor id the tables link to.
    id: String,
}

fn verdict_word(v: &Verdict) -> &'static str {
    match (v.met, v.role) {
        (true, _) => "met",
        (false, "constraint") => "violated",
        (false, _) => "missed",
    }
}

fn fmt_at(at: Option<(f64, crate::map::geometry::Vec2)>) -> String {
    match at {
        Some((t, p)) => format!("t = {t:.0} s, ({:.1}, {:.1})", p.x, p.y),
        None => String::new(),
    }
}

fn verdict_title(v: &Verdict) -> String {
    let at = fmt_at(v.at);
    let mut s = format!("{} {} ({}): {}", v.role, v.index + 1, v.kind, verdict_word(v));
    if !at.is_empty() {
        let _ = write!(s, " at {at}");
    }
    if !v.detail.is_empty() {
        let _ = write!(s, " — {}", v.detail);
    }
    s
}

/// Where a span starts, as "line L, col C" (1-based).
fn line_col(index: &LineIndex, text: &str, span: Span) -> String {
    let p = index.position(text, span.start);
    format!("line {}, col {}", p.line + 1, p.col_chars + 1)
}

/// The highlights: one per criterion, then one per distinct span cited by
/// events that is not already a criterion's.
fn highlights(text: &str, criteria: &[Verdict], lines: &[LogLine]) -> Vec<Highlight> {
    let mut out: Vec<Highlight> = criteria
        .iter()
        .enumerate()
        .map(|(i, v)| Highlight {
            span: v.span.clamp_to(text),
            tone: if v.met { Tone::Met } else { Tone::Unmet },
            title: verdict_title(v),
            id: format!("crit-{i}"),
        })
        .collect();
    let mut cited: Vec<(Span, usize, String)> = Vec::new();
    for e in lines.iter().flat_map(|l| &l.events) {
        let Some(span) = e.span.map(|s| s.clamp_to(text)) else {
            continue;
        };
        if criteria.iter().any(|v| v.span.clamp_to(text) == span) {
            continue;
        }
        match cited.iter_mut().find(|(s, _, _)| *s == span) {
            Some((_, n, _)) => *n += 1,
            None => cited.push((span, 1, e.message.clone())),
        }
    }
    for (i, (span, n, first)) in cited.into_iter().enumerate() {
        let title = if n == 1 {
            format!("cited by an event: {first}")
        } else {
            format!("cited by {n} events, first: {first}")
        };
        out.push(Highlight {
            span,
            tone: Tone::Cited,
            title,
            id: format!("cite-{i}"),
        });
    }
    out
}

/// The mission text with the highlights as `<mark>`s. Overlaps are cut at
/// every span boundary, so each piece is wrapped once, in the worst tone
/// of the spans covering it, its tooltip naming them all.
fn marked_text(text: &str, marks: &[Highlight]) -> String {
    let mut cuts: Vec<usize> = vec![0, text.len()];
    for m in marks {
        cuts.push(m.span.start);
        cuts.push(m.span.end);
    }
    cuts.retain(|&c| c <= text.len() && text.is_char_boundary(c));
    cuts.sort_unstable();
    cuts.dedup();
    let mut out = String::with_capacity(text.len() * 2);
    for w in cuts.windows(2) {
        let (a, b) = (w[0], w[1]);
        for m in marks.iter().filter(|m| m.span.start == a) {
            let _ = write!(out, r#"<span id="{}"></span>"#, m.id);
        }
        let Some(piece) = text.get(a..b) else { continue };
        let covering: Vec<&Highlight> = marks
            .iter()
            .filter(|m| m.span.start <= a && b <= m.span.end && m.span.start < m.span.end)
            .collect();
        match covering.iter().map(|m| m.tone).max() {
            None => out.push_str(&escape(piece)),
            Some(tone) => {
                let title: Vec<&str> = covering.iter().map(|m| m.title.as_str()).collect();
                let overlap = if covering.len() > 1 { " overlap" } else { "" };
                let _ = write!(
                    out,
                    r#"<mark class="{}{overlap}" title="{}">{}</mark>"#,
                    tone.class(),
                    escape(&title.join("\n")),
                    escape(piece)
                );
            }
        }
    }
    // anchors of empty spans at the very end
    for m in marks.iter().filter(|m| m.span.start == text.len() && !text.is_empty()) {
        let _ = write!(out, r#"<span id="{}"></span>"#, m.id);
    }
    out
}

fn event_badge(kind: EventKind) -> (&'static str, &'static str) {
    match kind {
        EventKind::ObjectiveMet => ("objective met", "good"),
        EventKind::ObjectiveMissed => ("objective missed", "bad"),
        EventKind::ConstraintViolated => ("constraint violated", "bad"),
        EventKind::Collision => ("collision", "bad"),
        EventKind::Shield => ("shield", "event"),
        EventKind::ForcedFix => ("forced fix", "event"),
        EventKind::FixLost => ("fix lost", "bad"),
        EventKind::FixGated => ("fix gated", "bad"),
        EventKind::FixWithheld => ("fix withheld", "event"),
        EventKind::EstimateReset => ("estimate reset", "event"),
        EventKind::LinkLost => ("link lost", "bad"),
        EventKind::LinkRestored => ("link restored", "good"),
        EventKind::ModeChange => ("mode change", "event"),
        EventKind::Abort => ("abort", "bad"),
        EventKind::StartFix => ("start fix", "event"),
    }
}

fn excerpt(text: &str, span: Span, max_chars: usize) -> String {
    let s = span.clamp_to(text);
    let piece = text.get(s.start..s.end).unwrap_or("");
    let piece: String = piece.split_whitespace().collect::<Vec<_>>().join(" ");
    if piece.chars().count() > max_chars {
        let cut: String = piece.chars().take(max_chars).collect();
        format!("{cut}…")
    } else {
        piece
    }
}

fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "—".to_string()
    }
}

/// The whole report. `trajectory_png` is the plot's PNG bytes (embedded).
pub fn report(plan: &Plan, map: &Map, summary: &Summary, lines: &[LogLine], trajectory_png: &[u8]) -> String {
    let text = plan.mission.source.text.as_str();
    let index = LineIndex::new(text);
    let marks = highlights(text, &summary.criteria, lines);
    let mut h = String::with_capacity(64 * 1024 + trajectory_png.len() * 4 / 3);
    let title = format!("guidec run: {} on {}", summary.mission, map.name);
    let _ = write!(
        h,
        r#"<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="default-src 'none'; img-src data:; style-src 'unsafe-inline'">
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<title>{}</title>
<style>{STYLE}</style>
</head>
<body>
"#,
        escape(&title)
    );
    let unmet = summary.criteria.iter().filter(|v| !v.met).count();
    let (class, verdict) = if summary.exit_code == 3 || summary.ended.starts_with("aborted") {
        ("abort", format!("Aborted ({})", summary.ended))
    } else if summary.success {
        ("ok", "Every objective and constraint met".to_string())
    } else {
        (
            "fail",
            format!("{unmet} of {} criteria not met", summary.criteria.len()),
        )
    };
    let _ = write!(
        h,
        r#"<header>
<h1>Mission <code>{}</code> on map <code>{}</code></h1>
<p class="sub">target <code>{}</code> · policy <code>{}</code>{} · seed {} · mission file <code>{}</code></p>
<p><span class="verdict {class}">{}</span></p>
</header>
"#,
        escape(&summary.mission),
        escape(&map.name),
        escape(&summary.target),
        escape(&summary.policy),
        summary.model.as_ref().map_or(String::new(), |m| format!(
            " from <code>{}</code> (actor SHA-256 <code title=\"{}\">{}…</code>)",
            escape(&m.folder),
            escape(&m.actor_sha256),
            escape(m.actor_sha256.get(..12).unwrap_or(&m.actor_sha256))
        )),
        summary.seed,
        escape(&plan.mission.source.path),
        escape(&verdict),
    );

    // plot and summary side by side
    h.push_str("<div class=\"top\">\n");
    if trajectory_png.is_empty() {
        h.push_str("<p class=\"none\">No trajectory plot.</p>\n");
    } else {
        let b64 = base64::engine::general_purpose::STANDARD.encode(trajectory_png);
        let _ = writeln!(
            h,
            r#"<figure><img src="data:image/png;base64,{b64}" alt="trajectory of the run over the map"><figcaption>{} line over the overhead image; red dots: exact fixes; pink diamonds: collisions; green: the dock; faint white: the legs' reference paths.</figcaption></figure>"#,
            if lines.iter().any(|l| l.truth.is_some()) {
                "True path (yellow) and estimate (dashed blue)"
            } else {
                "Estimated path (yellow)"
            }
        );
    }
    h.push_str("<div class=\"side\">\n<h2>Summary</h2>\n<dl class=\"stats\">\n");
    let stat = |h: &mut String, k: &str, v: String| {
        let _ = writeln!(h, "<dt>{}</dt><dd>{}</dd>", escape(k), escape(&v));
    };
    stat(
        &mut h,
        "success",
        if summary.success { "yes" } else { "no" }.to_string(),
    );
    stat(
        &mut h,
        "task completion rate",
        format!(
            "{} % ({} of {})",
            num(summary.tcr * 100.0, 0),
            summary.criteria.len() - unmet,
            summary.criteria.len()
        ),
    );
    stat(&mut h, "reward", num(summary.reward, 2));
    let fixes = if summary.fixes_gated > 0 {
        format!(
            "{} ({} kept from the estimate by the gate)",
            summary.fixes, summary.fixes_gated
        )
    } else {
        summary.fixes.to_string()
    };
    stat(&mut h, "exact fixes", fixes);
    stat(
        &mut h,
        "collisions",
        format!(
            "{} ({} at {} m/s or more)",
            summary.collisions,
            summary.impacts,
            crate::world::collision::TOUCH_SPEED_M_S
        ),
    );
    stat(&mut h, "decisions", summary.decisions.to_string());
    stat(
        &mut h,
        "duration (vehicle)",
        format!("{} s", num(summary.duration_s, 1)),
    );
    stat(&mut h, "wall time", format!("{} s", num(summary.wall_s, 2)));
    stat(&mut h, "ended", summary.ended.clone());
    stat(&mut h, "exit code", summary.exit_code.to_string());
    h.push_str("</dl>\n</div>\n</div>\n");

    // criteria
    h.push_str("<h2>Criteria</h2>\n");
    if summary.criteria.is_empty() {
        h.push_str("<p class=\"none\">The run was not judged (no criteria).</p>\n");
    } else {
        h.push_str(
            "<table class=\"criteria\">\n<tr><th>#</th><th>criterion</th><th>mission text</th><th>verdict</th><th>detail</th><th>where / when</th></tr>\n",
        );
        for (i, v) in summary.criteria.iter().enumerate() {
            let _ = writeln!(
                h,
                r##"<tr><td class="num">{}</td><td>{} {}</td><td><a href="#crit-{i}">“{}”</a><br><small>{}</small></td><td><span class="badge {}">{}</span></td><td>{}</td><td>{}</td></tr>"##,
                i + 1,
                escape(v.role),
                escape(&v.kind),
                escape(&excerpt(text, v.span, 80)),
                escape(&line_col(&index, text, v.span.clamp_to(text))),
                if v.met { "met" } else { "unmet" },
                verdict_word(v),
                escape(&v.detail),
                escape(&fmt_at(v.at)),
            );
        }
        h.push_str("</table>\n");
    }

    // mission text
    h.push_str("<h2>Mission text</h2>\n<p class=\"key\"><span><mark class=\"met\">met</mark></span><span><mark class=\"unmet\">violated / missed</mark></span><span><mark class=\"cited\">cited by an event</mark></span> (hover a highlight for its verdict)</p>\n");
    let _ = writeln!(h, "<pre class=\"mission\">{}</pre>", marked_text(text, &marks));

    // events
    let events: Vec<(f64, &Event)> = lines
        .iter()
        .flat_map(|l| l.events.iter().map(move |e| (l.t, e)))
        .collect();
    let _ = writeln!(h, "<h2>Events ({})</h2>", events.len());
    if events.is_empty() {
        h.push_str("<p class=\"none\">No events.</p>\n");
    } else {
        h.push_str(
            "<table class=\"events\">\n<tr><th>t (s)</th><th>event</th><th>what happened</th><th>where (m)</th><th>cites</th></tr>\n",
        );
        for (t, e) in events.iter().take(MAX_EVENTS) {
            let (label, class) = event_badge(e.kind);
            let at =
                e.at.map(|[x, y]| format!("({}, {})", num(x, 1), num(y, 1)))
                    .unwrap_or_default();
            let cites = match e.span {
                Some(span) => {
                    let s = span.clamp_to(text);
                    let target = marks.iter().find(|m| m.span == s).map(|m| m.id.as_str());
                    let words = escape(&format!("“{}”", excerpt(text, s, 60)));
                    match target {
                        Some(id) => format!(r##"<a href="#{id}">{words}</a>"##),
                        None => words,
                    }
                }
                None => String::new(),
            };
            let _ = writeln!(
                h,
                r#"<tr><td class="num">{}</td><td><span class="badge {class}">{label}</span></td><td>{}</td><td>{at}</td><td>{cites}</td></tr>"#,
                num(*t, 1),
                escape(&e.message),
            );
        }
        h.push_str("</table>\n");
        if events.len() > MAX_EVENTS {
            let _ = writeln!(
                h,
                "<p class=\"none\">{} more events are in <code>log.jsonl</code>.</p>",
                events.len() - MAX_EVENTS
            );
        }
    }
    h.push_str("</body>\n</html>\n");
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mark(start: usize, end: usize, tone: Tone, id: &str) -> Highlight {
        Highlight {
            span: Span::new(start, end),
            tone,
            title: format!("t-{id}"),
            id: id.to_string(),
        }
    }

    #[test]
    fn escape_makes_markup_inert() {
        assert_eq!(
            escape(r#"<script>"a" & 'b'</script>"#),
            "&lt;script&gt;&quot;a&quot; &amp; &#39;b&#39;&lt;/script&gt;"
        );
        assert_eq!(escape("a\u{1}b\r\n"), "a\u{FFFD}b\n");
    }

    #[test]
    fn overlapping_spans_nest_and_take_the_worst_tone() {
        let text = "avoid the fountain and go home";
        let marks = [mark(0, 18, Tone::Met, "a"), mark(10, 25, Tone::Unmet, "b")];
        let out = marked_text(text, &marks);
        assert_eq!(
            out,
            concat!(
                r#"<span id="a"></span><mark class="met" title="t-a">avoid the </mark>"#,
                r#"<span id="b"></span><mark class="unmet overlap" title="t-a&#10;t-b">fountain</mark>"#,
                r#"<mark class="unmet" title="t-b"> and go</mark> home"#
            )
            .replace("&#10;", "\n")
        );
        assert_eq!(out.matches("<mark").count(), out.matches("</mark>").count());
    }

    #[test]
    fn spans_past_the_end_or_inside_a_character_are_clamped() {
        let text = "go to the café <b>";
        // byte 14 is inside "é" (bytes 13..15); 99 is past the end
        let marks: Vec<Highlight> = [(14, 99), (3, 14)]
            .iter()
            .enumerate()
            .map(|(i, &(a, b))| Highlight {
                span: Span::new(a, b).clamp_to(text),
                tone: Tone::Met,
                title: String::new(),
                id: format!("m{i}"),
            })
            .collect();
        let out = marked_text(text, &marks);
        assert!(out.contains("&lt;b&gt;"), "{out}");
        assert!(!out.contains("<b>"), "{out}");
        // every character survives, in order
        let plain: String = {
            let mut s = String::new();
            let mut in_tag = false;
            for c in out.chars() {
                match c {
                    '<' => in_tag = true,
                    '>' => in_tag = false,
                    c if !in_tag => s.push(c),
                    _ => {}
                }
            }
            s
        };
        assert_eq!(plain.replace("&lt;", "<").replace("&gt;", ">"), text);
    }
}
