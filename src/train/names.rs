//! The names a run goes by: its folder (environment, preset, n_MCTS, seed and UTC time, made
//! unique) and the words for its n_MCTS in titles.

use super::config::TrainConfig;
use crate::error::Result;
use crate::report;
use std::path::{Path, PathBuf};

/// n_MCTS in words for titles and the CLI: `n_MCTS = 32`, or `adaptive n_base/n_min/n_max`.
pub fn describe_sims(cfg: &TrainConfig) -> String {
    match cfg.search.simulations {
        crate::search::Simulations::Fixed { n } => format!("n_MCTS = {n}"),
        crate::search::Simulations::Adaptive {
            n_base,
            n_min,
            n_max,
            ..
        } => format!("adaptive {n_base}/{n_min}/{n_max}"),
    }
}

/// `env-preset-n16-s3-YYYYmmdd-HHMMSS` (or `...-adaptive-...`): a new run's folder name.
pub(super) fn run_name(cfg: &TrainConfig) -> String {
    let sims = match cfg.search.simulations {
        crate::search::Simulations::Fixed { n } => format!("n{n}"),
        crate::search::Simulations::Adaptive { .. } => "adaptive".into(),
    };
    format!(
        "{}-{}-{}-s{}-{}",
        cfg.env,
        cfg.preset,
        sims,
        cfg.seed,
        timestamp()
    )
}

/// `YYYYmmdd-HHMMSS` in UTC.
fn timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// `out/name`, or `out/name-2`, ... if taken; created.
pub(super) fn unique_dir(out: &Path, name: &str) -> Result<PathBuf> {
    report::create_dir(out)?;
    let mut dir = out.join(name);
    let mut k = 2;
    while dir.exists() {
        dir = out.join(format!("{name}-{k}"));
        k += 1;
    }
    report::create_dir(&dir)?;
    Ok(dir)
}
