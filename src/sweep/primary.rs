//! The primary questions of `grove reproduce` (an experiment's `[[primary]]` tables): does an
//! interior n_MCTS beat both ends of the grid, tested once, on runs that did not choose it.
//!
//! For each question: the interior arm m that the selection arms choose (the best interior mean;
//! the report checks it against the declared one), the intersection-union test on the test arms
//! (`report::stats::interior_iut` over the two ends and m: m against each end by a one-sided
//! Welch test, p the larger p), each difference's 95% Welch interval, the lead's one-sided 95%
//! lower bound, and the power: the lead over both ends the test detects with 80% power, and the
//! power at a lead of one pooled sd, both simulated from the test arms' own spreads and seeds.
//! Writes `primary.csv` and returns the report's section (empty without primary questions).

use super::reproduce::{Experiment, Primary};
use crate::error::Result;
use crate::report::{self, stats};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// Simulated experiments per power evaluation.
const POWER_SIMS: usize = 4000;
/// The simulations' seed (fixed: the report regenerates byte-identical).
const POWER_SEED: u64 = 0x9_0e7e;

/// A p-value for the report: four decimals, or two significant digits below 0.001.
fn fmt_p(p: f64) -> String {
    if p < 1e-3 {
        format!("{p:.1e}")
    } else {
        format!("{p:.4}")
    }
}

/// One question's outcome.
struct Answer<'a> {
    q: &'a Primary,
    /// The interior n the selection arms choose now, with every grid arm's selection mean.
    chosen: Option<u32>,
    select_means: Vec<(u32, f64)>,
    /// The test arms' (n, scores): first end, m, last end.
    arms: [(u32, &'a [f64]); 3],
    /// How many of each test arm's seeds had levelled off (the report's criterion).
    levelled: [usize; 3],
    test: Option<stats::InteriorTest>,
    /// 95% Welch intervals of m - first and m - last.
    ci_first: (f64, f64),
    ci_last: (f64, f64),
    /// The lead detected with 80% power, and the power at a lead of one pooled sd.
    lead80: f64,
    pooled_sd: f64,
    power_at_sd: f64,
    /// Holm over the experiment's primary questions.
    p_holm: f64,
}

/// The scores of arm `name` (empty if it has none).
fn scores_of<'a>(scores: &'a BTreeMap<String, Vec<f64>>, name: &str) -> &'a [f64] {
    scores.get(name).map_or(&[], Vec::as_slice)
}

fn answer<'a>(
    q: &'a Primary,
    scores: &'a BTreeMap<String, Vec<f64>>,
    levelled: &BTreeMap<String, usize>,
) -> Answer<'a> {
    let select_means: Vec<(u32, f64)> = q
        .grid
        .iter()
        .map(|&n| {
            (
                n,
                stats::mean(scores_of(scores, &Primary::arm(&q.select, n))),
            )
        })
        .collect();
    let interior = &select_means[1..select_means.len() - 1];
    let chosen = interior
        .iter()
        .filter(|(_, m)| m.is_finite())
        .fold(None, |best: Option<(u32, f64)>, &(n, m)| match best {
            Some((_, b)) if b >= m => best,
            _ => Some((n, m)),
        })
        .map(|(n, _)| n);
    let (first, last) = (q.grid[0], q.grid[q.grid.len() - 1]);
    let arm = |n: u32| (n, scores_of(scores, &Primary::arm(&q.test, n)));
    let arms = [arm(first), arm(q.interior), arm(last)];
    let levelled = arms.map(|(n, _)| {
        levelled
            .get(&Primary::arm(&q.test, n))
            .copied()
            .unwrap_or(0)
    });
    let lists = arms.map(|(_, x)| x);
    let test = stats::interior_iut(&lists);
    let sds: Vec<f64> = lists.iter().map(|x| stats::sd(x)).collect();
    let ns: Vec<usize> = lists.iter().map(|x| x.len()).collect();
    let pooled_sd = (sds.iter().map(|s| s * s).sum::<f64>() / 3.0).sqrt();
    let (lead80, power_at_sd) = if test.is_some() {
        (
            stats::detectable_lead(&sds, &ns, 1, q.alpha, 0.8, POWER_SIMS, POWER_SEED),
            stats::interior_power(&sds, &ns, 1, pooled_sd, q.alpha, POWER_SIMS, POWER_SEED),
        )
    } else {
        (f64::NAN, f64::NAN)
    };
    Answer {
        q,
        chosen,
        select_means,
        arms,
        levelled,
        test,
        ci_first: stats::welch_ci(lists[1], lists[0], 0.95),
        ci_last: stats::welch_ci(lists[1], lists[2], 0.95),
        lead80,
        pooled_sd,
        power_at_sd,
        p_holm: f64::NAN,
    }
}

/// The verdict of an answer at its level: an interior optimum, or not decided with the lead the
/// data cannot exclude.
fn verdict(a: &Answer) -> String {
    let Some(t) = a.test else {
        return format!(
            "not tested yet (the test arms need at least 2 seeds each; {} {} {} finished)",
            a.arms[0].1.len(),
            a.arms[1].1.len(),
            a.arms[2].1.len()
        );
    };
    let (first, m, last) = (a.arms[0].0, a.arms[1].0, a.arms[2].0);
    if t.p < a.q.alpha {
        format!(
            "**interior optimum**: n = {m} beats n = {first} and n = {last} (reproduced at {})",
            a.q.alpha
        )
    } else if t.lead <= 0.0 {
        format!(
            "not decided: n = {m} does not lead both ends here (lead {:.1}); an interior lead smaller than {:.1} is not excluded (80% power)",
            t.lead, a.lead80
        )
    } else {
        format!(
            "not decided: an interior lead smaller than {:.1} is not excluded (80% power)",
            a.lead80
        )
    }
}

/// Writes `primary.csv` under `out` and returns the report's section for the experiment's
/// primary questions (`scores`: arm key -> scores per seed; `levelled`: arm key -> seeds that
/// had levelled off).
pub fn section(
    e: &Experiment,
    scores: &BTreeMap<String, Vec<f64>>,
    levelled: &BTreeMap<String, usize>,
    out: &Path,
) -> Result<String> {
    if e.primaries.is_empty() {
        return Ok(String::new());
    }
    let mut answers: Vec<Answer> = e
        .primaries
        .iter()
        .map(|q| answer(q, scores, levelled))
        .collect();
    let ps: Vec<f64> = answers
        .iter()
        .map(|a| a.test.map_or(f64::NAN, |t| t.p))
        .collect();
    for (a, p) in answers.iter_mut().zip(stats::holm(&ps)) {
        a.p_holm = p;
    }
    write_csv(&answers, out)?;
    Ok(render(&answers))
}

fn write_csv(answers: &[Answer], out: &Path) -> Result<()> {
    let mut csv = String::from(
        "question,select,test,declared_interior,chosen_interior,n_first,n_m,n_last,seeds_first,seeds_m,seeds_last,levelled_first,levelled_m,levelled_last,mean_first,mean_m,mean_last,lead,lower95,p_first,p_last,p,p_holm,lead80,pooled_sd,power_at_1sd,verdict\n",
    );
    for a in answers {
        let t = a.test;
        let f = |g: fn(&stats::InteriorTest) -> f64| t.as_ref().map_or(f64::NAN, g);
        let _ = writeln!(
            csv,
            "\"{}\",{},{},{},{},{},{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.6},{:.6},{:.6},{:.6},{:.3},{:.4},{:.4},\"{}\"",
            a.q.question.replace('"', "'"),
            a.q.select,
            a.q.test,
            a.q.interior,
            a.chosen.map_or("-".to_string(), |n| n.to_string()),
            a.arms[0].0,
            a.arms[1].0,
            a.arms[2].0,
            a.arms[0].1.len(),
            a.arms[1].1.len(),
            a.arms[2].1.len(),
            a.levelled[0],
            a.levelled[1],
            a.levelled[2],
            stats::mean(a.arms[0].1),
            stats::mean(a.arms[1].1),
            stats::mean(a.arms[2].1),
            f(|t| t.lead),
            f(|t| t.lower95),
            f(|t| t.p_first),
            f(|t| t.p_last),
            f(|t| t.p),
            a.p_holm,
            a.lead80,
            a.pooled_sd,
            a.power_at_sd,
            verdict(a).replace('"', "'").replace("**", ""),
        );
    }
    report::write_atomic(&out.join("primary.csv"), csv.as_bytes())
}

fn render(answers: &[Answer]) -> String {
    let mut md = String::from(
        "\n## Primary questions (confirmatory)\n\n\
         Declared in the experiment file before their cells ran. The interior n_MCTS m is \
         chosen on the selection arms (the best interior mean) and tested on the test arms, \
         fresh seeds of the two ends and m, so the choice costs the test nothing. Test: the \
         intersection-union test, m against each end by a one-sided Welch test, p the larger of \
         the two (`report::stats::interior_iut`); each question at its own level, Holm over the \
         questions beside. Lead: min(mean_m - mean_first, mean_m - mean_last), with its one-sided \
         95% lower bound (the smaller of the two differences' bounds). Power: the lead over both \
         ends the test detects with 80% power, and the power at a lead of one pooled sd, \
         simulated from the test arms' spreads and seeds (4,000 experiments each): the lead is the \
         same over both ends, so the noisier end sets it. \"Levelled off\": as in the arms \
         table (the last 15% of the budget not above the 15% before it by more than 5% of the \
         run's range); an arm whose seeds had not levelled off was still improving when its \
         budget ended.\n\n",
    );
    for a in answers {
        let (first, m, last) = (a.arms[0], a.arms[1], a.arms[2]);
        let sel: Vec<String> = a
            .select_means
            .iter()
            .map(|(n, x)| format!("{n}: {x:.1}"))
            .collect();
        let _ = writeln!(md, "### {}\n", a.q.question);
        let _ = writeln!(md, "- Budget: {}.", a.q.budget);
        let check = match a.chosen {
            Some(n) if n == a.q.interior => "the declared m".to_string(),
            Some(_) => format!(
                "**not the declared m = {}**: the test below stands on the declared one",
                a.q.interior
            ),
            None => "no selection arm has scores".to_string(),
        };
        let _ = writeln!(
            md,
            "- Selection (`{}`), mean by n: {}; it chooses n = {} ({check}).",
            a.q.select,
            sel.join("; "),
            a.chosen.map_or("-".to_string(), |n| n.to_string()),
        );
        let arm_text = |(n, x): (u32, &[f64]), levelled: usize| {
            let (lo, hi) = stats::bootstrap_mean_ci(x, 0.95, 4000, 7);
            format!(
                "n = {n}: {:.1} [{lo:.1}, {hi:.1}], sd {:.1}, {} seeds ({levelled} levelled off)",
                stats::mean(x),
                stats::sd(x),
                x.len()
            )
        };
        let _ = writeln!(
            md,
            "- Test arms (`{}`, mean with 95% bootstrap interval): {}; {}; {}.",
            a.q.test,
            arm_text(first, a.levelled[0]),
            arm_text(m, a.levelled[1]),
            arm_text(last, a.levelled[2])
        );
        if let Some(t) = a.test {
            let _ = writeln!(
                md,
                "- n = {} - n = {}: {:+.1} [{:.1}, {:.1}], one-sided p = {}; n = {} - n = {}: {:+.1} [{:.1}, {:.1}], one-sided p = {}.",
                m.0,
                first.0,
                stats::mean(m.1) - stats::mean(first.1),
                a.ci_first.0,
                a.ci_first.1,
                fmt_p(t.p_first),
                m.0,
                last.0,
                stats::mean(m.1) - stats::mean(last.1),
                a.ci_last.0,
                a.ci_last.1,
                fmt_p(t.p_last)
            );
            let _ = writeln!(
                md,
                "- Lead over both ends {:+.1} (one-sided 95% lower bound {:.1}); IUT p = {} (Holm over the questions {}).",
                t.lead,
                t.lower95,
                fmt_p(t.p),
                fmt_p(a.p_holm)
            );
            let _ = writeln!(
                md,
                "- Power: a lead of {:.1} is detected with 80% power; at a lead of one pooled sd ({:.1}) the power is {:.2}.",
                a.lead80, a.pooled_sd, a.power_at_sd
            );
        }
        let _ = writeln!(md, "- Verdict: {}.\n", verdict(a));
    }
    md.push_str("Table: `primary.csv`.\n");
    md
}
