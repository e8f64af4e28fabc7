//! Built-in evaluators chosen by name: the one place where a name (`uniform`, `mlp`, `rollout`)
//! and its settings become an [`Evaluator`]. The CLI's `grove bench --net`, Python's
//! `Planner(evaluator=...)`, the benches and the examples all build through [`EvaluatorSpec`].

use super::{Activation, Evaluator, Mlp, MlpShape, RolloutEvaluator, UniformEvaluator};
use crate::env::BatchEnv;
use crate::error::{Error, Result};
use crate::limits::{MAX_HIDDEN, MAX_ROLLOUT_DEPTH};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

/// A built-in evaluator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EvaluatorKind {
    /// Priors 1/A and value 0 ([`UniformEvaluator`]): the search and the environment alone.
    Uniform,
    /// The built-in two-headed network ([`Mlp`]).
    Mlp,
    /// A random rollout to a depth ([`RolloutEvaluator`]).
    Rollout,
}

impl EvaluatorKind {
    /// Every kind, in the order error messages list them.
    pub const ALL: [EvaluatorKind; 3] = [
        EvaluatorKind::Uniform,
        EvaluatorKind::Mlp,
        EvaluatorKind::Rollout,
    ];

    /// The kind's name.
    pub fn name(self) -> &'static str {
        match self {
            EvaluatorKind::Uniform => "uniform",
            EvaluatorKind::Mlp => "mlp",
            EvaluatorKind::Rollout => "rollout",
        }
    }
}

impl FromStr for EvaluatorKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        crate::error::check_name("evaluator", s)?;
        let lower = s.to_ascii_lowercase();
        Self::ALL
            .into_iter()
            .find(|k| k.name() == lower)
            .ok_or_else(|| {
                let valid: Vec<String> =
                    Self::ALL.iter().map(|k| format!("\"{}\"", k.name())).collect();
                Error::config(format!(
                    "evaluator `{s}` is not known; valid: {}, or a callable f(obs [L, O]) -> (priors [L, A], values [L]) from Python",
                    valid.join(", ")
                ))
            })
    }
}

/// A built-in evaluator with its settings. `hidden = None` takes the weights file's h where one
/// is given, else 256 (Table A-1's); `activation = None` the run folder's, else ELU.
#[derive(Clone, Debug, PartialEq)]
pub struct EvaluatorSpec {
    /// Which evaluator.
    pub kind: EvaluatorKind,
    /// h of the MLP (both hidden layers).
    pub hidden: Option<usize>,
    /// The MLP's nonlinearity.
    pub activation: Option<Activation>,
    /// Seed of the MLP's initialization.
    pub net_seed: u64,
    /// Weights to load into the MLP: a safetensors file, or a run folder (its
    /// `weights.safetensors`, with h and the activation from its `config.toml`).
    pub weights: Option<PathBuf>,
    /// Steps of a rollout (the rollout evaluator).
    pub rollout_depth: usize,
}

impl EvaluatorSpec {
    /// `kind` with the defaults: h from the weights or 256, ELU, seed 0, no weights, rollouts of
    /// 50 steps.
    pub fn new(kind: EvaluatorKind) -> Self {
        EvaluatorSpec {
            kind,
            hidden: None,
            activation: None,
            net_seed: 0,
            weights: None,
            rollout_depth: 50,
        }
    }

    /// The built-in network for `env` this spec describes (its kind must be `mlp`): shape and
    /// activation from the weights where given, else from the spec; the weights loaded.
    pub fn mlp(&self, env: &dyn BatchEnv) -> Result<Mlp> {
        self.mlp_for(env.obs_size(), env.num_actions(), env.name())
    }

    /// [`EvaluatorSpec::mlp`] for a problem of `obs` inputs and `actions` actions called `name`
    /// (a simulator that is not a [`BatchEnv`], such as one written in Python).
    pub fn mlp_for(&self, obs: usize, actions: usize, name: &str) -> Result<Mlp> {
        if self.kind != EvaluatorKind::Mlp {
            return Err(Error::config(format!(
                "evaluator `{}` is not the built-in network",
                self.kind.name()
            )));
        }
        let mut act = self.activation.unwrap_or(Activation::Elu);
        let mut h = self.hidden;
        let file = match &self.weights {
            None => None,
            Some(path) => {
                let file = weights_file(path)?;
                if path.is_dir() {
                    let net = run_net(path)?;
                    h = h.or(Some(net.hidden));
                    if self.activation.is_none() {
                        act = net.activation;
                    }
                }
                let file_h = Mlp::hidden_of(&file, obs, name)?;
                match h {
                    Some(h) if h != file_h => {
                        return Err(Error::config(format!(
                            "hidden = {h} but {} holds a network with h = {file_h}: leave hidden out",
                            file.display()
                        )));
                    }
                    _ => h = Some(file_h),
                }
                Some(file)
            }
        };
        let hidden = h.unwrap_or(256);
        if hidden == 0 || hidden > MAX_HIDDEN {
            return Err(Error::config(format!(
                "hidden = {hidden} must be between 1 and {MAX_HIDDEN}"
            )));
        }
        let mlp = Mlp::new(
            MlpShape {
                obs,
                hidden,
                actions,
                activation: act,
            },
            self.net_seed,
        )?;
        if let Some(f) = file {
            mlp.load(&f)?;
        }
        Ok(mlp)
    }

    /// The evaluator for `env` (a rollout discounts by `gamma` and draws from `seed`: the
    /// search's `SearchConfig::gamma` and `seed`). Errors name a setting that does not fit the
    /// kind (weights for a network-free evaluator), a value out of range, or a weights file that
    /// is missing or for another environment.
    pub fn build(
        &self,
        env: &Arc<dyn BatchEnv>,
        gamma: f32,
        seed: u64,
    ) -> Result<Box<dyn Evaluator>> {
        if self.weights.is_some() && self.kind != EvaluatorKind::Mlp {
            return Err(Error::config(format!(
                "weights= loads the built-in network, but evaluator = \"{}\": use evaluator=\"mlp\" (or leave evaluator out)",
                self.kind.name()
            )));
        }
        Ok(match self.kind {
            EvaluatorKind::Uniform => Box::new(UniformEvaluator),
            EvaluatorKind::Mlp => Box::new(self.mlp(env.as_ref())?),
            EvaluatorKind::Rollout => {
                if self.rollout_depth == 0 || self.rollout_depth > MAX_ROLLOUT_DEPTH {
                    return Err(Error::config(format!(
                        "rollout_depth = {} must be between 1 and {MAX_ROLLOUT_DEPTH}",
                        self.rollout_depth
                    )));
                }
                Box::new(RolloutEvaluator::new(
                    env.clone(),
                    self.rollout_depth,
                    gamma,
                    seed,
                ))
            }
        })
    }
}

/// The network settings of a run folder (`[net] hidden` and `activation` of its `config.toml`,
/// as `grove train` writes it; the rest of the file is the trainer's, read by
/// `train::TrainConfig::read_run`).
#[derive(serde::Deserialize)]
struct RunNet {
    hidden: usize,
    activation: Activation,
}

fn run_net(dir: &Path) -> Result<RunNet> {
    #[derive(serde::Deserialize)]
    struct Run {
        net: RunNet,
    }
    let path = dir.join("config.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        Error::io(
            format!("reading {} (is it a run folder?)", path.display()),
            e,
        )
    })?;
    let run: Run = toml::from_str(&text).map_err(|e| {
        Error::config(format!(
            "{}: no network settings ([net] hidden and activation): {e}",
            path.display()
        ))
    })?;
    Ok(run.net)
}

/// An activation by name (`elu`, `relu`, `tanh`).
pub fn parse_activation(s: &str) -> Result<Activation> {
    serde_json::from_value(serde_json::Value::String(s.to_string())).map_err(|_| {
        Error::config(format!(
            "activation `{s}` is not known; valid: elu, relu, tanh"
        ))
    })
}

/// The weights file a `weights` setting names: the file itself, or a run folder's
/// `weights.safetensors`; a not-found error naming the fix if there is none.
pub fn weights_file(path: &Path) -> Result<PathBuf> {
    let file = if path.is_dir() {
        path.join("weights.safetensors")
    } else {
        path.to_path_buf()
    };
    if !file.is_file() {
        let hint = if path.is_dir() {
            "; a run folder holds it once its budget is spent (`grove.train(resume=...)` finishes a run)"
        } else {
            ""
        };
        return Err(Error::io(
            format!("{}: no such weights file{hint}", file.display()),
            std::io::Error::from(std::io::ErrorKind::NotFound),
        ));
    }
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_settings_and_their_errors() {
        assert_eq!("MLP".parse::<EvaluatorKind>().unwrap(), EvaluatorKind::Mlp);
        let e = "mpl".parse::<EvaluatorKind>().unwrap_err().to_string();
        assert!(
            e.contains("evaluator `mpl`") && e.contains("\"rollout\""),
            "{e}"
        );
        let env: Arc<dyn BatchEnv> = Arc::from(crate::env::make("cartpole").unwrap());
        // A rollout's discount and seed (the search's gamma and seed).
        let (gamma, seed) = (1.0, 0);
        for kind in EvaluatorKind::ALL {
            let spec = EvaluatorSpec {
                hidden: Some(8),
                ..EvaluatorSpec::new(kind)
            };
            assert!(!spec.build(&env, gamma, seed).unwrap().name().is_empty());
        }
        let with_weights = EvaluatorSpec {
            weights: Some("x.safetensors".into()),
            ..EvaluatorSpec::new(EvaluatorKind::Uniform)
        };
        let e = with_weights
            .build(&env, gamma, seed)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("weights= loads the built-in network"), "{e}");
        let missing = EvaluatorSpec {
            weights: Some("/nonexistent/w.safetensors".into()),
            ..EvaluatorSpec::new(EvaluatorKind::Mlp)
        };
        let e = missing.mlp(env.as_ref()).unwrap_err();
        assert!(
            matches!(&e, Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound)
        );
        assert!(e.to_string().contains("no such weights file"));
        let deep = EvaluatorSpec {
            rollout_depth: 0,
            ..EvaluatorSpec::new(EvaluatorKind::Rollout)
        };
        assert!(
            deep.build(&env, gamma, seed)
                .err()
                .unwrap()
                .to_string()
                .contains("rollout_depth = 0")
        );
        let wide = EvaluatorSpec {
            hidden: Some(MAX_HIDDEN + 1),
            ..EvaluatorSpec::new(EvaluatorKind::Mlp)
        };
        assert!(
            wide.mlp(env.as_ref())
                .unwrap_err()
                .to_string()
                .contains("hidden =")
        );
        assert!(
            parse_activation("gelu")
                .unwrap_err()
                .to_string()
                .contains("valid: elu, relu, tanh")
        );
    }
}
