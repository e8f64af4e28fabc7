//! What a user sets for one training run, in the order it applies: the environment's preset
//! (Table A-1), a config document over it, then single settings (the CLI's flags, Python's
//! keyword arguments). `grove train` and `grove.train` fill an [`Overrides`] and call
//! [`Overrides::resolve`]; neither decides anything else.

use super::config::{Budget, TrainConfig, TrainerKind};
use crate::error::{Error, Result};
use crate::planner::BackendChoice;
use crate::search::{Baseline, Simulations, Temperature};

/// A config document over the preset: TOML text, or a JSON value (Python's dict), with where it
/// came from for error messages.
#[derive(Clone, Debug, PartialEq)]
pub enum ConfigDoc {
    /// TOML text (a `--config` file).
    Toml {
        /// The document.
        text: String,
        /// Where it came from (a path).
        origin: String,
    },
    /// A JSON object of config keys.
    Json {
        /// The document.
        value: serde_json::Value,
        /// Where it came from (`the config dict`).
        origin: String,
    },
}

impl ConfigDoc {
    /// The TOML file at `path`.
    pub fn read(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
        Ok(ConfigDoc::Toml {
            text,
            origin: path.display().to_string(),
        })
    }

    /// The document as TOML text (a JSON object converted: no nulls, tables of keys).
    pub fn toml_text(&self) -> Result<String> {
        match self {
            ConfigDoc::Toml { text, .. } => Ok(text.clone()),
            ConfigDoc::Json { value, origin } => toml::to_string(value).map_err(|e| {
                Error::config(format!(
                    "{origin} cannot be written as TOML (no None values; tables of keys): {e}"
                ))
            }),
        }
    }

    /// Where the document came from.
    pub fn origin(&self) -> &str {
        match self {
            ConfigDoc::Toml { origin, .. } | ConfigDoc::Json { origin, .. } => origin,
        }
    }
}

/// One training run's settings over its preset; `None` (or `false`) keeps the preset's.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overrides {
    /// A config document applied over the preset, before the settings below.
    pub config: Option<ConfigDoc>,
    /// A fixed n_MCTS.
    pub n_mcts: Option<u32>,
    /// Adaptive n_MCTS (4-1) with the environment's Table A-1 values.
    pub adaptive: bool,
    /// The adaptive policy-target temperature (4-2).
    pub adaptive_tau: bool,
    /// The budget.
    pub budget: Option<Budget>,
    /// The seed.
    pub seed: Option<u64>,
    /// Actors (B).
    pub actors: Option<usize>,
    /// h of the network.
    pub hidden: Option<usize>,
    /// Adam's learning rate.
    pub lr: Option<f64>,
    /// The episode limit.
    pub episode_limit: Option<usize>,
    /// CPU threads.
    pub threads: Option<usize>,
    /// Who runs a training step.
    pub trainer: Option<TrainerKind>,
    /// The search's executor.
    pub backend: Option<BackendChoice>,
    /// The wgpu adapter.
    pub adapter: Option<String>,
}

impl Overrides {
    /// The run's config: `TrainConfig::preset(env, preset)`, the config document over it, then
    /// every setting given; validated.
    pub fn resolve(&self, env: &str, preset: &str) -> Result<TrainConfig> {
        let mut cfg = TrainConfig::preset(env, preset)?;
        if let Some(doc) = &self.config {
            cfg = cfg.with_toml(&doc.toml_text()?, doc.origin())?;
        }
        if let Some(n) = self.n_mcts {
            cfg.search.simulations = Simulations::Fixed { n };
        }
        if self.adaptive {
            cfg.make_adaptive()?;
        }
        if self.adaptive_tau {
            cfg.search.temperature = Temperature::Adaptive {
                baseline: Baseline::AllHistory,
            };
        }
        if let Some(b) = self.budget {
            cfg.budget = b;
        }
        if let Some(s) = self.seed {
            cfg.seed = s;
        }
        if let Some(a) = self.actors {
            cfg.actors = a;
        }
        if let Some(h) = self.hidden {
            cfg.net.hidden = h;
        }
        if let Some(lr) = self.lr {
            cfg.net.lr = lr;
        }
        if self.episode_limit.is_some() {
            cfg.episode_limit = self.episode_limit;
        }
        if let Some(t) = self.threads {
            cfg.threads = t;
        }
        if let Some(t) = self.trainer {
            cfg.net.trainer = t;
        }
        if let Some(b) = self.backend {
            cfg.backend = b;
        }
        if let Some(a) = &self.adapter {
            cfg.adapter = a.clone();
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_apply_over_the_document_over_the_preset() {
        let o = Overrides {
            config: Some(ConfigDoc::Json {
                value: serde_json::json!({"seed": 7, "net": {"lr": 0.5}, "actors": 3}),
                origin: "the config dict".into(),
            }),
            seed: Some(9),
            n_mcts: Some(5),
            trainer: Some("candle".parse().unwrap()),
            ..Overrides::default()
        };
        let cfg = o.resolve("cartpole", "thesis").unwrap();
        assert_eq!(cfg.seed, 9, "the setting wins over the document");
        assert_eq!(cfg.net.lr, 0.5);
        assert_eq!(cfg.actors, 3);
        assert_eq!(cfg.search.simulations, Simulations::Fixed { n: 5 });
        assert_eq!(cfg.net.trainer, TrainerKind::Candle);
        let e = "gpu".parse::<TrainerKind>().unwrap_err().to_string();
        assert!(e.contains("valid: fused, candle"), "{e}");
        let bad = Overrides {
            config: Some(ConfigDoc::Json {
                value: serde_json::json!({"bogus": 1}),
                origin: "the config dict".into(),
            }),
            ..Overrides::default()
        };
        let e = bad.resolve("cartpole", "thesis").unwrap_err().to_string();
        assert!(e.contains("the config dict") && e.contains("bogus"), "{e}");
    }

    /// A game's preset is self-play's, and what makes no sense for a game is refused by name.
    #[test]
    fn a_game_gets_self_play_settings_and_refuses_what_it_has_not() {
        let cfg = Overrides::default().resolve("tictactoe", "grove").unwrap();
        assert_eq!(cfg.value_target, super::super::ValueTarget::EpisodeReturn);
        assert!(cfg.sampled_moves > 0 && cfg.search.root_noise.is_some());
        let limited = Overrides {
            episode_limit: Some(5),
            ..Overrides::default()
        };
        let e = limited
            .resolve("tictactoe", "grove")
            .unwrap_err()
            .to_string();
        assert!(e.contains("leave episode_limit unset"), "{e}");
        let e = Overrides::default()
            .resolve("tictactoe-norm", "grove")
            .unwrap_err()
            .to_string();
        assert!(e.contains("no -norm reward variant"), "{e}");
        let e = Overrides::default()
            .resolve("tictactoe", "reward-norm")
            .unwrap_err()
            .to_string();
        assert!(e.contains("--preset original"), "{e}");
        // A single-player preset is the thesis's: no sampled moves.
        let cartpole = Overrides::default().resolve("cartpole", "thesis").unwrap();
        assert_eq!(cartpole.sampled_moves, 0);
        assert!(!cartpole.to_toml().unwrap().contains("sampled_moves"));
    }
}
