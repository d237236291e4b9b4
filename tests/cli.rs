//! The `guidec` binary: exit codes and output formats, run as a user would.

use std::process::Command;

fn guidec(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_guidec"))
        .args(args)
        .output()
        .expect("binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn shipped_missions_check_clean() {
    let (code, out, err) = guidec(&["check", "missions/paper", "missions/examples"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(err.contains("0 error(s)"), "{err}");
}

#[test]
fn every_invalid_mission_exits_1() {
    for e in std::fs::read_dir("missions/invalid").unwrap() {
        let p = e.unwrap().path();
        let (code, out, _) = guidec(&["check", p.to_str().unwrap()]);
        assert_eq!(code, 1, "{}: {out}", p.display());
    }
}

#[test]
fn usage_and_io_failures_exit_2() {
    assert_eq!(guidec(&["check", "no/such/file.yaml"]).0, 2);
    assert_eq!(guidec(&["check"]).0, 2);
    assert_eq!(guidec(&["check", "--format", "xml", "missions"]).0, 2);
    assert_eq!(guidec(&["frobnicate"]).0, 2);
    assert_eq!(guidec(&["explain", "no-such-code"]).0, 2);
}

/// Regression: a path that is neither a file nor a folder (a pipe) was
/// taken for a folder, and `check` failed with "Not a directory" instead
/// of reading it.
#[cfg(unix)]
#[test]
fn a_mission_piped_to_dev_stdin_is_checked() {
    use std::io::Write;
    use std::process::Stdio;
    let check = |text: &str| {
        let mut child = Command::new(env!("CARGO_BIN_EXE_guidec"))
            .args(["check", "/dev/stdin"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("binary runs");
        child.stdin.take().unwrap().write_all(text.as_bytes()).unwrap();
        let out = child.wait_with_output().unwrap();
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr),
        )
    };
    // a path without an extension reads as YAML
    let (code, out) = check("mission: piped\nmap: lake\ntask: Start at the dock, then go around the left fountain.\n");
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("checked 1 file(s): 0 error(s)"), "{out}");
    let (code, out) = check("mission: piped\nmap: lake\ntask: Start at the dock, then go around the lfet fountain.\n");
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("unknown-landmark"), "{out}");
}

#[test]
fn github_format_prints_workflow_commands() {
    let (code, out, _) = guidec(&["check", "--format", "github", "missions/invalid/unknown-landmark.yaml"]);
    assert_eq!(code, 1);
    let line = out.lines().next().unwrap();
    assert!(
        line.starts_with("::error file=missions/invalid/unknown-landmark.yaml,line=4,col=13,"),
        "{line}"
    );
    assert!(line.contains("title=guidec unknown-landmark::"), "{line}");
}

#[test]
fn json_format_parses_and_counts() {
    let (code, out, _) = guidec(&["check", "--format", "json", "missions/invalid"]);
    assert_eq!(code, 1);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["errors"].as_u64().unwrap() >= 15);
    assert!(v["files"].as_array().unwrap().len() >= 15);
}

#[test]
fn ir_prints_the_resolved_mission() {
    let (code, out, _) = guidec(&["check", "--ir", "missions/paper/fig4-perimeter-visit.yaml"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let kinds: Vec<&str> = v["objectives"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["type"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["start", "perimeter", "visit", "end"]);
    assert_eq!(guidec(&["check", "--ir", "missions/invalid/conflict.yaml"]).0, 1);
}

#[test]
fn explain_describes_a_code() {
    let (code, out, _) = guidec(&["explain", "unknown-landmark"]);
    assert_eq!(code, 0);
    assert!(out.contains("Fix:"));
}

#[test]
fn map_flag_is_used_when_the_file_names_none() {
    let dir = std::env::temp_dir().join(format!("guidec-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("m.mission");
    std::fs::write(&f, "go to the dock").unwrap();
    assert_eq!(guidec(&["check", "--map", "maps/lake", f.to_str().unwrap()]).0, 0);
    assert_eq!(guidec(&["check", "--map", "nowhere", f.to_str().unwrap()]).0, 1);
    std::fs::remove_dir_all(&dir).ok();
}

/// `guidec eval --replay TASK/TRIAL` runs one trial of an evaluation again
/// with a run's outputs: the same episode, so the same verdict, fixes and
/// reward as the evaluation's `trials.jsonl` records for it. Bad forms of
/// the flag are usage errors that say what was expected.
#[test]
fn the_evaluation_records_its_settings_and_models() {
    let dir = std::env::temp_dir().join(format!("guidec-eval-record-{}", std::process::id()));
    let d = dir.to_string_lossy();
    let (code, _, err) = guidec(&[
        "eval",
        "--methods",
        "g-sac,tracker",
        "--trials",
        "1",
        "--seed",
        "3",
        "--out",
        &d,
    ]);
    assert_eq!(code, 0, "{err}");
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    assert_eq!(rec["seed"], 3);
    assert_eq!(rec["trials"], 1);
    assert_eq!(rec["methods"], serde_json::json!(["g-sac", "tracker"]));
    assert_eq!(rec["map"]["kind"], "lake");
    assert_eq!(rec["fence_keep_outs"], true);
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/g-sac");
    let m = &rec["models"]["g-sac"];
    assert_eq!(
        m["actor_sha256"],
        guidec::plan::sha256(&std::fs::read(shipped.join("actor.safetensors")).unwrap()),
        "{m}"
    );
    assert_eq!(
        m["card_sha256"],
        guidec::plan::sha256(&std::fs::read(shipped.join("card.json")).unwrap())
    );
    assert_eq!(m["algorithm"], "g-sac");
    assert!(rec["models"]["tracker"].is_null(), "{rec}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_evaluation_trial_replays_with_a_runs_outputs() {
    let dir = std::env::temp_dir().join(format!("guidec-replay-{}", std::process::id()));
    let (eval_dir, replay_dir) = (dir.join("eval"), dir.join("replay"));
    let (e, d) = (eval_dir.to_string_lossy(), replay_dir.to_string_lossy());
    let (code, _, err) = guidec(&[
        "eval",
        "--methods",
        "tracker",
        "--trials",
        "2",
        "--seed",
        "7",
        "--out",
        &e,
    ]);
    assert_eq!(code, 0, "{err}");
    let trials = std::fs::read_to_string(eval_dir.join("trials.jsonl")).unwrap();
    // table.md reports strict success next to TCR, counted from these trials
    let md = std::fs::read_to_string(eval_dir.join("table.md")).unwrap();
    let strict = |task: &str| {
        let of: Vec<serde_json::Value> = trials
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|t| t["task_type"] == task)
            .collect();
        let met = of.iter().filter(|t| t["tcr"].as_f64() == Some(1.0)).count();
        format!("| {task} | {:.1} |", 100.0 * met as f64 / of.len() as f64)
    };
    let success = md
        .split("Strict success %")
        .nth(1)
        .expect("table.md has the strict success table");
    for task in ["waypoint", "perimeter", "multi-goal"] {
        assert!(success.contains(&strict(task)), "{}\n{md}", strict(task));
    }
    // and how often u and the true error were above the TSUM, the mean of
    // the trials' shares, each share a fraction
    let rows: Vec<serde_json::Value> = trials.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    for t in &rows {
        for k in ["u_over_tsum", "error_over_tsum"] {
            let v = t[k].as_f64().unwrap_or(-1.0);
            assert!((0.0..=1.0).contains(&v), "{k} {v} in {t}");
        }
    }
    // `scale` × the mean of field `k` over the trials of `task`
    let mean = |task: &str, k: &str, scale: f64| {
        let of: Vec<&serde_json::Value> = rows.iter().filter(|t| t["task_type"] == task).collect();
        scale * of.iter().map(|t| t[k].as_f64().unwrap()).sum::<f64>() / of.len() as f64
    };
    let over = md
        .split("Decisions over the TSUM")
        .nth(1)
        .expect("table.md has the TSUM table");
    for task in ["waypoint", "perimeter", "multi-goal"] {
        let cell = format!(
            "| {task} | {:.1} / {:.1} |",
            mean(task, "u_over_tsum", 100.0),
            mean(task, "error_over_tsum", 100.0)
        );
        assert!(over.contains(&cell), "{cell}\n{md}");
    }
    // and the collisions split by how hard they were: each trial's impacts
    // a part of its collisions, each cell the trials' means
    for t in &rows {
        let (all, impacts) = (t["collisions"].as_f64().unwrap(), t["impacts"].as_f64().unwrap_or(-1.0));
        assert!((0.0..=all).contains(&impacts), "impacts {impacts} of {all} in {t}");
    }
    let hard = md
        .split("Collisions per episode: touches / impacts")
        .nth(1)
        .expect("table.md has the collisions table");
    for task in ["waypoint", "perimeter", "multi-goal"] {
        let cell = format!(
            "| {task} | {:.2} / {:.2} |",
            mean(task, "collisions", 1.0) - mean(task, "impacts", 1.0),
            mean(task, "impacts", 1.0)
        );
        assert!(hard.contains(&cell), "{cell}\n{md}");
    }
    let recorded: serde_json::Value = trials
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|t| t["task_type"] == "multi-goal" && t["trial"] == 1)
        .expect("the evaluation ran multi-goal trial 1");
    let (code, out, err) = guidec(&[
        "eval",
        "--methods",
        "tracker",
        "--seed",
        "7",
        "--replay",
        "multi-goal/1",
        "--out",
        &d,
    ]);
    let met = recorded["tcr"] == 1.0;
    assert_eq!(code, if met { 0 } else { 1 }, "{out}{err}");
    assert!(out.contains("with tracker"), "{out}");
    for f in ["log.jsonl", "summary.json", "trajectory.png", "report.html"] {
        assert!(replay_dir.join(f).is_file(), "{f} written");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(replay_dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["tcr"], recorded["tcr"]);
    assert_eq!(summary["fixes"].as_f64(), recorded["fixes"].as_f64());
    assert_eq!(summary["reward"], recorded["reward"]);
    for bad in ["multi-goal", "multigoal/1", "explore/x"] {
        let (code, _, err) = guidec(&["eval", "--methods", "tracker", "--replay", bad, "--out", &d]);
        assert_eq!(code, 2, "{bad}: {err}");
        assert!(
            err.contains("TASK/TRIAL") || err.contains("task type") || err.contains("trial number"),
            "{err}"
        );
    }
    let (code, _, err) = guidec(&["eval", "--methods", "tracker,sac", "--replay", "explore/1", "--out", &d]);
    assert_eq!(code, 2);
    assert!(err.contains("one method"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `guidec train --threads N` only sets how many threads candle's matrix
/// products use (default 1, the fastest on two cores): the trained weights
/// are the same bit for bit on one thread or two, at a width (256) whose
/// products candle does split, so the default changes no model. A count
/// of 0 is a usage error.
/// Counts of 0, time limits that are not positive seconds, and a training
/// that would end before its first update are usage errors that name the
/// flag: not values quietly raised to 1, a run ended before its first
/// decision or a NaN limit that never ends it, or a random actor written
/// under a trained one's card.
#[test]
fn flag_values_that_cannot_run_are_usage_errors() {
    let dir = std::env::temp_dir().join(format!("guidec-counts-{}", std::process::id()));
    let out = dir.to_string_lossy().into_owned();
    let cases: [(&[&str], &str); 28] = [
        (&["run", "missions/paper/avoid.yaml", "--max-time=-5"], "--max-time"),
        (
            &["run", "missions/paper/avoid.yaml", "--gps-sigma-floor", "0"],
            "--gps-sigma-floor",
        ),
        (
            &["run", "missions/paper/avoid.yaml", "--gps-sigma-floor", "nan"],
            "--gps-sigma-floor",
        ),
        (
            &["run", "missions/paper/avoid.yaml", "--gps-sigma-floor", "1e9"],
            "--gps-sigma-floor",
        ),
        (&["run", "missions/paper/avoid.yaml", "--fix-gate", "0"], "--fix-gate"),
        (&["run", "missions/paper/avoid.yaml", "--fix-gate", "nan"], "--fix-gate"),
        (
            &["run", "missions/paper/avoid.yaml", "--fix-gate", "20", "--no-fix-gate"],
            "--fix-gate",
        ),
        (&["run", "missions/paper/avoid.yaml", "--max-time", "nan"], "--max-time"),
        (&["run", "missions/paper/avoid.yaml", "--max-time", "inf"], "--max-time"),
        (
            &["run", "missions/paper/avoid.yaml", "--abort-after", "0"],
            "--abort-after",
        ),
        // a flag for the other target: the boat's link on the simulator
        // (a forgotten `--target asv` must not run the simulator), the
        // simulator's water and start on a boat
        (
            &["run", "missions/paper/avoid.yaml", "--link", "udpout:127.0.0.1:14550"],
            "`--link` is for `--target asv`",
        ),
        (
            &["run", "missions/paper/avoid.yaml", "--insecure"],
            "`--insecure` is for",
        ),
        (
            &["run", "missions/paper/avoid.yaml", "--signing-key", "k.txt"],
            "`--signing-key` is for",
        ),
        (
            &["run", "missions/paper/avoid.yaml", "--abort-after", "5"],
            "`--abort-after` is for",
        ),
        (
            &[
                "run",
                "missions/paper/avoid.yaml",
                "--fix-message",
                "global-position-int",
            ],
            "`--fix-message` is for",
        ),
        (
            &["run", "missions/paper/avoid.yaml", "--target", "asv", "--calm"],
            "`--calm` is for the simulator",
        ),
        (
            &["run", "missions/paper/avoid.yaml", "--target", "asv", "--start", "1,2"],
            "`--start` is for the simulator",
        ),
        (
            &[
                "run",
                "missions/paper/avoid.yaml",
                "--target",
                "asv",
                "--link",
                "udpout:127.0.0.1:14550",
                "--insecure",
                "--realtime",
            ],
            "`--realtime` is for the simulator",
        ),
        (&["eval", "--trials", "0"], "--trials"),
        (&["eval", "--map", "generated", "--lakes", "0"], "--lakes"),
        (&["eval", "--threads", "0"], "--threads"),
        (&["eval", "--trials", "many"], "--trials"),
        (&["eval", "--methods", "g-sac,,sac"], "an empty method name"),
        (&["eval", "--methods", "sac,g-sac,sac"], "--methods names `sac` twice"),
        (&["train", "--algo", "g-sac", "--steps", "0"], "--steps"),
        (&["train", "--algo", "sac", "--eval-trials", "0"], "--eval-trials"),
        (
            &["train", "--algo", "cvar", "--updates-per-step", "0"],
            "--updates-per-step",
        ),
        (&["train", "--algo", "g-sac", "--steps", "1500"], "--warmup of 2000"),
    ];
    for (args, flag) in cases {
        let mut argv = args.to_vec();
        argv.extend(["--out", &out]);
        let (code, stdout, err) = guidec(&argv);
        assert_eq!(code, 2, "{argv:?}: {stdout}{err}");
        assert!(err.contains(flag), "{argv:?}: {err}");
        assert!(!dir.exists(), "{argv:?} wrote {}", dir.display());
    }
    // the same steps pass the check once the warm-up is shorter, and PPO
    // has none (an unknown --tasks, checked after it, stops them)
    for (algo, warmup) in [("g-sac", "100"), ("g-ppo", "2000")] {
        let argv = [
            "train", "--algo", algo, "--steps", "1500", "--warmup", warmup, "--tasks", "nope", "--out", &out,
        ];
        let (code, _, err) = guidec(&argv);
        assert_eq!(code, 2, "{argv:?}");
        assert!(err.contains("unknown task type `nope`"), "{argv:?}: {err}");
    }
}

#[test]
fn training_threads_do_not_change_the_weights() {
    let dir = std::env::temp_dir().join(format!("guidec-threads-{}", std::process::id()));
    let train = |threads: &str| -> Vec<u8> {
        let out = dir.join(threads);
        let (code, stdout, err) = guidec(&[
            "train",
            "--algo",
            "g-sac",
            "--steps",
            "400",
            "--warmup",
            "200",
            "--hidden",
            "256,256",
            "--eval-every",
            "0",
            "--final-trials",
            "0",
            "--checkpoint-every",
            "0",
            "--threads",
            threads,
            "--out",
            &out.to_string_lossy(),
        ]);
        assert_eq!(code, 0, "{err}");
        // with the evaluations off the last actor is kept, and said so
        // rather than given a quick-eval TCR of 0 %
        assert!(
            stdout.contains("kept the actor of step 400 (no evaluation ran"),
            "{stdout}"
        );
        std::fs::read(out.join("actor.safetensors")).unwrap()
    };
    let one = train("1");
    assert!(one == train("2"), "one thread and two trained different weights");
    let (code, _, err) = guidec(&[
        "train",
        "--algo",
        "g-sac",
        "--threads",
        "0",
        "--out",
        &dir.to_string_lossy(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--threads"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--gps-sigma-floor` is the best accuracy a fix is weighed at: the
/// simulator's fixes state 0.5 m, so a lower floor leaves a run as it was
/// to the byte, and a higher one makes the estimate after the first fix
/// wider.
#[test]
fn the_gps_sigma_floor_reaches_the_estimator() {
    let dir = std::env::temp_dir().join(format!("guidec-sigma-floor-{}", std::process::id()));
    let run = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let o = out.to_string_lossy().into_owned();
        let mut argv = vec!["run", "missions/paper/avoid.yaml", "--quiet", "--out", &o];
        argv.extend(extra);
        let (code, stdout, err) = guidec(&argv);
        assert!(code == 0 || code == 1, "{argv:?}: {stdout}{err}");
        std::fs::read_to_string(out.join("log.jsonl")).expect("log")
    };
    let base = run("base", &[]);
    assert_eq!(run("fine", &["--gps-sigma-floor", "0.1"]), base);
    let coarse = run("coarse", &["--gps-sigma-floor", "3"]);
    let after_first_fix = |log: &str| -> f64 {
        let line = log
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).expect("json line"))
            .find(|v| v["fix"] == true)
            .expect("the run takes a fix");
        line["u"].as_f64().expect("u")
    };
    let (b, c) = (after_first_fix(&base), after_first_fix(&coarse));
    assert!(
        c > b + 1.0,
        "u after the first fix: {b} at the default floor, {c} at 3 m"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
