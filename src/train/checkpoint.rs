//! The files that hold a run's network and training state: the checkpoint (`checkpoint.safetensors`
//! with the weights, Adam moments and replay; `checkpoint.json` with the counters), both written
//! atomically, the final `weights.safetensors` and the snapshots under `weights/`. Every read of
//! them in `train` goes through [`Checkpoint::read`] and [`load_weights`], whose errors name the file
//! and what to do.

use super::actor::{Actor, ActorTotals};
use super::records::TimeSplit;
use super::replay::Replay;
use crate::error::{Error, Result};
use crate::eval::mlp::{Adam, Mlp, PARAM_NAMES};
use crate::forest::{Forest, Shape};
use crate::report;
use crate::search::TreeStat;
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// The file names in a run folder.
pub(super) const CHECKPOINT_JSON: &str = "checkpoint.json";
pub(super) const CHECKPOINT_TENSORS: &str = "checkpoint.safetensors";
pub(super) const WEIGHTS: &str = "weights.safetensors";

/// The tensors of the replay memory in `checkpoint.safetensors`, flat: `[M, O]`, `[M, A]`, `[M]`
/// (absent while the replay is empty).
const REPLAY_OBS: &str = "replay.obs";
const REPLAY_POLICY: &str = "replay.policy";
const REPLAY_VALUE: &str = "replay.value";
/// The actors' episodes in progress, concatenated over actors (`[sum T, O]`, `[sum T, A]`,
/// `[sum T]`, `[sum T]`), their current states `[B, S]`, and the forest's arrays as raw bytes
/// (`forest.<array>`, little-endian, the layout of `grove::forest`).
const ACTOR_ARRAYS: [&str; 4] = [
    "actors.obs",
    "actors.policy",
    "actors.root_value",
    "actors.rewards",
];
const ACTOR_ROOTS: &str = "actors.roots";
/// The key of the counters (`checkpoint.json`'s text) in the tensor file's header metadata.
const COUNTERS_KEY: &str = "grove.checkpoint";

/// The counters in the header of the safetensors file `path` (`None` when the file is missing,
/// unreadable or holds none: the caller falls back to `checkpoint.json`, whose errors say why).
/// Reads only the header: 8 bytes of little-endian length, then that much JSON.
fn header_counters(path: &Path) -> Option<String> {
    use std::io::Read;
    let mut file = std::fs::File::open(path).ok()?;
    let mut len = [0u8; 8];
    file.read_exact(&mut len).ok()?;
    let n = u64::from_le_bytes(len);
    if n > 100 << 20 {
        return None;
    }
    let mut header = vec![0u8; n as usize];
    file.read_exact(&mut header).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&header).ok()?;
    v.get("__metadata__")?
        .get(COUNTERS_KEY)?
        .as_str()
        .map(str::to_string)
}
const FOREST_PREFIX: &str = "forest.";

/// What the actors had in progress at a checkpoint: their episodes so far, their states `[B, S]`
/// and their search trees, so a resumed run continues every episode as an uninterrupted run would.
pub(super) struct InProgress {
    pub(super) actors: Vec<Actor>,
    pub(super) roots: Vec<f32>,
    pub(super) forest: Forest,
}

/// [`InProgress`] borrowed from a running trainer, for [`Checkpoint::write`].
pub(super) struct InProgressRef<'a> {
    pub(super) actors: &'a [Actor],
    pub(super) roots: &'a [f32],
    pub(super) forest: &'a Forest,
}

/// What to do about a checkpoint that cannot be read back.
const DAMAGED: &str = "the checkpoint is damaged or does not fit the run's config.toml: restore \
                       checkpoint.safetensors, checkpoint.json and config.toml from a copy, or \
                       start a new run";

/// The counters a checkpoint keeps (with the weights, optimizer and replay in safetensors).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(super) struct Checkpoint {
    pub(super) episodes: u64,
    pub(super) next_episode_id: u64,
    /// `[B]` the episode each actor had started when the checkpoint was written; a resumed run
    /// starts them again, with the same ids and start states (absent in older checkpoints).
    #[serde(default)]
    pub(super) actor_episodes: Vec<u64>,
    /// `[B]` the actors' episodes in progress (their arrays, states and trees are in the
    /// safetensors file); empty before the actors started and in older checkpoints, whose
    /// episodes in progress start again instead.
    #[serde(default)]
    pub(super) actors: Vec<ActorTotals>,
    pub(super) env_steps: u64,
    pub(super) simulations: u64,
    /// Seconds since the run began (all sessions).
    pub(super) elapsed_s: f64,
    pub(super) epochs: u64,
    /// Training steps (minibatches) so far (absent in checkpoints written before cost budgets).
    #[serde(default)]
    pub(super) train_steps: u64,
    pub(super) decision_lines: u64,
    pub(super) replay_head: usize,
    pub(super) replay_pushed: u64,
    /// `[B]` each tree's statistics (the Q normalizer among them).
    pub(super) stats: Vec<TreeStat>,
    /// `[B, K]` the window baseline's rings of past variances (empty without one; absent in
    /// checkpoints written before it was saved).
    #[serde(default)]
    pub(super) window: Vec<f32>,
    pub(super) returns: Vec<f64>,
    /// Search and training seconds so far, and the split at the last recorded row.
    #[serde(default)]
    pub(super) search_s: f64,
    #[serde(default)]
    pub(super) train_s: f64,
    #[serde(default)]
    pub(super) recorded: TimeSplit,
}

impl Checkpoint {
    /// The one reader of a run's checkpoint counters (resuming and evaluating): the copy inside
    /// `checkpoint.safetensors`'s header, which always matches its tensors (the two files are
    /// renamed one after the other, so a kill between the renames leaves a new tensor file beside
    /// the old `checkpoint.json`); `checkpoint.json` where the tensors hold none (older runs).
    pub(super) fn read(run_dir: &Path) -> Result<Checkpoint> {
        if let Some(text) = header_counters(&run_dir.join(CHECKPOINT_TENSORS)) {
            return serde_json::from_str(&text).map_err(|e| {
                Error::config(format!(
                    "{}: its counters: {e}; {DAMAGED}",
                    run_dir.join(CHECKPOINT_TENSORS).display()
                ))
            });
        }
        let path = run_dir.join(CHECKPOINT_JSON);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            Error::io(
                format!(
                    "reading {}: the run has no checkpoint (one is written every checkpoint_every \
                     episodes and when the budget is spent); train the run first or give another \
                     run folder",
                    path.display()
                ),
                e,
            )
        })?;
        serde_json::from_str(&text)
            .map_err(|e| Error::config(format!("{}: {e}; {DAMAGED}", path.display())))
    }

    /// Writes `checkpoint.safetensors` (the weights of `net`, the moments of `adam`, the samples of
    /// `replay`) and then these counters as `checkpoint.json`, each atomically, so the pair on disk
    /// is always a whole checkpoint.
    pub(super) fn write(
        &self,
        run_dir: &Path,
        net: &Mlp,
        adam: &Adam,
        replay: &Replay,
        progress: Option<InProgressRef>,
    ) -> Result<()> {
        let mut map: HashMap<String, Tensor> = adam.state()?;
        for (name, var) in PARAM_NAMES.iter().zip(net.vars()) {
            map.insert(name.to_string(), var.as_tensor().clone());
        }
        let (obs, pol, val, _, _) = replay.parts();
        let dev = Device::Cpu;
        if !val.is_empty() {
            map.insert(REPLAY_OBS.into(), Tensor::from_slice(obs, obs.len(), &dev)?);
            map.insert(
                REPLAY_POLICY.into(),
                Tensor::from_slice(pol, pol.len(), &dev)?,
            );
            map.insert(
                REPLAY_VALUE.into(),
                Tensor::from_slice(val, val.len(), &dev)?,
            );
        }
        if let Some(p) = progress {
            for (k, name) in ACTOR_ARRAYS.iter().enumerate() {
                let flat: Vec<f32> = p
                    .actors
                    .iter()
                    .flat_map(|a| a.arrays()[k])
                    .copied()
                    .collect();
                if !flat.is_empty() {
                    map.insert(
                        name.to_string(),
                        Tensor::from_slice(&flat, flat.len(), &dev)?,
                    );
                }
            }
            map.insert(
                ACTOR_ROOTS.into(),
                Tensor::from_slice(p.roots, p.roots.len(), &dev)?,
            );
            for name in Forest::ARRAYS {
                let bytes = p.forest.array_bytes(name).expect("a forest array");
                map.insert(
                    format!("{FOREST_PREFIX}{name}"),
                    Tensor::from_slice(bytes, bytes.len(), &dev)?,
                );
            }
        }
        // Serialized in memory, then written atomically: a failed write (a full disk) keeps the
        // previous checkpoint whole. The counters go into the tensor file's header too, so the
        // one file a resume reads is always a whole checkpoint.
        let json = serde_json::to_string(self).map_err(|e| Error::config(e.to_string()))?;
        let meta = HashMap::from([(COUNTERS_KEY.to_string(), json.clone())]);
        let bytes = safetensors::serialize(&map, Some(meta))
            .map_err(|e| Error::Network(format!("serializing the checkpoint: {e}")))?;
        report::write_atomic(&run_dir.join(CHECKPOINT_TENSORS), &bytes)?;
        report::write_atomic(&run_dir.join(CHECKPOINT_JSON), json.as_bytes())
    }

    /// Loads the rest of the checkpoint, `checkpoint.safetensors`, into `net`, `adam` and `replay`
    /// (the replay's ring position from these counters); returns the actors' episodes in progress
    /// with their states and trees (a forest of shape `fs`), when the checkpoint has them.
    pub(super) fn restore(
        &self,
        run_dir: &Path,
        net: &Mlp,
        adam: &mut Adam,
        replay: &mut Replay,
        fs: Shape,
    ) -> Result<Option<InProgress>> {
        let path = run_dir.join(CHECKPOINT_TENSORS);
        let damaged =
            |what: String| Error::Network(format!("{}: {what}; {DAMAGED}", path.display()));
        let st = candle_core::safetensors::load(&path, &Device::Cpu)
            .map_err(|e| damaged(format!("cannot be read ({e})")))?;
        load_weights(net, &path, DAMAGED)?;
        adam.load_state(&st).map_err(|e| match e {
            Error::Network(m) => damaged(m),
            other => other,
        })?;
        let get = |k: &str| -> Result<Vec<f32>> {
            match st.get(k) {
                Some(x) => Ok(x.flatten_all()?.to_vec1::<f32>()?),
                // Written only while the replay holds samples.
                None => Ok(vec![]),
            }
        };
        let (obs, policy, value) = (get(REPLAY_OBS)?, get(REPLAY_POLICY)?, get(REPLAY_VALUE)?);
        let shape = net.shape();
        let m = value.len();
        if obs.len() != m * shape.obs || policy.len() != m * shape.actions {
            return Err(damaged(format!(
                "the replay holds {m} values but {} observation and {} policy numbers (O = {}, A = {})",
                obs.len(),
                policy.len(),
                shape.obs,
                shape.actions
            )));
        }
        if (m == 0) != (self.replay_pushed == 0) {
            return Err(damaged(format!(
                "the replay holds {m} samples, {CHECKPOINT_JSON} counts {} pushed",
                self.replay_pushed
            )));
        }
        replay.restore(obs, policy, value, self.replay_head, self.replay_pushed);
        if self.actors.is_empty() {
            return Ok(None);
        }
        // The actors' arrays, cut into episodes by their step counts.
        if self.actors.len() != fs.trees {
            return Err(damaged(format!(
                "{} actors in progress where the run has {}",
                self.actors.len(),
                fs.trees
            )));
        }
        let widths = [net.shape().obs, fs.actions, 1, 1];
        let mut flat: Vec<Vec<f32>> = Vec::new();
        for name in ACTOR_ARRAYS {
            flat.push(get(name)?);
        }
        let steps: usize = self.actors.iter().map(|a| a.steps).sum();
        for (k, name) in ACTOR_ARRAYS.iter().enumerate() {
            if flat[k].len() != steps * widths[k] {
                return Err(damaged(format!(
                    "`{name}` holds {} numbers, the actors' {steps} steps need {}",
                    flat[k].len(),
                    steps * widths[k]
                )));
            }
        }
        let mut at = [0usize; 4];
        let actors = self
            .actors
            .iter()
            .map(|totals| {
                let arrays: [Vec<f32>; 4] = std::array::from_fn(|k| {
                    let len = totals.steps * widths[k];
                    let part = flat[k][at[k]..at[k] + len].to_vec();
                    at[k] += len;
                    part
                });
                Actor::from_parts(totals, arrays)
            })
            .collect();
        let roots = get(ACTOR_ROOTS)?;
        if roots.len() != fs.trees * fs.state_size {
            return Err(damaged(format!(
                "`{ACTOR_ROOTS}` holds {} numbers, [B, S] = [{}, {}] needs {}",
                roots.len(),
                fs.trees,
                fs.state_size,
                fs.trees * fs.state_size
            )));
        }
        let mut arrays = Vec::with_capacity(Forest::ARRAYS.len());
        for name in Forest::ARRAYS {
            let key = format!("{FOREST_PREFIX}{name}");
            match st.get(&key) {
                Some(x) => arrays.push((key, x.flatten_all()?.to_vec1::<u8>()?)),
                // Checkpoints from before per-transition discounts: their runs had d = gamma on
                // every kept edge (and 0-valued terminals), which d = 1 reproduces exactly at the
                // gamma = 1 of every thesis preset; an empty entry keeps the forest's default.
                None if *name == "discount" => arrays.push((key, Vec::new())),
                None => return Err(damaged(format!("no `{key}`"))),
            }
        }
        // A growing forest (capacity = 0) may have grown past the config's first capacity: N is
        // what `parent` ([B, N] i32) holds; every array is checked against it below.
        let parent = Forest::ARRAYS.iter().position(|&n| n == "parent");
        let parent_bytes = parent.map_or(0, |k| arrays[k].1.len());
        let fs = Shape {
            capacity: (parent_bytes / (4 * fs.trees.max(1))).max(1),
            ..fs
        };
        let mut forest = Forest::new(fs);
        for (name, (key, bytes)) in Forest::ARRAYS.iter().zip(arrays) {
            let dst = forest.array_bytes_mut(name).expect("a forest array");
            if bytes.is_empty() && *name == "discount" {
                continue;
            }
            if bytes.len() != dst.len() {
                return Err(damaged(format!(
                    "`{key}` holds {} bytes, a forest of {fs:?} needs {} (resume with the run's own config.toml)",
                    bytes.len(),
                    dst.len()
                )));
            }
            dst.copy_from_slice(&bytes);
        }
        Ok(Some(InProgress {
            actors,
            roots,
            forest,
        }))
    }

    /// The first tree's statistics (the trained normalizer of Q), which evaluation carries over.
    pub(super) fn normalizer(&self, run_dir: &Path) -> Result<TreeStat> {
        self.stats.first().copied().ok_or_else(|| {
            Error::config(format!(
                "{} holds no tree statistics; {DAMAGED}",
                run_dir.join(CHECKPOINT_JSON).display()
            ))
        })
    }
}

/// Loads the weights file `path` (a checkpoint's or `weights.safetensors`) into `net`; an error
/// names the file and ends with `fix`, what to do about it.
pub(super) fn load_weights(net: &Mlp, path: &Path, fix: &str) -> Result<()> {
    if let Err(e) = std::fs::metadata(path) {
        return Err(Error::io(format!("reading {}: {fix}", path.display()), e));
    }
    net.load(path).map_err(|e| match e {
        Error::Network(m) => Error::Network(format!("{m}; {fix}")),
        other => other,
    })
}

/// Writes the final weights, `weights.safetensors`.
pub(super) fn save_weights(run_dir: &Path, net: &Mlp) -> Result<()> {
    net.save(&run_dir.join(WEIGHTS))
}

/// Writes a copy of the weights under `weights/` named by the episodes so far (for the value
/// maps): `weights/episode-000123.safetensors`.
pub(super) fn save_snapshot(run_dir: &Path, net: &Mlp, episodes: u64) -> Result<()> {
    let dir = run_dir.join("weights");
    report::create_dir(&dir)?;
    net.save(&dir.join(format!("episode-{episodes:06}.safetensors")))
}
