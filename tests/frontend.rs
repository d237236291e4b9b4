//! Front-end tests written as data: the missions under `missions/` are the
//! fixtures. Invalid missions carry `# error: CODE` annotations; their
//! rendered diagnostics and the IR of every paper mission are insta
//! snapshots.

use guidec::diagnostic::render::{self, FileReport};
use guidec::diagnostic::{Code, Severity};
use guidec::mission::ir::{ConstraintKind, ObjectiveKind};
use guidec::mission::{self, CheckOptions, Checked, MapCache};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn check_path(path: &Path) -> Checked {
    let mut maps = MapCache::default();
    mission::check_file(path, &CheckOptions::default(), &mut maps).expect("readable fixture")
}

fn check_text(name: &str, text: &str) -> Checked {
    let mut maps = MapCache::default();
    mission::check_source(name, text.as_bytes(), None, &CheckOptions::default(), &mut maps)
}

fn files(dir: &str) -> Vec<PathBuf> {
    mission::collect_files(Path::new(dir)).unwrap()
}

fn rendered(report: &FileReport) -> String {
    report
        .diagnostics
        .iter()
        .map(|d| render::human(report, d, false))
        .collect::<Vec<_>>()
        .join("\n")
}

fn kinds(c: &Checked) -> (Vec<ObjectiveKind>, Vec<ConstraintKind>) {
    let m = c.mission.as_ref().unwrap_or_else(|| panic!("{}", rendered(&c.report)));
    (
        m.objectives.iter().map(|o| o.kind.clone()).collect(),
        m.constraints.iter().map(|c| c.kind.clone()).collect(),
    )
}

#[test]
fn invalid_missions_report_their_annotated_code() {
    let files = files("missions/invalid");
    assert!(
        files.len() >= 15,
        "need at least 15 invalid missions, have {}",
        files.len()
    );
    let mut codes_seen = BTreeSet::new();
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        let expected: BTreeSet<String> = text
            .lines()
            .filter_map(|l| l.strip_prefix("# error: "))
            .map(|c| c.trim().to_string())
            .collect();
        assert!(!expected.is_empty(), "{} has no `# error:` annotation", f.display());
        for c in &expected {
            assert!(
                Code::from_name(c).is_some(),
                "{}: `{c}` is not a diagnostic code",
                f.display()
            );
        }
        let checked = check_path(f);
        let got: BTreeSet<String> = checked
            .report
            .diagnostics
            .iter()
            .filter(|d| d.severity == Severity::Error)
            .map(|d| d.code.as_str().to_string())
            .collect();
        assert_eq!(got, expected, "{}:\n{}", f.display(), rendered(&checked.report));
        codes_seen.extend(expected);
        let name = f.file_name().unwrap().to_string_lossy().replace('.', "_");
        insta::assert_snapshot!(name, rendered(&checked.report));
    }
    assert!(
        codes_seen.len() >= 15,
        "only {} distinct codes: {codes_seen:?}",
        codes_seen.len()
    );
}

#[test]
fn paper_and_example_missions_are_clean() {
    for f in files("missions/paper").into_iter().chain(files("missions/examples")) {
        let c = check_path(&f);
        assert!(
            c.report.diagnostics.is_empty(),
            "{}:\n{}",
            f.display(),
            rendered(&c.report)
        );
        assert!(c.mission.is_some());
    }
}

#[test]
fn paper_mission_ir_snapshots() {
    for f in files("missions/paper") {
        let c = check_path(&f);
        let m = c.mission.expect("valid");
        let name = format!("ir_{}", f.file_stem().unwrap().to_string_lossy());
        insta::assert_json_snapshot!(name, m);
    }
}

/// Every paraphrase resolves to the same IR as the canonical paper text.
#[test]
fn paraphrases_resolve_to_the_same_ir() {
    let cases: &[(&str, &[&str])] = &[
        (
            "Visit (70, 80).",
            &[
                "Go to (70, 80).",
                "head to (70 m, 80 m)",
                "Navigate to (70,80)",
                "proceed to (70, 80).",
            ],
        ),
        (
            "Navigate to dock.",
            &[
                "Go to the dock.",
                "head to the pier",
                "Travel to the jetty.",
                "reach the dock",
            ],
        ),
        (
            "Start at the dock, go to (75, 90) and avoid the central fountain.",
            &[
                "Begin at the pier. Head to (75, 90), steer clear of the middle fountain.",
                "Depart from the jetty and travel to (75, 90). Stay away from the center fountain.",
                "Start at the dock, proceed to (75, 90), and keep out of the centre fountain by 3 m.",
            ],
        ),
        (
            "Go around the left fountain.",
            &[
                "Circle the left fountain.",
                "circumnavigate the west fountain",
                "Navigate around left fountain.",
                "orbit the left fountain",
            ],
        ),
        (
            // a direction written is kept (an open one is the plan's choice)
            "Go around the left fountain counterclockwise.",
            &[
                "orbit the left fountain counterclockwise",
                "circle the west fountain anticlockwise",
                "navigate around the left fountain ccw",
            ],
        ),
        (
            "Explore top-right quadrant.",
            &[
                "Explore the top-right quadrant.",
                "Survey the north-east quadrant.",
                "scan the upper right quarter",
                "Cover the northeast quadrant.",
            ],
        ),
        (
            "Visit dock, avoid top-right quadrant.",
            &[
                "Go to the dock and avoid the north-east quadrant.",
                "Head to the pier. Stay out of the top right quadrant.",
                "Navigate to the dock, do not enter the NE quadrant.",
            ],
        ),
        (
            "Start at the dock, navigate around the central fountain, then around the left fountain, and finally around the right fountain.",
            &[
                "Start from the pier, go around the middle fountain and then around the west fountain. Finally, circle the east fountain.",
                "Start at the dock. Circumnavigate the central fountain. After that, go around the left fountain. Lastly, go around the right fountain.",
                "start at the dock, circle the center fountain, then around the left fountain, then around the right fountain",
            ],
        ),
        (
            "Start and end at the dock. Go around the perimeter and visit (75, 35).",
            &[
                "Begin and finish at the pier. Patrol the shoreline, then visit (75, 35).",
                "Start and end at the dock. Follow the shoreline and go to (75, 35).",
                "start and end at the jetty. go around the shore and then head to (75, 35)",
            ],
        ),
        (
            "Start at the dock, visit (70, 80), then return to the dock.",
            &[
                "Start at the dock, visit (70, 80), then return to the start.",
                "Start at the pier. Go to (70, 80) and then return to the starting point.",
                "Start at the dock, head to (70, 80), then return to where it started.",
            ],
        ),
        (
            "Start at (20, 30), visit (70, 80), then return to (20, 30).",
            &[
                "Start at (20, 30), go to (70, 80), then return to the start.",
                "Begin at (20, 30), visit (70, 80), then return to the beginning.",
                "Start at (20, 30). Head to (70, 80) and then return to the starting position.",
            ],
        ),
    ];
    for (canonical, paraphrases) in cases {
        let want = kinds(&check_text("canonical.mission", canonical));
        let mut n = 0;
        for p in paraphrases.iter() {
            let got = kinds(&check_text("paraphrase.mission", p));
            assert_eq!(got, want, "paraphrase `{p}` of `{canonical}`");
            n += 1;
        }
        assert!(n >= 3, "`{canonical}` has only {n} paraphrases");
    }
}

#[test]
fn sarif_has_the_required_2_1_0_fields() {
    let reports: Vec<FileReport> = files("missions/invalid").iter().map(|f| check_path(f).report).collect();
    let s = render::sarif(&reports);
    assert_eq!(s["version"], "2.1.0");
    assert!(s["$schema"].as_str().unwrap().contains("sarif-2.1.0"));
    let run = &s["runs"][0];
    assert_eq!(run["tool"]["driver"]["name"], "guidec");
    let rules = run["tool"]["driver"]["rules"].as_array().unwrap();
    assert!(
        rules
            .iter()
            .all(|r| r["id"].is_string() && r["shortDescription"]["text"].is_string())
    );
    let results = run["results"].as_array().unwrap();
    assert!(results.len() >= 15);
    for r in results {
        let id = r["ruleId"].as_str().unwrap();
        let idx = r["ruleIndex"].as_u64().unwrap() as usize;
        assert_eq!(rules[idx]["id"], id, "ruleIndex points at its rule");
        assert!(matches!(r["level"].as_str().unwrap(), "error" | "warning" | "note"));
        assert!(!r["message"]["text"].as_str().unwrap().is_empty());
        let loc = &r["locations"][0]["physicalLocation"];
        assert!(
            loc["artifactLocation"]["uri"]
                .as_str()
                .unwrap()
                .starts_with("missions/invalid/")
        );
        let region = &loc["region"];
        assert!(region["startLine"].as_u64().unwrap() >= 1);
        assert!(region["startColumn"].as_u64().unwrap() >= 1);
        assert!(region["endLine"].as_u64().unwrap() >= region["startLine"].as_u64().unwrap());
    }
}

#[test]
fn spans_point_into_folded_yaml() {
    let text = "mission: t\nmap: lake\ntask: >\n  Start at the dock,\n  then go around the centrl fountain.\n";
    let c = check_text("t.yaml", text);
    let d = &c.report.diagnostics[0];
    assert_eq!(d.code, Code::UnknownLandmark);
    let s = d.primary_span();
    assert_eq!(&text[s.start..s.end], "the centrl fountain");
    assert_eq!(d.suggestions[0], "central fountain");
}

#[test]
fn landmark_references_are_recorded_for_the_editor() {
    let text = "Start at the dock, then go around the left fountain. Avoid the fountains.";
    let c = check_text("t.mission", text);
    let names: Vec<(&str, Vec<String>)> = c
        .references
        .iter()
        .map(|r| (&text[r.span.start..r.span.end], r.features.clone()))
        .collect();
    assert!(names.contains(&("the dock", vec!["dock".to_string()])), "{names:?}");
    assert!(names.contains(&("the left fountain", vec!["left fountain".to_string()])));
    assert!(names.iter().any(|(t, f)| *t == "the fountains" && f.len() == 3));
}

#[test]
fn bad_bytes_never_panic_and_yield_diagnostics() {
    let mut huge = b"task: ".to_vec();
    huge.resize(3 << 20, b'a');
    let deep = format!("task: {}x{}", "[".repeat(100_000), "]".repeat(100_000));
    let cases: Vec<(&str, Vec<u8>, Code)> = vec![
        ("junk.yaml", (0..=255u8).cycle().take(4096).collect(), Code::InvalidUtf8),
        ("huge.yaml", huge, Code::InputTooLarge),
        ("deep.yaml", deep.into_bytes(), Code::YamlBudget),
        (
            "neg.mission",
            b"keep -2 m from the dock. go to (10, 10)".to_vec(),
            Code::InvalidQuantity,
        ),
        (
            "absurd.mission",
            b"go to (70, 80). at most 1000 m/s".to_vec(),
            Code::InvalidQuantity,
        ),
        (
            "fixes.mission",
            b"go to (70, 80). use GPS at most 2.5 times".to_vec(),
            Code::InvalidQuantity,
        ),
        (
            "nomap.mission",
            b"map: atlantis\ngo to the dock".to_vec(),
            Code::MissingMap,
        ),
        ("tab.yaml", b"task:\n\t- go".to_vec(), Code::Yaml),
        ("list.yaml", b"- a\n- b\n".to_vec(), Code::TypeMismatch),
    ];
    for (name, bytes, code) in cases {
        let mut maps = MapCache::default();
        let c = mission::check_source(name, &bytes, None, &CheckOptions::default(), &mut maps);
        let codes: Vec<Code> = c.report.diagnostics.iter().map(|d| d.code).collect();
        assert!(
            codes.contains(&code) || (code == Code::YamlBudget && codes.contains(&Code::Yaml)),
            "{name}: {codes:?}"
        );
        assert!(c.has_errors(), "{name} must be an error");
        for d in &c.report.diagnostics {
            let s = d.primary_span();
            assert!(
                s.end <= c.report.text.len().max(bytes.len()),
                "{name}: span past the end"
            );
        }
    }
}

#[test]
fn a_huge_file_is_refused_without_reading_it() {
    let dir = std::env::temp_dir().join(format!("guidec-huge-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("huge.yaml");
    std::fs::write(&f, vec![b'#'; 5 << 20]).unwrap();
    let c = check_path(&f);
    assert_eq!(c.report.diagnostics[0].code, Code::InputTooLarge);
    std::fs::remove_dir_all(&dir).ok();
}

/// Regression (cargo fuzz, `check` target): a folded scalar with a carriage
/// return and odd characters mapped a label one byte past the end of the
/// file.
#[test]
fn regression_fuzz_folded_scalar_span_past_eof() {
    let bytes = std::fs::read("tests/regressions/fuzz-folded-scalar-span-past-eof.yaml").unwrap();
    for name in ["crash.yaml", "crash.mission"] {
        let mut maps = MapCache::default();
        let c = mission::check_source(name, &bytes, None, &CheckOptions::default(), &mut maps);
        assert!(!c.report.diagnostics.is_empty());
        for d in &c.report.diagnostics {
            for l in &d.labels {
                assert!(
                    l.span.start <= l.span.end && l.span.end <= bytes.len(),
                    "{name}: {:?}",
                    l.span
                );
            }
        }
    }
}
