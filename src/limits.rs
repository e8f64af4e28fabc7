//! The sizes a user may ask for and the memory check: one place for the maxima that the
//! planner, the training config and the bindings enforce, so each refuses the same input with
//! the same words, before anything is allocated or spawned.

use crate::error::{Error, Result};
use std::fmt::Display;

/// Most trees one planner holds (B).
pub const MAX_TREES: usize = 1 << 24;
/// Most actors one training run plays at once.
pub const MAX_ACTORS: usize = 1 << 16;
/// Widest hidden layer of the built-in network (h).
pub const MAX_HIDDEN: usize = 1 << 14;
/// Most simulations one search of one tree runs (n_MCTS, or an adaptive search's largest).
pub const MAX_SIMULATIONS: usize = 1 << 20;
/// Deepest rollout of the rollout evaluator (steps).
pub const MAX_ROLLOUT_DEPTH: usize = 1 << 20;

/// Most CPU threads a planner or a run may start: 64 per core, at most 4096.
pub fn max_threads() -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (64 * cores).min(4096)
}

/// `Err` naming `what` when `value > max`.
pub fn check_max(what: &str, value: usize, max: usize) -> Result<()> {
    if value > max {
        return Err(Error::config(format!(
            "{what} = {value} is above the limit of {max}; lower it"
        )));
    }
    Ok(())
}

/// Memory available to new allocations, bytes (`MemAvailable` of /proc/meminfo; `None` where
/// that cannot be read, and then no memory check is made).
pub fn available_memory() -> Option<usize> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: usize = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib.saturating_mul(1024))
}

/// Refuses `need` bytes when they exceed three quarters of the available memory (the rest left
/// for the system, the allocator and what the estimate leaves out): the error says what needs
/// them (`what`, e.g. its parts) and how to need less (`fix`).
pub fn check_memory(need: usize, what: impl Display, fix: &str) -> Result<()> {
    if let Some(have) = available_memory()
        && need > have / 4 * 3
    {
        return Err(Error::config(format!(
            "{what} needs about {} of memory but {} is available; {fix}",
            human_bytes(need),
            human_bytes(have)
        )));
    }
    Ok(())
}

/// `1.5 GiB`, `12.0 MiB`, `640 B`.
pub fn human_bytes(b: usize) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut x = b as f64;
    let mut u = 0;
    while x >= 1024.0 && u + 1 < units.len() {
        x /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{b} B")
    } else {
        format!("{x:.1} {}", units[u])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_name_the_value_and_memory_the_fix() {
        assert!(check_max("trees", MAX_TREES, MAX_TREES).is_ok());
        let e = check_max("trees", MAX_TREES + 1, MAX_TREES)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("trees = 16777217") && e.contains("limit of 16777216"),
            "{e}"
        );
        if available_memory().is_some() {
            let e = check_memory(usize::MAX / 2, "this forest", "lower trees")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("this forest needs about") && e.contains("lower trees"),
                "{e}"
            );
        }
        assert_eq!(human_bytes(640), "640 B");
        assert_eq!(human_bytes(3 << 29), "1.5 GiB");
    }
}
