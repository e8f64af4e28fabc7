//! The batched environments behind `grove.make_vec` (`grove/vector.py` adds the Gymnasium vector
//! API around this core): N environments stepped in one call with the GIL released, autoreset as
//! Gymnasium 1.x does by default (next-step), and the full state arrays in and out.

use crate::IntoPy;
use crate::arrays::{self, vec1, vec2};
use grove::{BatchEnv, rng};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::sync::{Arc, Mutex};

/// The most environments one `make_vec` may hold.
const MAX_ENVS: usize = 1 << 24;

/// What `step` returns: observations, rewards, terminations, truncations.
type StepArrays<'py> = (
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
);

/// What changes from step to step.
struct State {
    /// `[N, S]` the current states.
    states: Vec<f32>,
    /// `[N]` steps since each environment's last reset.
    elapsed: Vec<u32>,
    /// `[N]` the last step ended the episode: the next step resets instead (next-step autoreset).
    autoreset: Vec<bool>,
    /// `[N]` each environment's seed, from which its later episodes' start states are drawn.
    seeds: Vec<u64>,
    /// `[N]` episodes each environment has started since its seed was set.
    episodes: Vec<u64>,
    /// Resets without a seed so far (each draws new seeds from the last).
    unseeded_resets: u64,
    /// The seed of the last `reset`, `None` before the first.
    last_seed: Option<u64>,
    /// `reset` has been called.
    ready: bool,
}

/// The core of ``grove.VectorEnv`` (use ``grove.make_vec``).
#[pyclass(frozen, module = "grove._grove", name = "VecEnvCore")]
pub struct VecEnvCore {
    env: Arc<dyn BatchEnv>,
    n: usize,
    limit: usize,
    state: Mutex<State>,
}

impl VecEnvCore {
    pub fn env_name(&self) -> &str {
        self.env.name()
    }

    pub fn limit(&self) -> usize {
        self.limit
    }

    /// Runs `f` on the state with the GIL released: the lock is taken and let go without the
    /// GIL, so a thread that holds it never waits for the GIL (no deadlock with a thread that
    /// holds the GIL and waits for the lock).
    fn with_state<R: Send>(&self, py: Python<'_>, f: impl FnOnce(&mut State) -> R + Send) -> R {
        py.detach(|| {
            let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
            f(&mut st)
        })
    }

    /// Environment `i`'s start state of episode `k` after its seed was set (`k >= 1`; episode 0
    /// comes from the batch reset).
    fn start_state(&self, seed: u64, i: usize, k: u64, out: &mut [f32]) {
        let s = rng::mix64(seed ^ rng::mix64(((i as u64) << 32) ^ k));
        self.env.reset_unchecked(s, out);
    }
}

#[pymethods]
impl VecEnvCore {
    #[new]
    #[pyo3(signature = (env, num_envs, max_episode_steps=None))]
    fn new(env: &str, num_envs: usize, max_episode_steps: Option<usize>) -> PyResult<Self> {
        if num_envs == 0 || num_envs > MAX_ENVS {
            return Err(PyValueError::new_err(format!(
                "num_envs = {num_envs} must be between 1 and {MAX_ENVS}"
            )));
        }
        let e = grove::env::make_with(
            env,
            grove::EnvOptions {
                episode_limit: max_episode_steps,
            },
        )
        .py_err()?;
        let e: Arc<dyn BatchEnv> = Arc::from(e);
        let (s, n) = (e.state_size(), num_envs);
        Ok(VecEnvCore {
            limit: e.episode_limit(),
            state: Mutex::new(State {
                states: vec![0.0; n * s],
                elapsed: vec![0; n],
                autoreset: vec![false; n],
                seeds: vec![0; n],
                episodes: vec![0; n],
                unseeded_resets: 0,
                last_seed: None,
                ready: false,
            }),
            env: e,
            n,
        })
    }

    /// reset(seed=None) -> obs float32 [N, O]
    ///
    /// ``seed`` an int: the batch's start states from it (environment ``i`` from stream ``i``, as
    /// ``BatchEnv::reset`` draws them); a list of N ints: environment ``i`` from ``seed[i]``;
    /// ``None``: new start states drawn from the last seed (from the OS's entropy before any).
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (n, s) = (self.n, self.env.state_size());
        let bad = || {
            PyValueError::new_err(format!(
                "seed must be an int >= 0, a list of {n} ints >= 0 (one per environment), or None"
            ))
        };
        let arg = match seed.filter(|x| !x.is_none()) {
            None => None,
            Some(x) => match x.extract::<u64>() {
                Ok(one) => Some(Ok(one)),
                Err(_) => {
                    let v: Vec<u64> = x.extract().map_err(|_| bad())?;
                    if v.len() != n {
                        return Err(PyValueError::new_err(format!(
                            "seed has {} entries; give one per environment ({n}) or a single int",
                            v.len()
                        )));
                    }
                    Some(Err(v))
                }
            },
        };
        let (env, o) = (&self.env, self.env.obs_size());
        let obs = self.with_state(py, |st| {
            let seeds: Vec<u64> = match arg {
                Some(Ok(one)) => {
                    st.last_seed = Some(one);
                    st.unseeded_resets = 0;
                    env.reset_unchecked(one, &mut st.states);
                    vec![one; n]
                }
                Some(Err(per_env)) => {
                    for (i, &sd) in per_env.iter().enumerate() {
                        env.reset_unchecked(sd, &mut st.states[i * s..(i + 1) * s]);
                    }
                    st.last_seed = Some(rng::mix64(
                        per_env.iter().fold(0, |h, &x| rng::mix64(h ^ x)),
                    ));
                    st.unseeded_resets = 0;
                    per_env
                }
                None => {
                    let base = *st.last_seed.get_or_insert_with(|| {
                        // Entropy: the standard library's per-process random hasher keys.
                        use std::hash::{BuildHasher, RandomState};
                        RandomState::new().hash_one(std::time::SystemTime::now())
                    });
                    st.unseeded_resets += 1;
                    let one = rng::mix64(base ^ rng::mix64(st.unseeded_resets));
                    env.reset_unchecked(one, &mut st.states);
                    vec![one; n]
                }
            };
            st.seeds = seeds;
            st.episodes.fill(0);
            st.elapsed.fill(0);
            st.autoreset.fill(false);
            st.ready = true;
            let mut obs = vec![0.0f32; n * o];
            env.observe(&st.states, &mut obs).map(|()| obs)
        });
        vec2(py, obs.py_err()?, n, o)
    }

    /// reset_masked(mask) -> obs float32 [N, O]
    ///
    /// A new episode for every environment where ``mask`` (bool [N]) is true (its next start
    /// state from its seed); the others are left as they are.
    fn reset_masked<'py>(
        &self,
        py: Python<'py>,
        mask: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (n, s, o) = (self.n, self.env.state_size(), self.env.obs_size());
        let mask = arrays::bool_vector(mask, "reset_mask", n)?;
        let obs = self.with_state(py, |st| {
            if !st.ready {
                return Err(PyValueError::new_err(
                    "call reset() (with a seed or none) before a masked reset",
                ));
            }
            for i in (0..n).filter(|&i| mask[i]) {
                st.episodes[i] += 1;
                self.start_state(
                    st.seeds[i],
                    i,
                    st.episodes[i],
                    &mut st.states[i * s..(i + 1) * s],
                );
                st.elapsed[i] = 0;
                st.autoreset[i] = false;
            }
            let mut obs = vec![0.0f32; n * o];
            self.env
                .observe(&st.states, &mut obs)
                .py_err()
                .map(|()| obs)
        });
        vec2(py, obs?, n, o)
    }

    /// step(actions) -> (obs float32 [N, O], rewards float64 [N], terminations bool [N],
    /// truncations bool [N])
    ///
    /// Environments whose previous step ended their episode (terminated or truncated) start a
    /// new one instead (reward 0, both flags false), as Gymnasium's next-step autoreset; the
    /// others take their action. Truncation: ``max_episode_steps`` steps since the reset.
    fn step<'py>(&self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<StepArrays<'py>> {
        let (n, s, o) = (self.n, self.env.state_size(), self.env.obs_size());
        let acts = arrays::index_vector(actions, "actions", n, self.env.num_actions(), "env")?;
        let limit = self.limit as u32;
        let out = self.with_state(py, |st| -> PyResult<_> {
            if !st.ready {
                return Err(PyValueError::new_err(
                    "call reset() before step(): the environments have no states yet",
                ));
            }
            let mut next = vec![0.0f32; n * s];
            let mut rewards = vec![0.0f32; n];
            let mut terminated = vec![false; n];
            let mut truncated = vec![false; n];
            self.env
                .step(&st.states, &acts, &mut next, &mut rewards, &mut terminated)
                .py_err()?;
            for i in 0..n {
                if st.autoreset[i] {
                    st.episodes[i] += 1;
                    self.start_state(
                        st.seeds[i],
                        i,
                        st.episodes[i],
                        &mut next[i * s..(i + 1) * s],
                    );
                    rewards[i] = 0.0;
                    terminated[i] = false;
                    st.elapsed[i] = 0;
                } else {
                    st.elapsed[i] += 1;
                    truncated[i] = st.elapsed[i] >= limit;
                }
                st.autoreset[i] = terminated[i] | truncated[i];
            }
            st.states = next;
            let mut obs = vec![0.0f32; n * o];
            self.env.observe(&st.states, &mut obs).py_err()?;
            let rewards: Vec<f64> = rewards.iter().map(|&r| r as f64).collect();
            Ok((obs, rewards, terminated, truncated))
        });
        let (obs, rewards, terminated, truncated) = out?;
        Ok((
            vec2(py, obs, n, o)?,
            vec1(py, rewards),
            vec1(py, terminated),
            vec1(py, truncated),
        ))
    }

    /// get_state() -> float32 [N, S]: a copy of every environment's state.
    fn get_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let states = self.with_state(py, |st| st.states.clone());
        vec2(py, states, self.n, self.env.state_size())
    }

    /// set_state(states): replaces every environment's state (float32 [N, S]). A state set by
    /// the user is live: the next step steps from it. Where an episode had ended (an autoreset
    /// pending), the autoreset is cancelled and the step count starts again at 0; elsewhere step
    /// counts stay (the episode goes on from the new state).
    fn set_state(&self, py: Python<'_>, states: &Bound<'_, PyAny>) -> PyResult<()> {
        let s = self.env.state_size();
        let arr = arrays::f32_matrix(states, "states", "[N, S]", Some(self.n), s)?;
        let slice = arr
            .as_slice()
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        self.with_state(py, |st| {
            st.states.copy_from_slice(slice);
            for (pending, elapsed) in st.autoreset.iter_mut().zip(st.elapsed.iter_mut()) {
                if *pending {
                    *pending = false;
                    *elapsed = 0;
                }
            }
            st.ready = true;
        });
        Ok(())
    }

    /// observe(states) -> float32 [L, O]: the observations of any states float32 [L, S].
    fn observe<'py>(
        &self,
        py: Python<'py>,
        states: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (s, o) = (self.env.state_size(), self.env.obs_size());
        let arr = arrays::f32_matrix(states, "states", "[L, S]", None, s)?;
        let slice = arr
            .as_slice()
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let l = slice.len() / s;
        let mut obs = vec![0.0f32; l * o];
        self.env.observe(slice, &mut obs).py_err()?;
        vec2(py, obs, l, o)
    }

    /// int64 [N]: steps since each environment's last reset.
    #[getter]
    fn elapsed_steps<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let e: Vec<i64> = self.with_state(py, |st| st.elapsed.iter().map(|&e| e as i64).collect());
        vec1(py, e)
    }

    /// bool [N]: environments whose next step starts a new episode.
    #[getter]
    fn autoreset_pending<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let pending = self.with_state(py, |st| st.autoreset.clone());
        vec1(py, pending)
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.n
    }

    #[getter]
    fn name(&self) -> &str {
        self.env.name()
    }

    #[getter]
    fn state_size(&self) -> usize {
        self.env.state_size()
    }

    #[getter]
    fn obs_size(&self) -> usize {
        self.env.obs_size()
    }

    #[getter]
    fn num_actions(&self) -> usize {
        self.env.num_actions()
    }

    #[getter]
    fn max_episode_steps(&self) -> usize {
        self.limit
    }
}

/// env_specs() -> list[dict]: every environment grove knows (``grove envs``): name, S, O, A,
/// episode limit, description, rewards.
#[pyfunction]
pub fn env_specs<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
    let out = PyList::empty(py);
    for spec in grove::env::registry() {
        let e = grove::env::make(spec.name).py_err()?;
        let d = PyDict::new(py);
        d.set_item("name", spec.name)?;
        d.set_item("names", spec.names())?;
        d.set_item("state_size", e.state_size())?;
        d.set_item("obs_size", e.obs_size())?;
        d.set_item("num_actions", e.num_actions())?;
        d.set_item("episode_limit", e.episode_limit())?;
        d.set_item("description", spec.description)?;
        d.set_item("rewards", spec.rewards)?;
        out.append(d)?;
    }
    Ok(out)
}
