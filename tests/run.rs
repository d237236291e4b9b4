//! The executor on the simulator: every paper mission runs and writes its
//! outputs, exit codes, determinism, the shield keeping a hostile policy
//! off the shore (and, with `fence_keep_outs`, out of a keep-out), a log
//! that survives SIGKILL, the reward charging a left path corridor
//! once per leg, and the reward's legs following the observation's (a
//! goal's bonus paid when the estimate completes it, if the truth met it;
//! legs done at the start earning nothing), and the objectives the monitor
//! judges met counted once each in the step that met them, the last
//! decision's "end at" included, the fixes (three at most per goal leg)
//! the executor takes before reaching a goal its estimate cannot back, and
//! no policy fix the mission forbids.

use guidec::exec::sim::SimTarget;
use guidec::exec::{self, RunOptions};
use guidec::mission::{self, CheckOptions, MapCache};
use guidec::plan::legs::LegKind;
use guidec::plan::{Plan, TsumSource};
use guidec::policy::{Observation, Policy};
use guidec::report::log::{EventKind, LogLine};
use guidec::world::completion::Completion;
use guidec::world::{Action, WorldConfig};
use std::path::Path;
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

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("guidec-run-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn read_summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn read_lines(path: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("bad log line {l:?}: {e}")))
        .collect()
}

#[test]
fn every_paper_mission_runs_in_sim_and_writes_its_outputs() {
    for f in mission::collect_files(Path::new("missions/paper")).unwrap() {
        let dir = tmp(&f.file_stem().unwrap().to_string_lossy());
        let (code, out, err) = guidec(&[
            "run",
            f.to_str().unwrap(),
            "--target",
            "sim",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(code == 0 || code == 1, "{}: exit {code}\n{out}\n{err}", f.display());
        let lines = read_lines(&dir.join("log.jsonl"));
        let summary = read_summary(&dir);
        assert_eq!(summary["decisions"].as_u64().unwrap() as usize, lines.len());
        assert_eq!(summary["exit_code"].as_i64().unwrap() as i32, code, "{}", f.display());
        let fixes = lines.iter().filter(|l| l["fix"].as_bool().unwrap()).count();
        assert_eq!(summary["fixes"].as_u64().unwrap() as usize, fixes);
        for l in &lines {
            assert!(l["truth"].is_object(), "sim lines carry the truth");
        }
        for f in ["trajectory.png", "trajectory.svg", "report.html"] {
            let len = std::fs::metadata(dir.join(f)).map(|m| m.len()).unwrap_or(0);
            assert!(len > 1000, "{}: {f} missing or empty", dir.display());
        }
        assert!(out.contains("TCR"), "{out}");
        if code == 1 {
            assert!(
                err.contains("objective-unmet") || err.contains("constraint-violated"),
                "{err}"
            );
        }
        // passed: the outputs go (a failing test leaves them to look at)
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn the_summary_records_the_options_the_run_was_made_with() {
    let dir = tmp("options");
    let (code, out, err) = guidec(&[
        "run",
        "missions/paper/waypoint.yaml",
        "--seed",
        "7",
        "--max-time",
        "20",
        "--no-fence-keep-outs",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(code == 0 || code == 1, "exit {code}\n{out}\n{err}");
    let summary = read_summary(&dir);
    let o = &summary["options"];
    assert_eq!(o["seed"], 7, "{o}");
    assert_eq!(summary["seed"], 7);
    assert_eq!(o["max_time_s"], 20.0);
    assert_eq!(o["time_budget_s"], 20.0);
    assert_eq!(o["shield"]["fence_keep_outs"], false);
    assert_eq!(o["shield"]["margin_m"], 0.5);
    assert_eq!(o["goal_aim"], guidec::policy::observation::GOAL_AIM);
    assert_eq!(o["ekf"]["r_gps"], 0.5);
    assert!(o["fix_gate"].is_null(), "the simulator gates no fix: {o}");
    assert!(o["reward"]["collision_penalty"].as_f64().unwrap() > 0.0);
    assert!(summary["duration_s"].as_f64().unwrap() <= 20.0 + 1e-9);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_summary_names_the_model_that_drove() {
    // a copy of the shipped G-SAC with another least r95 on its card: the
    // summary must name the copy, its two files' hashes and the card's mask
    let models = tmp("identity-models");
    let copy = models.join("g-sac-copy");
    std::fs::create_dir_all(&copy).unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/g-sac");
    let actor = std::fs::read(shipped.join("actor.safetensors")).unwrap();
    std::fs::write(copy.join("actor.safetensors"), &actor).unwrap();
    let mut card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(shipped.join("card.json")).unwrap()).unwrap();
    card["fix_min_u"] = serde_json::json!(2.4);
    let card_text = serde_json::to_string_pretty(&card).unwrap();
    std::fs::write(copy.join("card.json"), &card_text).unwrap();
    let dir = tmp("identity");
    let run = |policy: &str| {
        let (code, out, err) = guidec(&[
            "run",
            "missions/paper/waypoint.yaml",
            "--policy",
            policy,
            "--max-time",
            "10",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(code == 0 || code == 1, "exit {code}\n{out}\n{err}");
    };
    run(copy.to_str().unwrap());
    let m = &read_summary(&dir)["model"];
    assert_eq!(m["folder"], copy.canonicalize().unwrap().display().to_string(), "{m}");
    assert_eq!(m["algorithm"], "g-sac");
    assert_eq!(m["actor_sha256"], guidec::plan::sha256(&actor));
    assert_eq!(m["card_sha256"], guidec::plan::sha256(card_text.as_bytes()));
    assert_eq!(m["fix_min_u"], 2.4);
    assert_eq!(m["fix_floor"], card["fix_floor"]);
    assert_eq!(m["training_seed"], card["training"]["seed"]);
    assert_eq!(m["kept_actor_step"], card["training"]["kept_actor_step"]);
    assert_eq!(m["source"], card["training"]["source"]);
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let sha = guidec::plan::sha256(&actor);
    assert!(html.contains(&format!("{}…", &sha[..12])), "the report names the actor");
    // a policy without weights has no model to name
    run("tracker");
    let summary = read_summary(&dir);
    assert_eq!(summary["policy"], "tracker");
    assert!(summary.get("model").is_none(), "{summary}");
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&models);
}

#[test]
fn exit_codes() {
    // unreadable input, unknown policy: 2
    let (code, _, err) = guidec(&["run", "missions/paper/nope.yaml"]);
    assert_eq!(code, 2, "{err}");
    let dir = tmp("badpolicy");
    let (code, _, err) = guidec(&[
        "run",
        "missions/paper/waypoint.yaml",
        "--policy",
        "trackr",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("did you mean `tracker`"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
    // an invalid mission: its diagnostics, exit 2
    let (code, _, err) = guidec(&["run", "missions/invalid/unknown-landmark.yaml"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("unknown-landmark"), "{err}");
    // out of time: unmet, exit 1, with a diagnostic on the mission text
    let dir = tmp("short");
    let (code, _, err) = guidec(&[
        "run",
        "missions/paper/multi-goal.yaml",
        "--max-time",
        "20",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("objective-unmet"), "{err}");
    assert!(err.contains("go around the right fountain"), "{err}");
    // passed: the outputs go (a failing test leaves them to look at)
    let _ = std::fs::remove_dir_all(&dir);
}

fn plan_of(path: &str) -> (Plan, std::sync::Arc<guidec::map::Map>) {
    let mut maps = MapCache::default();
    let c = mission::check_file(Path::new(path), &CheckOptions::default(), &mut maps).unwrap();
    let map = c.map.unwrap();
    (Plan::compile(c.mission.unwrap(), &map, TsumSource::Reference), map)
}

/// The plan of a lake mission whose task text is `task`, written to a
/// fresh folder named `name`.
fn plan_of_task(name: &str, task: &str) -> (Plan, std::sync::Arc<guidec::map::Map>) {
    plan_of_mission(name, task, "")
}

/// [`plan_of_task`] with `rest` (further top-level blocks) after the task.
fn plan_of_mission(name: &str, task: &str, rest: &str) -> (Plan, std::sync::Arc<guidec::map::Map>) {
    let dir = tmp(name);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("mission.yaml");
    std::fs::write(&file, format!("mission: {name}\nmap: lake\ntask: {task}\n{rest}")).unwrap();
    let plan = plan_of(file.to_str().unwrap());
    // the plan holds the mission in memory; the file is not read again
    let _ = std::fs::remove_dir_all(&dir);
    plan
}

fn run_with(plan: &Plan, map: &guidec::map::Map, policy: &mut dyn Policy, seed: u64, max: f64) -> exec::RunOutput {
    let start = plan.start_pose(map);
    let mut target = SimTarget::new(map, start, seed, WorldConfig::default(), false).unwrap();
    let opts = RunOptions {
        seed,
        max_time_s: Some(max),
        ..RunOptions::default()
    };
    exec::execute(plan, map, &mut target, policy, &opts, &mut |_: &LogLine| Ok(())).unwrap()
}

#[test]
fn a_run_is_deterministic_for_its_seed() {
    let (plan, map) = plan_of("missions/paper/fig3-fountains.yaml");
    let a = run_with(
        &plan,
        &map,
        guidec::policy::by_name("tracker").unwrap().as_mut(),
        7,
        400.0,
    );
    let b = run_with(
        &plan,
        &map,
        guidec::policy::by_name("tracker").unwrap().as_mut(),
        7,
        400.0,
    );
    assert_eq!(a.lines, b.lines);
    assert_eq!(a.completion, b.completion);
    let c = run_with(
        &plan,
        &map,
        guidec::policy::by_name("tracker").unwrap().as_mut(),
        8,
        400.0,
    );
    assert_ne!(a.lines, c.lines, "another seed, another run");
}

/// A hostile policy: full throttle on one heading (rad) whatever it
/// sees, never asking for a fix.
struct Rammer(f64);

impl Policy for Rammer {
    fn name(&self) -> &str {
        "rammer"
    }
    fn reset(&mut self, _: &Plan, _: &guidec::map::Map, _: u64) {}
    fn act(&mut self, _: &Observation) -> Action {
        Action::new(85.0, self.0, false)
    }
}

#[test]
fn the_shield_keeps_a_hostile_policy_off_the_shore() {
    let (plan, map) = plan_of("missions/paper/waypoint.yaml");
    for seed in 0..3 {
        // north, into the north shore
        let out = run_with(&plan, &map, &mut Rammer(std::f64::consts::FRAC_PI_2), seed, 240.0);
        let shield_events = out
            .lines
            .iter()
            .flat_map(|l| &l.events)
            .filter(|e| e.kind == EventKind::Shield)
            .count();
        assert!(shield_events > 0, "the shield had to act");
        assert_eq!(
            out.summary.collisions, 0,
            "seed {seed}: the shield let the hull hit something"
        );
        let forced = out.lines.iter().filter(|l| l.fix).count();
        assert!(forced > 0, "u grows while it presses on the fence: fixes are forced");
    }
}

#[test]
fn with_fence_keep_outs_the_shield_keeps_a_hostile_policy_out_of_a_keep_out() {
    let (plan, map) = plan_of_task(
        "trespass",
        "Start at the dock, go to (30, 30) and avoid the top-right quadrant.",
    );
    let avoid = plan
        .mission
        .constraints
        .iter()
        .position(|c| matches!(c.kind, guidec::mission::ir::ConstraintKind::Avoid { .. }))
        .expect("the mission avoids the quadrant");
    // north-east from the dock, across the quadrant
    let run = |seed: u64, fence_keep_outs: bool| {
        let mut target = SimTarget::new(&map, plan.start_pose(&map), seed, WorldConfig::default(), false).unwrap();
        let opts = RunOptions {
            seed,
            max_time_s: Some(240.0),
            shield: guidec::exec::shield::ShieldConfig {
                fence_keep_outs,
                ..Default::default()
            },
            ..RunOptions::default()
        };
        exec::execute(
            &plan,
            &map,
            &mut target,
            &mut Rammer(std::f64::consts::FRAC_PI_4),
            &opts,
            &mut |_: &LogLine| Ok(()),
        )
        .unwrap()
    };
    let kept = |out: &exec::RunOutput| {
        let v = out
            .completion
            .verdicts
            .iter()
            .find(|v| v.role == "constraint" && v.index == avoid)
            .unwrap();
        (v.met, v.detail.clone())
    };
    for seed in 0..3 {
        // by default the fence is the shore's alone: the policy goes in
        let (met, detail) = kept(&run(seed, false));
        assert!(
            !met,
            "seed {seed}: without the keep-out fence the quadrant was kept: {detail}"
        );
        let out = run(seed, true);
        let fenced: Vec<_> = out
            .lines
            .iter()
            .flat_map(|l| &l.events)
            .filter(|e| e.message.starts_with("keep-out fence (3 m from "))
            .collect();
        assert!(!fenced.is_empty(), "seed {seed}: the keep-out's fence had to act");
        assert!(
            fenced
                .iter()
                .all(|e| e.span == Some(plan.mission.constraints[avoid].span)),
            "its events cite the constraint"
        );
        let (met, detail) = kept(&out);
        assert!(met, "seed {seed}: {detail}");
        assert_eq!(out.summary.collisions, 0, "seed {seed}");
    }
}

#[cfg(unix)]
#[test]
fn a_run_killed_with_sigkill_leaves_a_log_whose_every_line_parses() {
    let dir = tmp("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_guidec"))
        .args([
            "run",
            "missions/paper/multi-goal.yaml",
            "--realtime",
            "-q",
            "--out",
            dir.to_str().unwrap(),
        ])
        .spawn()
        .unwrap();
    let log = dir.join("log.jsonl");
    let t0 = std::time::Instant::now();
    // wait until a few lines are out, then kill without warning
    while t0.elapsed().as_secs_f64() < 20.0 {
        std::thread::sleep(std::time::Duration::from_millis(200));
        if std::fs::read_to_string(&log).map(|t| t.lines().count()).unwrap_or(0) >= 3 {
            break;
        }
    }
    child.kill().unwrap(); // SIGKILL on unix
    child.wait().unwrap();
    let lines = read_lines(&log);
    assert!(lines.len() >= 3, "{} lines", lines.len());
    let back = guidec::report::log::read_log(&log).unwrap();
    assert_eq!(back.len(), lines.len());
    assert!(!dir.join("summary.json").exists(), "killed before the end");
    // passed: the outputs go (a failing test leaves them to look at)
    let _ = std::fs::remove_dir_all(&dir);
}

/// Drives a run step by step and sums how many path corridors the reward
/// charged as left.
fn corridors_charged(plan: &Plan, map: &guidec::map::Map, policy: &mut dyn Policy, seed: u64) -> usize {
    let mut target = SimTarget::new(map, plan.start_pose(map), seed, WorldConfig::default(), false).unwrap();
    let opts = RunOptions {
        seed,
        max_time_s: Some(200.0),
        ..RunOptions::default()
    };
    policy.reset(plan, map, seed);
    let mut s = exec::Session::start(plan, map, &mut target, &opts).unwrap();
    let mut left = 0;
    while let Some(o) = s.observe() {
        let a = policy.act(o);
        match s.step(a) {
            Some(info) => left += info.facts.corridors_left,
            None => break,
        }
    }
    left
}

/// Leaving a circle's 3.5 m corridor fails its criterion for good; the
/// reward charges it once per leg, however long the boat stays out, and
/// not at all while the boat keeps to the corridor.
#[test]
fn leaving_a_path_corridor_is_charged_once_per_leg() {
    let (plan, map) = plan_of("missions/paper/perimeter.yaml");
    assert!(
        plan.legs
            .iter()
            .any(|l| matches!(l.kind, guidec::plan::legs::LegKind::Follow { .. })),
        "the mission has a path to follow"
    );
    assert_eq!(
        corridors_charged(&plan, &map, &mut Rammer(std::f64::consts::FRAC_PI_2), 1),
        1
    );
    assert_eq!(
        corridors_charged(&plan, &map, guidec::policy::by_name("tracker").unwrap().as_mut(), 1),
        0
    );
}

/// The simulator with what each decision sensed tampered with by `tamper`
/// (called with the decision's index, from 0).
struct Tampered<F: FnMut(usize, &mut exec::target::Sensed)> {
    inner: SimTarget,
    decision: usize,
    tamper: F,
}

impl<F: FnMut(usize, &mut exec::target::Sensed)> Tampered<F> {
    fn new(inner: SimTarget, tamper: F) -> Self {
        Tampered {
            inner,
            decision: 0,
            tamper,
        }
    }
}

impl<F: FnMut(usize, &mut exec::target::Sensed)> exec::target::Target for Tampered<F> {
    fn name(&self) -> &'static str {
        "sim"
    }
    fn start(&mut self) -> Result<Option<guidec::world::Pose>, exec::target::TargetError> {
        self.inner.start()
    }
    fn step(&mut self, cmd: &exec::target::Command) -> Result<exec::target::Sensed, exec::target::TargetError> {
        let mut s = self.inner.step(cmd)?;
        (self.tamper)(self.decision, &mut s);
        self.decision += 1;
        Ok(s)
    }
    fn stop(&mut self) -> Result<(), exec::target::TargetError> {
        self.inner.stop()
    }
}

/// Steers straight for the observation's goal and asks for an exact fix
/// at every decision (`Homing(true)`) or never (`Homing(false)`, blind).
struct Homing(bool);

impl Policy for Homing {
    fn name(&self) -> &str {
        if self.0 { "fix-hungry" } else { "blind" }
    }
    fn reset(&mut self, _: &Plan, _: &guidec::map::Map, _: u64) {}
    fn act(&mut self, o: &Observation) -> Action {
        Action::new(40.0, o.estimate.pose.heading + o.theta_goal, self.0)
    }
}

/// For one run on a biased sensor: the decision at which the truth first
/// came within the goal's tolerance, the one at which the estimate's leg
/// moved on, and the leg bonuses paid (decision, count). The mission is
/// Table I's waypoint one with the `localization:` block `localization`
/// ("" for none).
fn goal_bonus_run(name: &str, scale: f64, localization: &str) -> (Option<usize>, Option<usize>, Vec<(usize, usize)>) {
    let (plan, map) = plan_of_mission(name, "Visit (70, 80).", localization);
    let guidec::plan::legs::LegKind::Goal { point, tolerance_m } = plan.legs[0].kind.clone() else {
        panic!("the waypoint mission's first leg is a goal");
    };
    let inner = SimTarget::new(&map, plan.start_pose(&map), 3, WorldConfig::calm(), false).unwrap();
    // the water-speed sensor reads `scale` × the truth, so the estimate
    // runs behind (< 1) or ahead (> 1) of the boat
    let mut target = Tampered::new(inner, move |_, s| {
        for m in &mut s.samples {
            m.water_speed *= scale;
        }
    });
    let opts = RunOptions {
        seed: 3,
        max_time_s: Some(400.0),
        ..RunOptions::default()
    };
    let mut s = exec::Session::start(&plan, &map, &mut target, &opts).unwrap();
    let (mut truth_met, mut moved_on, mut paid) = (None, None, Vec::new());
    let mut i = 0;
    while let Some(o) = s.observe() {
        let a = Homing(false).act(o);
        let Some(info) = s.step(a) else { break };
        let t = info.line.truth.unwrap();
        if truth_met.is_none() && (t.x - point.x).hypot(t.y - point.y) <= tolerance_m {
            truth_met = Some(i);
        }
        if info.facts.legs_completed > 0 {
            paid.push((i, info.facts.legs_completed));
        }
        if moved_on.is_none() && s.observe().is_none_or(|o| o.leg > 0) {
            moved_on = Some(i);
        }
        i += 1;
    }
    (truth_met, moved_on, paid)
}

/// The reward's legs are the observation's: a goal's bonus is paid when the
/// estimate reaches it (the policy then steers for the next leg), and only
/// if the truth met the goal during the leg. Reached in truth first: paid
/// once the estimate agrees. Reached in belief only: never paid.
#[test]
fn a_goal_bonus_is_paid_when_the_estimate_completes_the_leg_and_the_truth_met_it() {
    // the estimate lags: the truth passes through the goal first
    let (truth_met, moved_on, paid) = goal_bonus_run("bonus-lags", 0.8, "");
    let (truth_met, moved_on) = (
        truth_met.expect("the truth met the goal"),
        moved_on.expect("the leg ended"),
    );
    assert!(truth_met < moved_on, "truth at {truth_met}, estimate at {moved_on}");
    assert_eq!(paid, vec![(moved_on, 1)], "paid once, when the estimate moved on");

    // the estimate runs ahead, and with no fix to be had the executor
    // cannot confirm the arrival: the leg ends in belief, the truth short
    let (truth_met, moved_on, paid) = goal_bonus_run("bonus-ahead", 1.5, "localization:\n  max_fixes: 0\n");
    assert!(moved_on.is_some(), "the leg ended in belief");
    assert_eq!(truth_met, None, "the truth never came within the tolerance");
    assert!(paid.is_empty(), "no bonus for a goal met only in belief: {paid:?}");
}

/// One run of a blind policy (never asks for a fix) to the lake's (70, 80)
/// on a water-speed sensor reading 1.5 × the truth, so the estimate runs
/// ahead of the boat and its r95 grows past the goal's 1.5 m tolerance;
/// `localization` is the mission's `localization:` block ("" for none).
/// Returns the decisions at which the executor forced a fix to confirm the
/// arrival (with u then), the decision at which the goal leg ended, and the
/// run's fixes.
fn arrival_run(name: &str, localization: &str, bias: f64) -> Arrival {
    arrival_run_with(name, localization, bias, &mut Homing(false))
}

/// [`arrival_run`] with another policy than the blind one.
fn arrival_run_with(name: &str, localization: &str, bias: f64, policy: &mut dyn Policy) -> Arrival {
    let (plan, map) = plan_of_mission(name, "Visit (70, 80).", localization);
    let inner = SimTarget::new(&map, plan.start_pose(&map), 3, WorldConfig::calm(), false).unwrap();
    let mut target = Tampered::new(inner, move |_, s| {
        for m in &mut s.samples {
            m.water_speed *= bias;
        }
    });
    let opts = RunOptions {
        seed: 3,
        max_time_s: Some(400.0),
        ..RunOptions::default()
    };
    let mut s = exec::Session::start(&plan, &map, &mut target, &opts).unwrap();
    let (mut forced, mut ended, mut truth_at_end) = (Vec::new(), None, f64::INFINITY);
    let mut i = 0;
    while let Some(o) = s.observe() {
        let (a, u) = (policy.act(o), o.u);
        let Some(info) = s.step(a) else { break };
        let arrival = info
            .line
            .events
            .iter()
            .find(|e| e.kind == EventKind::ForcedFix && e.message.starts_with("arrival unconfirmed"));
        if let Some(e) = arrival {
            assert!(info.line.action.exact_fix, "the forced fix is in the command sent");
            let span = e.span.expect("the event cites the goal's objective");
            assert_eq!(plan.mission.text_of(span).trim_end_matches('.'), "Visit (70, 80)");
            forced.push((i, u));
        }
        if ended.is_none() && s.observe().is_none_or(|o| o.leg > 0) {
            ended = Some(i);
            if let Some(t) = &info.line.truth {
                truth_at_end = (t.x - 70.0).hypot(t.y - 80.0);
            }
        }
        i += 1;
    }
    Arrival {
        forced,
        ended,
        fixes: s.fixes(),
        truth_at_end,
    }
}

/// What [`arrival_run`] saw: the forced arrival fixes (decision, u before
/// it), the decision the goal leg ended at, and the run's fixes.
struct Arrival {
    forced: Vec<(usize, f64)>,
    ended: Option<usize>,
    fixes: u64,
    /// The truth's distance from the goal when the goal leg ended
    /// (infinite if it did not).
    truth_at_end: f64,
}

/// One run on `task` in calm water of a creeping policy, steering for its
/// goal at 1 N·m (0.07 m/s through still water) and never asking for a
/// fix: for each decision, the
/// kind of leg it was taken on (true: a goal leg), the throttle sent and
/// whether the shield changed the action; and the decision the run's
/// last leg ended at.
fn creep_run(name: &str, task: &str) -> (Vec<(bool, f64, bool)>, Option<usize>) {
    let (plan, map) = plan_of_mission(name, task, "");
    let mut target = SimTarget::new(&map, plan.start_pose(&map), 5, WorldConfig::calm(), false).unwrap();
    let opts = RunOptions {
        seed: 5,
        max_time_s: Some(300.0),
        ..RunOptions::default()
    };
    let mut s = exec::Session::start(&plan, &map, &mut target, &opts).unwrap();
    let (mut steps, mut done, mut i) = (Vec::new(), None, 0);
    while let Some(o) = s.observe() {
        let goal_leg = matches!(plan.legs[o.leg].kind, LegKind::Goal { .. });
        let creep = Action::new(1.0, o.estimate.pose.heading + o.theta_goal, false);
        let Some(info) = s.step(creep) else { break };
        let shielded = info.line.events.iter().any(|e| e.kind == EventKind::Shield);
        steps.push((goal_leg, info.line.action.throttle, shielded));
        if done.is_none() && s.observe().is_none() {
            done = Some(i);
        }
        i += 1;
    }
    (steps, done)
}

/// On a goal leg the executor lifts a creeping throttle to the headway of
/// `GOAL_HEADWAY` (a hull at a few N·m near its goal is held off it by
/// water the estimator does not know, while the estimate closes on it), so
/// a creeping policy reaches its goal in the time headway takes; off a goal
/// leg the policy's throttle is what is sent.
#[test]
fn a_goal_leg_keeps_headway() {
    let floor = guidec::world::VesselParams::SURVEYOR.throttle_for(exec::GOAL_HEADWAY);
    assert!((floor - 5.1).abs() < 1e-9, "0.3 m/s through still water: {floor}");
    // 10.3 m from the dock's berth: 34 s at 0.3 m/s, 140 s at 1 N·m
    let (steps, done) = creep_run("headway-goal", "Start at the dock, then go to (44, 30).");
    let done = done.expect("the creeping policy reached its goal");
    assert!(done < 60, "reached at decision {done}, not with headway");
    let lifted = steps.iter().filter(|(goal, _, shielded)| *goal && !shielded);
    assert!(lifted.clone().count() > 20);
    for (_, throttle, _) in lifted {
        assert!((throttle - floor).abs() < 1e-9, "the floor, not more: {throttle}");
    }
    // a path leg: the policy's 1 N·m stands wherever the shield let it be
    let (steps, _) = creep_run("headway-path", "Start at the dock. Go around the left fountain.");
    let path: Vec<f64> = steps
        .iter()
        .filter(|(goal, _, shielded)| !goal && !shielded)
        .map(|s| s.1)
        .collect();
    assert!(path.len() > 20, "{} decisions on the path", path.len());
    assert!(path.iter().all(|&t| (t - 1.0).abs() < 1e-9), "{path:?}");
}

/// The blind policy, but asking for a fix whenever u is past its bound.
struct FixAbove(f64);

impl Policy for FixAbove {
    fn name(&self) -> &str {
        "fix-above"
    }
    fn reset(&mut self, _: &Plan, _: &guidec::map::Map, _: u64) {}
    fn act(&mut self, o: &Observation) -> Action {
        Action::new(40.0, o.estimate.pose.heading + o.theta_goal, o.u > self.0)
    }
}

/// Reaching a goal's aim disc on an estimate whose r95 is beyond what the
/// goal's tolerance leaves past that disc leaves the truth up to u + the
/// aim's radius away (the evaluation's near misses): the executor takes an
/// exact fix just before, whatever the policy chose, again when the fix
/// moved the arrival off and u is past that bound once more (never on the
/// decision right after a fix), at most `ARRIVAL_FIXES` times per leg, and
/// only where the mission lets it (its budget, its no-GPS zones).
#[test]
fn a_goal_the_estimate_cannot_back_gets_a_fix_before_it_is_reached() {
    // the water-speed sensor reads 1.5 × the truth: the estimate runs ahead
    let Arrival {
        forced, ended, fixes, ..
    } = arrival_run("arrival-free", "", 1.5);
    let ended = ended.expect("the goal leg ended");
    assert!(
        (2..=exec::ARRIVAL_FIXES).contains(&forced.len()),
        "the first fix moved the arrival off; re-armed, within the cap: {forced:?}"
    );
    // the leg ends anywhere on the aim disc: u must leave room for it
    let backed = (1.0 - guidec::policy::observation::GOAL_AIM) * 1.5;
    for &(at, u) in &forced {
        assert!(
            u > backed,
            "forced only while u ({u:.2} m) is beyond the {backed:.2} m the tolerance backs"
        );
        assert!(at <= ended, "before the leg ended: fix at {at}, end at {ended}");
    }
    assert!(
        forced.windows(2).all(|w| w[1].0 > w[0].0 + 1),
        "never on the decision after a fix landed: {forced:?}"
    );
    assert_eq!(
        fixes,
        forced.len() as u64,
        "the blind policy asked for none; the executor took them"
    );

    // a policy that keeps u under 1.4 m arrives with u under the
    // tolerance but past what it backs from the aim disc's edge: a fix
    // still comes first, one per approach (the decision after it is left
    // alone), and the truth is then within the tolerance
    let a = arrival_run_with("arrival-tight", "", 1.0, &mut FixAbove(1.4));
    assert!(!a.forced.is_empty(), "u between {backed:.2} and 1.5 m at the arrival");
    for &(_, u) in &a.forced {
        assert!(u > backed && u < 1.6, "{:?}", a.forced);
    }
    assert!(a.truth_at_end < 1.5, "the truth {:.2} m from the goal", a.truth_at_end);

    // a sensor five times off keeps moving the arrival: the cap holds
    let a = arrival_run("arrival-cap", "", 5.0);
    assert_eq!(a.forced.len(), exec::ARRIVAL_FIXES, "{:?}", a.forced);

    // no fix the mission does not allow: a spent budget, a no-GPS zone
    for (name, block) in [
        ("arrival-budget", "localization:\n  max_fixes: 0\n"),
        ("arrival-no-gps", "localization:\n  no_gps_in: [north half]\n"),
    ] {
        let Arrival {
            forced, ended, fixes, ..
        } = arrival_run(name, block, 1.5);
        assert!(forced.is_empty(), "{name}: {forced:?}");
        assert_eq!(fixes, 0, "{name}");
        assert!(ended.is_some(), "{name}: the leg still ends on the estimate alone");
    }

    // an estimate fixed every step never needs one
    let (steps, completed, _, _) = run_fixing_every_step("arrival-fixed", "Visit (70, 80).");
    assert!(completed);
    assert!(
        steps
            .iter()
            .all(|i| i.line.events.iter().all(|e| e.kind != EventKind::ForcedFix)),
        "no fix forced while every decision fixes"
    );
}

/// A policy's fix where the mission forbids one is not taken, whatever the
/// policy: the budget counts every fix of the run, a no-GPS zone is kept,
/// and the refusal is logged once per run of refusals, citing the
/// constraint's text.
#[test]
fn a_fix_the_mission_forbids_is_not_taken_for_a_policy() {
    for (name, block, clause) in [
        ("withheld-budget", "localization:\n  max_fixes: 3\n", "3"),
        (
            "withheld-no-gps",
            "localization:\n  no_gps_in: [north half]\n",
            "north half",
        ),
    ] {
        let (plan, map) = plan_of_mission(name, "Visit (70, 80).", block);
        let out = run_with(&plan, &map, &mut Homing(true), 5, 200.0);
        let events: Vec<_> = out.lines.iter().flat_map(|l| l.events.iter()).collect();
        let withheld: Vec<_> = events.iter().filter(|e| e.kind == EventKind::FixWithheld).collect();
        assert!(!withheld.is_empty(), "{name}: the policy's fixes were refused");
        for e in &withheld {
            let span = e.span.expect("a refusal cites the constraint");
            assert!(
                plan.mission.text_of(span).contains(clause),
                "{name}: {:?}",
                plan.mission.text_of(span)
            );
        }
        let shield_fixes = events
            .iter()
            .filter(|e| e.kind == EventKind::ForcedFix && e.message.starts_with("the shield's fix"))
            .count();
        let fixes = out.lines.iter().filter(|l| l.fix).count();
        if name == "withheld-budget" {
            assert_eq!(fixes - shield_fixes, 3, "{name}: the policy's fixes stop at the budget");
            assert_eq!(withheld.len(), 1, "{name}: one refusal logged for the run of them");
        } else {
            // every fix taken came outside the zone (or was the shield's)
            let north = |l: &&LogLine| l.estimate.y > 56.0;
            let inside = out.lines.iter().filter(|l| l.fix && north(l)).count();
            assert!(inside <= shield_fixes, "{name}: {inside} fixes in the zone");
            assert!(fixes > 0, "{name}: fixes outside the zone go through");
            // kept where the vehicle truly is, as the judge counts: a fix is
            // refused while the zone is within the estimate's reach (r95 and
            // a decision's travel), so no fix of the policy's lands inside
            let shield_fix = |l: &LogLine| {
                l.events
                    .iter()
                    .any(|e| e.kind == EventKind::ForcedFix && e.message.starts_with("the shield's fix"))
            };
            let truly_inside = out
                .lines
                .iter()
                .filter(|l| l.fix && !shield_fix(l) && l.truth.is_some_and(|t| t.y > 56.0))
                .count();
            assert_eq!(truly_inside, 0, "{name}: the policy's fixes with the truth in the zone");
            assert!(
                withheld
                    .iter()
                    .any(|e| e.message.contains("m from the estimate, within the")),
                "{name}: refused before the estimate reaches the zone: {:?}",
                withheld.iter().map(|e| &e.message).collect::<Vec<_>>()
            );
        }
    }
}

/// Legs already done where a run starts (the estimate is on them) are done
/// for the reward too: no bonus is paid for them, and progress is measured
/// on the leg the policy steers for from the first step.
#[test]
fn legs_done_at_the_start_earn_nothing_and_progress_counts_on_the_next() {
    let (plan, map) = plan_of_task(
        "start-on-goal",
        "Start at (50, 50). Go to (50, 50.3), then go to (62, 50).",
    );
    let mut target = SimTarget::new(&map, plan.start_pose(&map), 1, WorldConfig::calm(), false).unwrap();
    let opts = RunOptions {
        seed: 1,
        max_time_s: Some(60.0),
        ..RunOptions::default()
    };
    let mut s = exec::Session::start(&plan, &map, &mut target, &opts).unwrap();
    let first_leg = s.observe().unwrap().leg;
    assert!(
        first_leg >= 1,
        "the goal at the start is done before the first decision"
    );
    let (mut paid, mut progress) = (0, 0.0);
    for _ in 0..5 {
        let a = Homing(false).act(s.observe().unwrap());
        let info = s.step(a).unwrap();
        paid += info.facts.legs_completed;
        progress += info.facts.progress_m;
    }
    assert_eq!(paid, 0, "nothing was done for the legs met at the start");
    assert!(progress > 3.0, "progress toward (62, 50) counts: {progress:.2} m");
}

/// Runs `task` in calm water with a fix every step (the estimate is the
/// truth to within a metre), steering at the observation's goal; returns
/// every step, whether the run completed, the final verdicts and the log
/// lines (the final report's events added to the last).
fn run_fixing_every_step(name: &str, task: &str) -> (Vec<exec::StepInfo>, bool, Completion, Vec<LogLine>) {
    let (plan, map) = plan_of_task(name, task);
    let mut target = SimTarget::new(&map, plan.start_pose(&map), 1, WorldConfig::calm(), false).unwrap();
    let opts = RunOptions {
        seed: 1,
        max_time_s: Some(120.0),
        ..RunOptions::default()
    };
    let mut s = exec::Session::start(&plan, &map, &mut target, &opts).unwrap();
    let mut steps = Vec::new();
    while let Some(o) = s.observe() {
        let a = Action::new(40.0, o.estimate.pose.heading + o.theta_goal, true);
        let Some(info) = s.step(a) else { break };
        steps.push(info);
    }
    let completed = s.completed();
    let mut lines: Vec<LogLine> = steps.iter().map(|i| i.line.clone()).collect();
    let (_, completion) = s.finish("test", None, &mut lines);
    (steps, completed, completion, lines)
}

/// Regression (session 5's known defect): legs done where a run starts were
/// not counted as met, so "start at …" missions never paid the task bonus.
#[test]
fn a_mission_that_starts_on_its_first_goal_pays_the_task_bonus_when_completed() {
    let (steps, completed, _, _) = run_fixing_every_step("start-task-bonus", "Start at (50, 50). Go to (58, 50).");
    assert!(completed, "the run reached (58, 50)");
    let bonuses: usize = steps.iter().map(|i| i.facts.legs_completed).sum();
    let task: usize = steps.iter().map(|i| usize::from(i.facts.task_completed)).sum();
    assert_eq!(bonuses, 1, "one bonus: the goal leg, not the start");
    assert_eq!(task, 1, "the task bonus is paid once");
}

/// The reward's objective term counts what the monitor judges: each
/// objective met once, in the step that met it, and the one met on the
/// last decision (an "end at", judged on the last sample) in that step and
/// not only in the final report.
#[test]
fn objectives_met_are_counted_once_each_in_the_step_that_met_them() {
    let (steps, completed, completion, lines) =
        run_fixing_every_step("objectives-met", "Start at (50, 50). Go to (58, 50). End at (64, 50).");
    assert!(completed, "the run ended at (64, 50)");
    let objectives = completion.verdicts.iter().filter(|v| v.role == "objective");
    assert_eq!(objectives.clone().count(), 3);
    assert!(objectives.clone().all(|v| v.met), "{:?}", completion.verdicts);
    let met: usize = steps.iter().map(|i| i.facts.objectives_met).sum();
    assert_eq!(met, 3, "start, visit and end, once each");
    let last = steps.last().expect("the run took steps");
    assert!(last.facts.objectives_met >= 1, "the end is met on the last decision");
    let ends_reported = |lines: &mut dyn Iterator<Item = &LogLine>| {
        lines
            .flat_map(|l| &l.events)
            .filter(|e| e.kind == EventKind::ObjectiveMet && e.message.contains("End at"))
            .count()
    };
    assert_eq!(ends_reported(&mut steps.iter().map(|i| &i.line)), 1, "in a step");
    assert_eq!(ends_reported(&mut lines.iter()), 1, "and not again in the final report");
}

/// Regression (session 16): the leg tracker's projection could land 20 m
/// ahead on the route, so on a sweep whose lanes lie 5 m apart it jumped to
/// a later lane (here across the dock), the sweep leg ended after 36 s and
/// the area around the dock was 54 % covered, for every policy and in calm
/// water. Now progress follows the lanes in order.
#[test]
fn a_sweep_around_the_dock_covers_its_area_in_calm_water() {
    let dir = tmp("sweep-dock");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("sweep-dock.mission");
    std::fs::write(
        &file,
        "map: lake\nStart at the dock, then explore the area around the dock.\n",
    )
    .unwrap();
    let out = dir.join("out");
    let (code, stdout, stderr) = guidec(&[
        "run",
        file.to_str().unwrap(),
        "--policy",
        "tracker",
        "--calm",
        "--out",
        out.to_str().unwrap(),
    ]);
    let summary = read_summary(&out);
    let explore = summary["criteria"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["kind"] == "explore")
        .expect("an explore criterion");
    assert_eq!(explore["met"], true, "{}\n{stdout}\n{stderr}", explore["detail"]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Regression (session 16): a loop that is the first leg began at its
/// first sample wherever the vehicle started, so on this evaluation
/// episode (seed 0, perimeter trial 40) the tracker, starting north of the
/// central fountain, was routed round to the loop's east point and turned
/// back into the circle there, in the fountain's out-flow, and left the
/// criterion's corridor (84 decisions). The loop now begins at its point
/// nearest the start: the lap is met in 49.
#[test]
fn a_loop_from_a_random_start_begins_at_its_nearest_point() {
    let (plan, map) = plan_of_task("loop-near", "head around big fountain.");
    let start = guidec::world::Pose {
        position: guidec::map::geometry::Vec2::new(57.71168056372393, 81.0191436906266),
        heading: 2.561128080780527,
    };
    let seed = 5_086_745_428_667_836_682;
    let mut target = SimTarget::new(&map, start, seed, WorldConfig::default(), false).unwrap();
    let opts = RunOptions {
        seed,
        start: Some(start),
        ..RunOptions::default()
    };
    let mut policy = guidec::policy::by_name("tracker").unwrap();
    let out = exec::execute(&plan, &map, &mut target, policy.as_mut(), &opts, &mut |_: &LogLine| {
        Ok(())
    })
    .unwrap();
    assert!(out.summary.success, "{:#?}", out.completion.verdicts);
    assert!(out.summary.decisions < 60, "{} decisions", out.summary.decisions);
}

/// 30 decisions toward (90, 50) in calm water with a fix every decision,
/// some of them off by `offsets`: per decision, the estimate's distance
/// from the truth and whether a fix was gated; and the fixes gated in all.
fn glitchy_run(gate: Option<f64>, offsets: Vec<(usize, guidec::map::geometry::Vec2)>) -> (Vec<(f64, bool)>, u64) {
    let (plan, map) = plan_of_task("glitchy-gps", "Start at (40, 50). Go to (90, 50).");
    let inner = SimTarget::new(&map, plan.start_pose(&map), 5, WorldConfig::calm(), false).unwrap();
    // the fixes of some decisions moved by an offset (a receiver's
    // multipath or glitch)
    let mut target = Tampered::new(inner, |decision, s| {
        if let Some(g) = &mut s.gps
            && let Some((_, off)) = offsets.iter().find(|(d, _)| *d == decision)
        {
            g.position = g.position + *off;
        }
    });
    let opts = RunOptions {
        seed: 5,
        max_time_s: Some(30.0),
        fix_gate: gate,
        ..RunOptions::default()
    };
    let mut s = exec::Session::start(&plan, &map, &mut target, &opts).unwrap();
    let mut out = Vec::new();
    while let Some(o) = s.observe() {
        let a = Action::new(30.0, o.estimate.pose.heading + o.theta_goal, true);
        let Some(info) = s.step(a) else { break };
        let t = info.line.truth.unwrap();
        let e = info.line.estimate;
        let gated = info.line.events.iter().any(|e| e.kind == EventKind::FixGated);
        out.push(((e.x - t.x).hypot(e.y - t.y), gated));
    }
    let gated = s.fixes_gated();
    (out, gated)
}

#[test]
fn the_fix_gate_keeps_a_lone_outlier_from_the_estimate_and_resets_it_to_two_that_agree() {
    use guidec::map::geometry::Vec2;
    let gate = Some(exec::FIX_GATE_NIS);
    let east = Vec2::new(40.0, 0.0);
    let north = Vec2::new(0.0, 40.0);
    let worst = |r: &[(f64, bool)]| r.iter().map(|x| x.0).fold(0.0, f64::max);
    let gated_at = |r: &[(f64, bool)]| {
        r.iter()
            .enumerate()
            .filter(|(_, x)| x.1)
            .map(|(i, _)| i)
            .collect::<Vec<_>>()
    };

    // Honest fixes all pass the gate.
    let (r, n) = glitchy_run(gate, Vec::new());
    assert!(r.len() >= 20, "{} decisions", r.len());
    assert_eq!(n, 0);
    assert!(worst(&r) < 2.0, "{r:?}");

    // Without the gate one fix 40 m off drags the estimate over 10 m.
    let (r, n) = glitchy_run(None, vec![(10, east)]);
    assert_eq!(n, 0);
    assert!(r[10].0 > 10.0, "{:?}", r[10]);

    // With it the fix is taken but not applied.
    let (r, n) = glitchy_run(gate, vec![(10, east)]);
    assert_eq!((n, gated_at(&r)), (1, vec![10]));
    assert!(worst(&r) < 2.0, "{r:?}");

    // Two in a row that disagree with each other: neither is applied.
    let (r, n) = glitchy_run(gate, vec![(10, east), (11, north)]);
    assert_eq!((n, gated_at(&r)), (2, vec![10, 11]));
    assert!(worst(&r) < 2.0, "{r:?}");

    // Two in a row that agree: the estimate is what is off, as far as the
    // executor can tell, so the position is reset to the second. Then the
    // honest fix is off from that, and the one after it agrees with it:
    // reset again, to the truth.
    let (r, n) = glitchy_run(gate, vec![(10, east), (11, east)]);
    assert_eq!((n, gated_at(&r)), (2, vec![10, 12]));
    assert!(r[11].0 > 38.0, "{:?}", r[11]);
    assert!(r[13..].iter().all(|x| x.0 < 2.0), "{r:?}");
}
