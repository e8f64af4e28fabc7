//! One-step parity with Gymnasium 1.3.0 for CartPole-v1, MountainCar-v0 and Acrobot-v1.
//!
//! The reference files (`tests/data/gym/*.json`, copies of `reference/*.json`) hold Gymnasium
//! trajectories with the float64 state after every step. Every recorded step is replayed ONE step at
//! a time from the recorded previous state (`reset_state`, then `states[t-1]`), through
//! `grove::env::make(env_id)` (raw reward) and the checked `step`, and compared with the record:
//! - the next state, within 1e-5 (CartPole, MountainCar) or 2e-5 (Acrobot, angles modulo 2 pi:
//!   near +-pi, f32 rounding may wrap to the other side);
//! - the reward, exactly;
//! - the terminated flag, except where the recorded new state lies within 1e-5 of the termination
//!   threshold (there f32 rounding may decide either way);
//! - the observation of the recorded state, within 1e-6 of the recorded (float32) observation.
//!
//! Open-loop replay from the reset state would diverge (chaotic dynamics amplify last-bit
//! differences; see CONSTANTS.md), so it is not tested.
//!
//! When the environment variable `GROVE_GYM_REFERENCE` names a folder, every `*.json` in it is
//! checked too (the environment is chosen by the file's `env_id`). All mismatches are collected;
//! the test fails at the end, listing the first 20.

use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

use grove::env::{BatchEnv, make};
use serde_json::Value;

const MAX_LISTED: usize = 20;
/// A new state this close to a termination threshold may terminate either way in f32.
const THRESHOLD_SLACK: f64 = 1e-5;

/// What one environment's comparison needs to know.
struct Rules {
    state_tol: f64,
    /// Which state components are angles (compared modulo 2 pi).
    angles: &'static [usize],
    /// Whether the recorded new state is within rounding of a termination threshold, where the
    /// flag, and a reward that depends on it, may differ.
    near_threshold: fn(&[f64]) -> bool,
    /// Whether it is within rounding of a discontinuity of the dynamics, where the state may differ.
    near_discontinuity: fn(&[f64]) -> bool,
}

fn rules(env_name: &str) -> Option<Rules> {
    match env_name {
        "cartpole" => Some(Rules {
            state_tol: 1e-5,
            angles: &[],
            near_threshold: |s| {
                ((s[0].abs() - 2.4).abs() < THRESHOLD_SLACK)
                    | ((s[2].abs() - 12.0 * TAU / 360.0).abs() < THRESHOLD_SLACK)
            },
            near_discontinuity: |_| false,
        }),
        "mountaincar" => Some(Rules {
            state_tol: 1e-5,
            angles: &[],
            // The goal: position >= 0.5 with velocity >= 0.
            near_threshold: |s| {
                ((s[0] - 0.5).abs() < THRESHOLD_SLACK)
                    | ((s[0] >= 0.5) & (s[1].abs() < THRESHOLD_SLACK))
            },
            // The left wall: a position within rounding of -1.2 (but not on it) decides whether
            // the velocity is zeroed.
            near_discontinuity: |s| (s[0] != -1.2) & ((s[0] + 1.2).abs() < 1e-6),
        }),
        "acrobot" => Some(Rules {
            state_tol: 2e-5,
            angles: &[0, 1],
            near_threshold: |s| {
                let height = -s[0].cos() - (s[1] + s[0]).cos();
                (height - 1.0).abs() < THRESHOLD_SLACK
            },
            near_discontinuity: |_| false,
        }),
        _ => None,
    }
}

fn diff(a: f64, b: f64, angle: bool) -> f64 {
    if angle {
        let d = (a - b).rem_euclid(TAU);
        d.min(TAU - d)
    } else {
        (a - b).abs()
    }
}

fn floats(v: &Value) -> Option<Vec<f64>> {
    v.as_array()?.iter().map(Value::as_f64).collect()
}

#[derive(Default)]
struct Report {
    failures: Vec<String>,
    steps: usize,
    /// Steps whose flag (or state) was not compared, being within rounding of a threshold.
    excused: usize,
    files: Vec<String>,
    /// Largest state difference per environment.
    max_diff: Vec<(String, f64)>,
}

impl Report {
    fn fail(&mut self, msg: String) {
        self.failures.push(msg);
    }

    fn note_diff(&mut self, env: &str, d: f64) {
        match self.max_diff.iter_mut().find(|(e, _)| e == env) {
            Some((_, m)) => *m = m.max(d),
            None => self.max_diff.push((env.to_string(), d)),
        }
    }
}

fn check_file(path: &Path, report: &mut Report) {
    let name = path.display().to_string();
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) => return report.fail(format!("{name}: cannot read: {e}")),
    };
    let root: Value = match serde_json::from_str(&text) {
        Ok(v) => v,
        Err(e) => return report.fail(format!("{name}: not JSON: {e}")),
    };
    let Some(env_id) = root["env_id"].as_str() else {
        return report.fail(format!("{name}: no `env_id`"));
    };
    let env = match make(env_id) {
        Ok(e) => e,
        Err(e) => return report.fail(format!("{name}: {e}")),
    };
    let Some(rules) = rules(env.name()) else {
        return report.fail(format!("{name}: no parity rules for `{}`", env.name()));
    };
    report.files.push(format!("{name} ({env_id})"));
    let mut any = false;
    for list in ["episodes", "heuristic_episodes"] {
        let Some(episodes) = root[list].as_array() else {
            continue;
        };
        for (index, episode) in episodes.iter().enumerate() {
            any = true;
            let where_ = format!("{name} {list}[{index}] seed {}", episode["seed"]);
            check_episode(env.as_ref(), &rules, episode, &where_, report);
        }
    }
    if !any {
        report.fail(format!("{name}: no `episodes` or `heuristic_episodes`"));
    }
}

fn check_episode(env: &dyn BatchEnv, rules: &Rules, ep: &Value, where_: &str, report: &mut Report) {
    let s_len = env.state_size();
    let (Some(reset), Some(actions), Some(states), Some(rewards), Some(terminated)) = (
        floats(&ep["reset_state"]),
        ep["actions"].as_array(),
        ep["states"].as_array(),
        floats(&ep["rewards"]),
        ep["terminated"].as_array(),
    ) else {
        return report.fail(format!("{where_}: missing or malformed episode fields"));
    };
    let obs = ep["obs"].as_array();
    let steps = states.len();
    if rewards.len() != steps || terminated.len() != steps || actions.len() < steps {
        return report.fail(format!(
            "{where_}: {steps} states but {} rewards, {} terminated flags, {} actions",
            rewards.len(),
            terminated.len(),
            actions.len()
        ));
    }
    let mut prev = reset;
    for t in 0..steps {
        let (Some(want), Some(action), Some(want_done)) = (
            floats(&states[t]),
            actions[t].as_u64(),
            terminated[t].as_bool(),
        ) else {
            return report.fail(format!(
                "{where_} step {t}: malformed state, action or flag"
            ));
        };
        if prev.len() != s_len || want.len() != s_len {
            return report.fail(format!(
                "{where_} step {t}: state of {} values, env has S = {s_len}",
                want.len()
            ));
        }
        report.steps += 1;
        let state: Vec<f32> = prev.iter().map(|&x| x as f32).collect();
        let mut next = vec![0.0f32; s_len];
        let (mut reward, mut done) = ([0.0f32], [false]);
        if let Err(e) = env.step(&state, &[action as u32], &mut next, &mut reward, &mut done) {
            report.fail(format!("{where_} step {t}: step failed: {e}"));
            prev = want;
            continue;
        }
        let d = (0..s_len)
            .map(|k| diff(next[k] as f64, want[k], rules.angles.contains(&k)))
            .fold(0.0, f64::max);
        report.note_diff(env.name(), d);
        let near = (rules.near_threshold)(&want);
        let jump = (rules.near_discontinuity)(&want);
        report.excused += (near | jump) as usize;
        if (d.is_nan() || d > rules.state_tol) && !jump {
            report.fail(format!(
                "{where_} step {t}: action {action} from {prev:?}: next state {next:?}, Gymnasium \
                 {want:?} (max diff {d:e} > {:e})",
                rules.state_tol
            ));
        }
        if done[0] != want_done && !near {
            report.fail(format!(
                "{where_} step {t}: terminated {} but Gymnasium {want_done} (next state {next:?}, \
                 Gymnasium {want:?})",
                done[0]
            ));
        }
        if reward[0] as f64 != rewards[t] && !(near && done[0] != want_done) {
            report.fail(format!(
                "{where_} step {t}: reward {} but Gymnasium {}",
                reward[0], rewards[t]
            ));
        }
        if let Some(want_obs) = obs.and_then(|o| o.get(t)).and_then(floats) {
            let recorded: Vec<f32> = want.iter().map(|&x| x as f32).collect();
            let mut o = vec![0.0f32; env.obs_size()];
            match env.observe(&recorded, &mut o) {
                Ok(()) if o.len() == want_obs.len() => {
                    let od = o
                        .iter()
                        .zip(&want_obs)
                        .map(|(&a, &b)| (a as f64 - b).abs())
                        .fold(0.0, f64::max);
                    if od.is_nan() || od > 1e-6 {
                        report.fail(format!(
                            "{where_} step {t}: observation {o:?}, Gymnasium {want_obs:?}"
                        ));
                    }
                }
                Ok(()) => report.fail(format!(
                    "{where_} step {t}: observation of {} values, Gymnasium {}",
                    o.len(),
                    want_obs.len()
                )),
                Err(e) => report.fail(format!("{where_} step {t}: observe failed: {e}")),
            }
        }
        prev = want;
    }
}

fn json_files(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    Ok(files)
}

fn run(dirs: &[PathBuf]) -> Report {
    let mut report = Report::default();
    for dir in dirs {
        match json_files(dir) {
            Ok(files) if files.is_empty() => {
                report.fail(format!("{}: no *.json reference files", dir.display()))
            }
            Ok(files) => files.iter().for_each(|f| check_file(f, &mut report)),
            Err(e) => report.fail(e),
        }
    }
    report
}

#[test]
fn one_step_parity_with_gymnasium() {
    let mut dirs = vec![Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/gym")];
    if let Some(extra) = std::env::var_os("GROVE_GYM_REFERENCE").filter(|v| !v.is_empty()) {
        dirs.push(PathBuf::from(extra));
    }
    let report = run(&dirs);
    eprintln!(
        "checked {} steps ({} within rounding of a threshold) in:",
        report.steps, report.excused
    );
    for f in &report.files {
        eprintln!("  {f}");
    }
    for (env, d) in &report.max_diff {
        eprintln!("  {env}: largest one-step state difference {d:e}");
    }
    let required = ["CartPole-v1", "MountainCar-v0", "Acrobot-v1"];
    for id in required {
        assert!(
            report.files.iter().any(|f| f.contains(id)),
            "no reference file for {id} was checked"
        );
    }
    if !report.failures.is_empty() {
        let shown: Vec<&str> = report
            .failures
            .iter()
            .take(MAX_LISTED)
            .map(String::as_str)
            .collect();
        panic!(
            "{} mismatches in {} steps; the first {}:\n{}",
            report.failures.len(),
            report.steps,
            shown.len(),
            shown.join("\n")
        );
    }
}
