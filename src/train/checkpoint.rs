//! The files that hold a run's network and training state: the checkpoint (`checkpoint.safetensors`
//! with the weights, Adam moments and replay; `checkpoint.json` with the counters), both written
//! atomically, the final `weights.safetensors` and the snapshots under `weights/`. Every read of
//! them in `train` goes through [`Checkpoint::read`] and [`load_weights`], whose errors name the file
//! and what to do.

use super::records::TimeSplit;
use super::replay::Replay;
use crate::error::{Error, Result};
use crate::eval::mlp::{Adam, Mlp, PARAM_NAMES};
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
    pub(super) env_steps: u64,
    pub(super) simulations: u64,
    /// Seconds since the run began (all sessions).
    pub(super) elapsed_s: f64,
    pub(super) epochs: u64,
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
    /// The one reader of a run's `checkpoint.json` (resuming and evaluating).
    pub(super) fn read(run_dir: &Path) -> Result<Checkpoint> {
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
        // Serialized in memory, then written atomically: a failed write (a full disk) keeps the
        // previous checkpoint whole.
        let bytes = safetensors::serialize(&map, None)
            .map_err(|e| Error::Network(format!("serializing the checkpoint: {e}")))?;
        report::write_atomic(&run_dir.join(CHECKPOINT_TENSORS), &bytes)?;
        let json = serde_json::to_string(self).map_err(|e| Error::config(e.to_string()))?;
        report::write_atomic(&run_dir.join(CHECKPOINT_JSON), json.as_bytes())
    }

    /// Loads the rest of the checkpoint, `checkpoint.safetensors`, into `net`, `adam` and `replay`
    /// (the replay's ring position from these counters).
    pub(super) fn restore(
        &self,
        run_dir: &Path,
        net: &Mlp,
        adam: &mut Adam,
        replay: &mut Replay,
    ) -> Result<()> {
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
        Ok(())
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
