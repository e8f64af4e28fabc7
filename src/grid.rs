//! The n_MCTS axis of a grid of training runs ([`Sims`]): what a sweep's cells vary and what
//! their figures are drawn against. Below both `sweep` and `report`, which share it.

use crate::error::{Error, Result};
use std::fmt;
use std::str::FromStr;

/// Simulations per decision of a cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Sims {
    /// A fixed n_MCTS.
    Fixed(u32),
    /// Adaptive n_MCTS (4-1) with the environment's Table A-1 values, and the adaptive
    /// temperature (4-2), as Fig. 4-11 runs them (`adaptive`).
    Adaptive,
    /// Adaptive n_MCTS (4-1) alone, tau = 1: the racecar test of section 4-4-1 (`adaptive-n`).
    AdaptiveN,
}

impl Sims {
    /// The fixed n_MCTS, or `None` for the adaptive settings.
    pub fn fixed(self) -> Option<u32> {
        match self {
            Sims::Fixed(n) => Some(n),
            Sims::Adaptive | Sims::AdaptiveN => None,
        }
    }
}

impl fmt::Display for Sims {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Sims::Fixed(n) => write!(f, "{n}"),
            Sims::Adaptive => f.write_str("adaptive"),
            Sims::AdaptiveN => f.write_str("adaptive-n"),
        }
    }
}

impl FromStr for Sims {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let t = s.trim();
        if t == "adaptive" {
            return Ok(Sims::Adaptive);
        }
        if t == "adaptive-n" {
            return Ok(Sims::AdaptiveN);
        }
        match t.parse::<u32>() {
            Ok(n) if n > 0 => Ok(Sims::Fixed(n)),
            _ => Err(Error::config(format!(
                "n_MCTS `{s}` not understood: write a positive count, `adaptive` (4-1 and 4-2) or `adaptive-n` (4-1 alone)"
            ))),
        }
    }
}
