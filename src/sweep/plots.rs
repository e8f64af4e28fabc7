//! `grove plot DIR`: every figure of a run folder or a sweep folder, into `DIR/figures/`.

use super::Sims;
use super::load::{self, DecisionData};
use crate::error::Result;
use crate::report;
use crate::sweep::figures;
use crate::sweep::figures::{
    MapRow, MapSnapshot, RootQLabel, RootQTrace, RunRecords, StateGrid, Visited, VisitedRow,
};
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
    let mut runs: Vec<Run> = vec![];
    for d in dirs {
        let (cfg, rec) = load::load_run(&d)?;
        runs.push((d, cfg, rec));
    }
    if runs.is_empty() {
        return Ok(vec![]);
    }
    let records: Vec<RunRecords> = runs.iter().map(|r| r.2.clone()).collect();
    let mut files = figures::episode_figures(&records, &out)?;
    let mut decisions = Decisions::default();
    for (env, variants) in representatives(&runs) {
        let actions = action_names(&env, &runs[variants[0].1[0]].1);
        let mut rows = vec![];
        for (_, members) in &variants {
            if let Some(row) = root_q_row(&runs, members, &mut decisions)? {
                rows.push(row);
            }
        }
        if !rows.is_empty() {
            files.extend(figures::root_q_figure(
                &env,
                &rows,
                &actions,
                &out.join(format!("{}-root-q", figures::slug(&env))),
            )?);
        }
        if train::make_env(&runs[variants[0].1[0]].1)?.obs_size() == 2 {
            for (variant, members) in &variants {
                let stem = out.join(format!(
                    "{}-{}",
                    figures::slug(&env),
                    figures::slug(variant)
                ));
                files.extend(state_figures(
                    &runs,
                    members,
                    &mut decisions,
                    &actions,
                    &stem,
                )?);
            }
        }
    }
    Ok(files)
}

/// A loaded run: its folder, config and records.
type Run = (PathBuf, TrainConfig, RunRecords);

/// The decision records read so far, by index into the runs.
#[derive(Default)]
struct Decisions(BTreeMap<usize, DecisionData>);

impl Decisions {
    /// Run `i`'s decisions, read on first use.
    fn get(&mut self, runs: &[Run], i: usize) -> Result<&DecisionData> {
        if let std::collections::btree_map::Entry::Vacant(e) = self.0.entry(i) {
            e.insert(load::read_decisions(&runs[i].0)?);
        }
        Ok(&self.0[&i])
    }
}

/// One representative run per (environment, variant, n_MCTS setting), the lowest seed: per
/// environment, per variant, the indices into `runs` in n_MCTS order (fixed ascending, then
/// adaptive, then adaptive-n).
fn representatives(runs: &[Run]) -> BTreeMap<String, Vec<(String, Vec<usize>)>> {
    let mut reps: BTreeMap<(String, String, Sims), usize> = BTreeMap::new();
    for (i, (_, _, r)) in runs.iter().enumerate() {
        let e = reps
            .entry((r.env.clone(), r.variant.clone(), r.sims))
            .or_insert(i);
        if runs[*e].2.seed > r.seed {
            *e = i;
        }
    }
    let mut out: BTreeMap<String, Vec<(String, Vec<usize>)>> = BTreeMap::new();
    for ((env, variant, _), i) in reps {
        let variants = out.entry(env).or_default();
        match variants.last_mut() {
            Some((v, members)) if *v == variant => members.push(i),
            _ => variants.push((variant, vec![i])),
        }
    }
    out
}

/// Fig. 3-8's row for one variant: the run at the middle fixed n_MCTS (the first setting if none
/// is fixed) among `members` (in n_MCTS order), labelled with how its Q is normalized; `None`
/// without logged decisions.
fn root_q_row(
    runs: &[Run],
    members: &[usize],
    decisions: &mut Decisions,
) -> Result<Option<(RootQLabel, RootQTrace, Option<RootQTrace>)>> {
    let fixed: Vec<usize> = members
        .iter()
        .copied()
        .filter(|&i| runs[i].2.sims.fixed().is_some())
        .collect();
    let pick = if fixed.is_empty() {
        members[0]
    } else {
        fixed[(fixed.len() - 1) / 2]
    };
    let (_, cfg, rec) = &runs[pick];
    let label = RootQLabel {
        name: format!("{}, {}", rec.variant, rec.sims_label()),
        q_norm: cfg.search.q_norm,
        reward_norm: cfg.env.ends_with("-norm"),
    };
    let data = decisions.get(runs, pick)?;
    Ok(data
        .early
        .clone()
        .map(|early| (label, early, data.later.clone())))
}

/// The state-space figures of one variant of a 2-D environment (Figs. 3-6, 4-6 to 4-9, 4-12,
/// 4-13): the maps as `<stem>-map-value`, `-map-entropy`, `-map-argmax` and the visited states as
/// `<stem>-visited`, one row (maps) or panel (visited) per n_MCTS setting of `members`, all on
/// one state grid covering every member's visited states.
fn state_figures(
    runs: &[Run],
    members: &[usize],
    decisions: &mut Decisions,
    actions: &[String],
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let rec0 = &runs[members[0]].2;
    let same_seed = members.iter().all(|&i| runs[i].2.seed == rec0.seed);
    let what = if same_seed {
        format!("{} ({}, seed {})", rec0.env, rec0.variant, rec0.seed)
    } else {
        format!(
            "{} ({}, lowest seed of each n_MCTS)",
            rec0.env, rec0.variant
        )
    };
    let labels: Vec<String> = members
        .iter()
        .map(|&i| {
            let r = &runs[i].2;
            if same_seed {
                r.sims_label()
            } else {
                format!("{} (seed {})", r.sims_label(), r.seed)
            }
        })
        .collect();
    for &i in members {
        decisions.get(runs, i)?;
    }
    let visited: Vec<&Visited> = members.iter().map(|i| &decisions.0[i].visited).collect();
    let grid = state_grid(&rec0.env, &visited);
    let mut snaps = vec![];
    for &i in members {
        snaps.push(map_snapshots(&runs[i].0, &runs[i].1, &grid)?);
    }
    let map_rows: Vec<MapRow> = labels
        .iter()
        .zip(&snaps)
        .filter(|(_, s)| !s.is_empty())
        .map(|(label, snaps)| MapRow { label, snaps })
        .collect();
    let base = stem
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut files = vec![];
    if !map_rows.is_empty() {
        files.extend(figures::map_rows_figures(
            &what,
            &grid,
            &map_rows,
            actions,
            &stem.with_file_name(format!("{base}-map")),
        )?);
    }
    let visited_rows: Vec<VisitedRow> = labels
        .iter()
        .zip(&visited)
        .map(|(label, visited)| VisitedRow { label, visited })
        .collect();
    files.extend(figures::visited_rows_figure(
        &what,
        &grid,
        &visited_rows,
        actions,
        &stem.with_file_name(format!("{base}-visited")),
    )?);
    Ok(files)
}

/// Names of the actions, for legends: the environments' documented action tables (racecar:
/// `action = throttle_index * 3 + steer_index`, throttle (reverse, none, forward), steering
/// (left, straight, right); see `env::racecar`); `action k` for an environment without one.
fn action_names(env: &str, cfg: &TrainConfig) -> Vec<String> {
    let a = train::make_env(cfg).map_or(0, |e| e.num_actions());
    let named: Vec<String> = match env {
        "cartpole" => vec!["push left".into(), "push right".into()],
        "mountaincar" => vec!["push left".into(), "no push".into(), "push right".into()],
        "acrobot" => vec!["torque -1".into(), "torque 0".into(), "torque +1".into()],
        "racecar" => ["reverse", "no throttle", "forward"]
            .iter()
            .flat_map(|t| {
                ["steer left", "straight", "steer right"]
                    .iter()
                    .map(move |s| format!("{t}, {s}"))
            })
            .collect(),
        _ => vec![],
    };
    (0..a)
        .map(|k| named.get(k).cloned().unwrap_or(format!("action {k}")))
        .collect()
}

/// The observation axes of a 2-D environment and the region the maps cover: the environment's
/// state space where known (mountain car), widened to every state in `visited` (the runs the
/// figures compare), so that they share one grid.
fn state_grid(env: &str, visited: &[&Visited]) -> StateGrid {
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
    let obs = || visited.iter().flat_map(|v| &v.obs);
    for p in obs() {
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
        if obs().next().is_none() {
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
        files.extend(snaps.into_iter().map(|(n, p)| (format!("episode {n}"), p)));
    }
    let last = dir.join("weights.safetensors");
    if last.is_file() {
        let episodes = load::read_summary(dir)?.map_or(0, |s| s.episodes);
        files.push((format!("final (episode {episodes})"), last));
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
