//! `grove plot DIR`: every figure of a run folder or a sweep folder, into `DIR/figures/`.

use super::load::{self, DecisionData};
use crate::error::Result;
use crate::report::figures::{MapSnapshot, RunRecords, StateGrid};
use crate::report::{self, figures};
use crate::train::{self, TrainConfig};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Map resolution (cells per axis).
const MAP_CELLS: usize = 60;
/// Weight snapshots shown in the maps (evenly spaced, the final weights last).
const MAP_SNAPSHOTS: usize = 4;

/// Draws every figure for `dir` (a run folder, or a sweep folder whose finished cells are used)
/// into `dir/figures/`; returns the files written (PNG and SVG).
pub fn plot(dir: &Path) -> Result<Vec<PathBuf>> {
    let single = dir.join("config.toml").is_file();
    let dirs: Vec<PathBuf> = load::run_dirs(dir)?
        .into_iter()
        .filter(|d| single || super::is_finished(d))
        .collect();
    let out = dir.join("figures");
    report::create_dir(&out)?;
    let mut runs: Vec<(PathBuf, TrainConfig, RunRecords)> = vec![];
    for d in dirs {
        let (cfg, rec) = load::load_run(&d)?;
        runs.push((d, cfg, rec));
    }
    if runs.is_empty() {
        return Ok(vec![]);
    }
    let records: Vec<RunRecords> = runs.iter().map(|r| r.2.clone()).collect();
    let mut files = figures::episode_figures(&records, &out)?;
    // One representative run per (env, variant, sims): the lowest seed.
    let mut reps: BTreeMap<(String, String, u64), usize> = BTreeMap::new();
    for (i, (_, _, r)) in runs.iter().enumerate() {
        let key = (
            r.env.clone(),
            r.variant.clone(),
            r.sims.map_or(u64::MAX, u64::from),
        );
        let e = reps.entry(key).or_insert(i);
        if runs[*e].2.seed > r.seed {
            *e = i;
        }
    }
    let mut decisions: BTreeMap<usize, DecisionData> = BTreeMap::new();
    let mut envs: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for ((env, _, _), &i) in &reps {
        envs.entry(env.clone()).or_default().push(i);
    }
    for (env, idx) in &envs {
        let actions = action_names(env, &runs[idx[0]].1);
        // Fig. 3-8, per variant: the run at the middle fixed n_MCTS (adaptive if none).
        let mut by_variant: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        for &i in idx {
            by_variant
                .entry(runs[i].2.variant.clone())
                .or_default()
                .push(i);
        }
        let mut rows = vec![];
        for (variant, mut members) in by_variant {
            members.sort_by_key(|&i| runs[i].2.sims.map_or(u64::MAX, u64::from));
            let fixed: Vec<usize> = members
                .iter()
                .copied()
                .filter(|&i| runs[i].2.sims.is_some())
                .collect();
            let pick = if fixed.is_empty() {
                members[0]
            } else {
                fixed[(fixed.len() - 1) / 2]
            };
            let data = load::read_decisions(&runs[pick].0)?;
            if let Some(early) = data.early.clone() {
                rows.push((
                    format!("{variant}, {}", runs[pick].2.sims_label()),
                    early,
                    data.later.clone(),
                ));
            }
            decisions.insert(pick, data);
        }
        if !rows.is_empty() {
            files.extend(figures::root_q_figure(
                env,
                &rows,
                &actions,
                &out.join(format!("{}-root-q", figures::slug(env))),
            )?);
        }
        // Figs. 4-6 to 4-9, 4-13 for 2-D observation spaces.
        for &i in idx {
            let (d, cfg, rec) = &runs[i];
            let envi = train::make_env(cfg)?;
            if envi.obs_size() != 2 {
                continue;
            }
            let data = match decisions.remove(&i) {
                Some(x) => x,
                None => load::read_decisions(d)?,
            };
            let grid = state_grid(env, &data);
            let what = format!(
                "{env} ({}, {}, seed {})",
                rec.variant,
                rec.sims_label(),
                rec.seed
            );
            let stem = out.join(format!(
                "{}-{}-{}-s{}",
                figures::slug(env),
                figures::slug(&rec.variant),
                rec.sims.map_or("adaptive".to_string(), |n| format!("n{n}")),
                rec.seed
            ));
            let snaps = map_snapshots(d, cfg, &grid)?;
            if !snaps.is_empty() {
                files.extend(figures::map_figures(&what, &grid, &snaps, &actions, &stem)?);
            }
            files.extend(figures::visited_figure(
                &what,
                &grid,
                &data.visited,
                &actions,
                &stem.with_file_name(format!(
                    "{}-visited",
                    stem.file_name()
                        .map(|f| f.to_string_lossy().into_owned())
                        .unwrap_or_default()
                )),
            )?);
        }
    }
    Ok(files)
}

/// Names of the actions, for legends.
fn action_names(env: &str, cfg: &TrainConfig) -> Vec<String> {
    let a = train::make_env(cfg).map_or(0, |e| e.num_actions());
    let named: &[&str] = match env {
        "cartpole" => &["push left", "push right"],
        "mountaincar" => &["push left", "no push", "push right"],
        "acrobot" => &["torque -1", "torque 0", "torque +1"],
        _ => &[],
    };
    (0..a)
        .map(|k| {
            named
                .get(k)
                .map_or(format!("action {k}"), |s| s.to_string())
        })
        .collect()
}

/// The observation axes of a 2-D environment and the region the maps cover: the environment's
/// state space where known (mountain car), widened to every visited state.
fn state_grid(env: &str, data: &DecisionData) -> StateGrid {
    let (x_label, y_label, known) = match env {
        "mountaincar" => (
            "car position (m)",
            "car velocity (m per step)",
            Some(((-1.2, 0.6), (-0.07, 0.07))),
        ),
        "racecar" => (
            "goal x in the car's frame (m)",
            "goal y in the car's frame (m)",
            None,
        ),
        _ => ("observation 0", "observation 1", None),
    };
    let mut xr = (f64::INFINITY, f64::NEG_INFINITY);
    let mut yr = xr;
    for p in &data.visited.obs {
        if p[0].is_finite() && p[1].is_finite() {
            xr = (xr.0.min(p[0]), xr.1.max(p[0]));
            yr = (yr.0.min(p[1]), yr.1.max(p[1]));
        }
    }
    let pad = |r: (f64, f64)| {
        let d = ((r.1 - r.0) * 0.05).max(1e-3);
        (r.0 - d, r.1 + d)
    };
    let (mut xr, mut yr) = if xr.0.is_finite() {
        (pad(xr), pad(yr))
    } else {
        ((-1.0, 1.0), (-1.0, 1.0))
    };
    if let Some((kx, ky)) = known {
        if data.visited.obs.is_empty() {
            (xr, yr) = (kx, ky);
        } else {
            xr = (xr.0.min(kx.0), xr.1.max(kx.1));
            yr = (yr.0.min(ky.0), yr.1.max(ky.1));
        }
    }
    StateGrid {
        x_label: x_label.into(),
        y_label: y_label.into(),
        x_range: xr,
        y_range: yr,
        nx: MAP_CELLS,
        ny: MAP_CELLS,
    }
}

/// The network over `grid` at up to [`MAP_SNAPSHOTS`] evenly spaced weight files of a run
/// (`weights/episode-*.safetensors`, then the final `weights.safetensors`).
fn map_snapshots(dir: &Path, cfg: &TrainConfig, grid: &StateGrid) -> Result<Vec<MapSnapshot>> {
    let mut files: Vec<(String, PathBuf)> = vec![];
    if let Ok(entries) = std::fs::read_dir(dir.join("weights")) {
        let mut snaps: Vec<(u64, PathBuf)> = entries
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                let n = name
                    .strip_prefix("episode-")?
                    .strip_suffix(".safetensors")?
                    .parse()
                    .ok()?;
                Some((n, e.path()))
            })
            .collect();
        snaps.sort();
        files.extend(
            snaps
                .into_iter()
                .map(|(n, p)| (format!("after episode {n}"), p)),
        );
    }
    let last = dir.join("weights.safetensors");
    if last.is_file() {
        let episodes = load::read_summary(dir)?.map_or(0, |s| s.episodes);
        files.push((format!("final weights (episode {episodes})"), last));
    }
    if files.is_empty() {
        return Ok(vec![]);
    }
    let k = MAP_SNAPSHOTS.min(files.len());
    let chosen: Vec<&(String, PathBuf)> = (0..k)
        .map(|i| {
            let j = if k == 1 {
                files.len() - 1
            } else {
                (i * (files.len() - 1) + (k - 1) / 2) / (k - 1)
            };
            &files[j]
        })
        .collect();
    let env = train::make_env(cfg)?;
    let net = train::make_net(cfg, env.as_ref())?;
    let a = env.num_actions();
    let pts = grid.points();
    let obs: Vec<f32> = pts.iter().flatten().copied().collect();
    let mut out = vec![];
    for (label, path) in chosen {
        net.load(path)?;
        let mut priors = vec![0.0f32; pts.len() * a];
        let mut values = vec![0.0f32; pts.len()];
        net.predict(&obs, &mut priors, &mut values)?;
        let mut snap = MapSnapshot {
            label: label.clone(),
            value: values.iter().map(|&v| v as f64).collect(),
            ..MapSnapshot::default()
        };
        for row in priors.chunks(a) {
            let h: f64 = row
                .iter()
                .filter(|&&p| p > 0.0)
                .map(|&p| -(p as f64) * (p as f64).ln())
                .sum();
            let best = (0..a).fold(0, |b, i| if row[i] > row[b] { i } else { b });
            snap.entropy.push(h);
            snap.argmax.push(best as f64);
        }
        out.push(snap);
    }
    Ok(out)
}
