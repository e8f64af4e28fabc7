//! Overlapped waves (`Model::single_threaded`, docs/design.md "Overlapped waves"): a model whose
//! calls hold one thread is called once per group of trees per wave while the other group backs
//! up and selects. The search must not change: the same results, bit for bit, as the same model
//! searched without the overlap, for every tree policy, with masks, two players and chance nodes;
//! an error in the second group's call names the forest's tree, not the group's slot.

use grove::Planner;
use grove::model::{ChanceModel, Model, RootOut, StepOut, TableChanceModel, TableModel};
use grove::rng;
use grove::search::{Results, SearchConfig, Simulations};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// `inner` with `single_threaded` as asked, counting its recurrent calls; with `poison` (while
/// its flag is set), the value of every leaf whose parent's state is the given one is NaN.
struct Wrapped<M> {
    inner: M,
    one_thread: bool,
    calls: Arc<AtomicUsize>,
    poison: Option<(f32, Arc<AtomicBool>)>,
}

impl<M: Model> Model for Wrapped<M> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn state_size(&self) -> usize {
        self.inner.state_size()
    }
    fn num_actions(&self) -> usize {
        self.inner.num_actions()
    }
    fn masks(&self) -> bool {
        self.inner.masks()
    }
    fn logits(&self) -> bool {
        self.inner.logits()
    }
    fn single_threaded(&self) -> bool {
        self.one_thread
    }
    fn num_outcomes(&self) -> usize {
        self.inner.num_outcomes()
    }
    fn root(&mut self, states: &[f32], keys: &[u64], out: RootOut<'_>) -> grove::Result<()> {
        self.inner.root(states, keys, out)
    }
    fn recurrent(
        &mut self,
        states: &[f32],
        actions: &[u32],
        keys: &[u64],
        out: StepOut<'_>,
    ) -> grove::Result<()> {
        self.calls.fetch_add(1, Ordering::Relaxed);
        let StepOut {
            next,
            rewards,
            discounts,
            priors,
            values,
            legal,
        } = out;
        let step = StepOut {
            next,
            rewards,
            discounts,
            priors,
            values: &mut *values,
            legal,
        };
        self.inner.recurrent(states, actions, keys, step)?;
        if let Some((state, armed)) = &self.poison
            && armed.load(Ordering::Relaxed)
        {
            let state = *state;
            for (i, &s) in states.iter().enumerate() {
                if s == state {
                    values[i] = f32::NAN;
                }
            }
        }
        Ok(())
    }
    fn afterstate(
        &mut self,
        states: &[f32],
        actions: &[u32],
        keys: &[u64],
        out: StepOut<'_>,
    ) -> grove::Result<()> {
        self.inner.afterstate(states, actions, keys, out)
    }
}

/// A hashed MDP of K states and A actions: discounts 0 (terminal) or `d`, some actions illegal
/// where `masked` (never all of a state's).
fn hashed(seed: u64, k: usize, a: usize, d: f32, masked: bool) -> TableModel {
    let u = |part: u64, i: usize| rng::uniform_in(seed, part, i as u64, 0.0, 1.0);
    let n = k * a;
    TableModel {
        actions: a,
        next: (0..n)
            .map(|i| (u(0, i) * k as f32) as u32 % k as u32)
            .collect(),
        reward: (0..n).map(|i| u(1, i) * 2.0 - 1.0).collect(),
        discount: (0..n)
            .map(|i| if u(2, i) < 0.1 { 0.0 } else { d })
            .collect(),
        logits: (0..n).map(|i| u(3, i) * 4.0 - 2.0).collect(),
        value: (0..k).map(|i| u(4, i) * 2.0 - 1.0).collect(),
        legal: if masked {
            (0..n).map(|i| i % a == 0 || u(5, i) > 0.3).collect()
        } else {
            Vec::new()
        },
    }
}

fn config(preset: &str, sims: u32) -> SearchConfig {
    let mut cfg = SearchConfig::preset(preset).unwrap();
    cfg.simulations = Simulations::Fixed { n: sims };
    cfg.tree_reuse = false;
    cfg.max_depth = sims + 1;
    cfg
}

/// The results and the number of recurrent calls of one search of `b` roots.
fn search<M: Model + 'static>(
    model: M,
    cfg: &SearchConfig,
    b: usize,
    one_thread: bool,
    k: usize,
) -> (Results, usize) {
    let calls = Arc::new(AtomicUsize::new(0));
    let wrapped = Wrapped {
        inner: model,
        one_thread,
        calls: calls.clone(),
        poison: None,
    };
    let keys = (0..b as u64).collect();
    let mut p = Planner::for_model(Box::new(wrapped), cfg.clone(), keys, 2).unwrap();
    let roots: Vec<f32> = (0..b).map(|t| (t % k) as f32).collect();
    let r = p.plan(&roots).unwrap().clone();
    (r, calls.load(Ordering::Relaxed))
}

#[test]
fn overlapped_waves_search_exactly_like_plain_ones() {
    let (b, k, sims) = (96, 40, 24);
    for (preset, d, masked) in [
        ("muzero", 1.0, false),
        ("muzero", -1.0, true),
        ("gumbel", 0.9, true),
        ("thesis", 0.97, false),
        ("uct", -1.0, false),
        ("original", 0.95, true),
    ] {
        let model = hashed(7, k, 5, d, masked);
        let cfg = config(preset, sims);
        let (plain, plain_calls) = search(model.clone(), &cfg, b, false, k);
        let (overlapped, calls) = search(model.clone(), &cfg, b, true, k);
        let case = format!("{preset}, discount {d}, masked {masked}");
        assert_eq!(
            format!("{plain:?}"),
            format!("{overlapped:?}"),
            "{case}: the overlap changed the search"
        );
        // Two calls per wave instead of one: the overlap ran.
        assert!(
            calls > plain_calls * 3 / 2,
            "{case}: {calls} calls with the overlap, {plain_calls} without"
        );
    }
}

#[derive(Clone)]
struct Chance(TableChanceModel);

impl Chance {
    fn model(&self) -> ChanceModel {
        ChanceModel::new(Box::new(self.0.clone())).unwrap()
    }
}

#[test]
fn overlapped_waves_keep_chance_nodes() {
    // Two actions, three outcomes of unequal probability, rewards on both halves of a move.
    let (k, a, c) = (12usize, 2usize, 3usize);
    let u = |part: u64, i: usize| rng::uniform_in(11, part, i as u64, 0.0, 1.0);
    let table = TableChanceModel {
        actions: a,
        outcomes: c,
        after: (0..k * a).map(|i| (i % (k * a / 2)) as u32).collect(),
        reward: (0..k * a).map(|i| u(0, i)).collect(),
        chance: (0..k * a / 2).flat_map(|_| [0.5f32, 0.3, 0.2]).collect(),
        chance_logits: false,
        next: (0..k * a / 2 * c)
            .map(|i| (u(1, i) * k as f32) as u32 % k as u32)
            .collect(),
        outcome_reward: (0..k * a / 2 * c).map(|i| u(2, i) - 0.5).collect(),
        discount: vec![1.0; k * a / 2 * c],
        logits: (0..k * a).map(|i| u(3, i)).collect(),
        value: (0..k).map(|i| u(4, i)).collect(),
        after_value: (0..k * a / 2).map(|i| u(5, i)).collect(),
    };
    let chance = Chance(table);
    let cfg = config("muzero", 32);
    let b = 64;
    let (plain, plain_calls) = search(chance.model(), &cfg, b, false, k);
    let (overlapped, calls) = search(chance.model(), &cfg, b, true, k);
    assert_eq!(format!("{plain:?}"), format!("{overlapped:?}"));
    assert!(calls > plain_calls * 3 / 2, "{calls} against {plain_calls}");
}

#[test]
fn an_error_in_the_second_group_names_the_forest_tree() {
    let (b, k) = (64, 64);
    let model = hashed(3, k, 4, 1.0, false);
    // Roots are states 0..64; poison the leaves whose parent is root state 50 (tree 50, in the
    // second group of 32): its first expansion's value is NaN.
    let armed = Arc::new(AtomicBool::new(true));
    let wrapped = Wrapped {
        inner: model,
        one_thread: true,
        calls: Arc::new(AtomicUsize::new(0)),
        poison: Some((50.0, armed.clone())),
    };
    let keys: Vec<u64> = (0..b as u64).collect();
    let cfg = config("muzero", 8);
    let mut p = Planner::for_model(Box::new(wrapped), cfg.clone(), keys.clone(), 2).unwrap();
    let roots: Vec<f32> = (0..b).map(|t| t as f32).collect();
    let err = p.plan(&roots).unwrap_err().to_string();
    assert!(err.contains("tree 50"), "{err}");
    // The failed search leaves nothing behind: the next one, started over, searches as a new
    // planner's does.
    armed.store(false, Ordering::Relaxed);
    p.restart(cfg.seed);
    let after = p.plan(&roots).unwrap().clone();
    let (fresh, _) = search(hashed(3, k, 4, 1.0, false), &cfg, b, true, k);
    assert_eq!(format!("{after:?}"), format!("{fresh:?}"));
}
