//! The device layout, declared once: the uniform block ([`Params`]), the per-tree record
//! ([`TreeGpu`]), every storage buffer with its element type and shape ([`STORAGE`]), and the
//! named codes and constants the shaders compare against. From these declarations come the Rust
//! structs, the buffers and the bind-group layout ([`super::buffers`]) and the WGSL prelude every
//! phase shader starts with ([`wgsl_prelude`]), so adding a field or a buffer is one line here and
//! Rust and WGSL cannot disagree (`tests` below checks the WGSL offsets with naga).
//!
//! Shapes use B trees, N nodes per tree, A actions, S state values, O observation values, T table
//! entries and W network parameters. The forest's arrays (`[B, N]`, `[B, N, A]`, `[B, N, S]`) lie
//! as [`ForestLayout`] says: [`crate::forest::Forest`]'s `[(t * N + node) * A + a]` (`Rows`), or
//! trees innermost in blocks of [`TREE_BLOCK`] (`Blocked`), which the host converts to and from
//! on upload and download. Every other array is row-major, `[t * S + k]`.

pub use super::choices::ForestLayout;
use std::fmt::Write;

/// Threads per workgroup of every one-thread-per-tree kernel (and of the MLP kernel's rows).
pub const WORKGROUP: u32 = 64;

/// The largest S and O the shaders hold (`alias State = array<f32, S_MAX>`).
pub const S_MAX: usize = 12;

/// Simulations one `simulate.wgsl` dispatch runs at most: a whole search in one dispatch can
/// outlast the watchdog of a GPU that also drives a display (about 2 s on Windows and macOS), so
/// the search is cut into dispatches of this many simulations.
pub const SIM_CHUNK: u32 = 16;

/// Trees per block of [`ForestLayout::Blocked`]: a warp (NVIDIA) or half a wavefront (AMD), so
/// that one thread per tree reads 128 contiguous bytes per node field.
pub const TREE_BLOCK: usize = 32;

/// Entries of each of the ln and sqrt tables (T).
pub const TABLE_LEN: usize = 1 << 16;

/// The MLP pass's widest hidden layer (its workgroup arrays hold one layer).
pub const MLP_HIDDEN_MAX: usize = 1024;

/// The MLP pass's most outputs, A policy logits and the value (its `heads` array).
pub const MLP_OUTPUTS_MAX: usize = 16;

/// The widest hidden layer the one-thread-per-tree MLP kernel takes (its private `z1` array, and
/// h^2 loop iterations, well inside a software adapter's 65535, `limits`); wider networks run one
/// workgroup per tree.
pub const MLP_ROWS_HIDDEN_MAX: usize = 128;

/// One dimension of an MLP parameter in the weight buffer.
#[derive(Clone, Copy, Debug)]
pub enum MlpDim {
    /// O, the observation size.
    O,
    /// h, the hidden width.
    H,
    /// A, the actions.
    A,
    /// 1.
    One,
}

/// The MLP's parameters in the device's weight buffer, in `eval::mlp::PARAM_NAMES` order
/// (candle's layout, `W [out, in]`): the WGSL name of each one's offset, and its rows and columns.
pub const MLP_PARAMS: &[(&str, MlpDim, MlpDim)] = &[
    ("w1", MlpDim::H, MlpDim::O),
    ("b1", MlpDim::H, MlpDim::One),
    ("w2", MlpDim::H, MlpDim::H),
    ("b2", MlpDim::H, MlpDim::One),
    ("wp", MlpDim::A, MlpDim::H),
    ("bp", MlpDim::A, MlpDim::One),
    ("wv", MlpDim::One, MlpDim::H),
    ("bv", MlpDim::One, MlpDim::One),
];

/// Floats of the weight buffer for a network of O = `o`, hidden width `h` and A = `a`.
pub fn mlp_weights(o: usize, h: usize, a: usize) -> usize {
    mlp_param_sizes(o, h, a).map(|(_, n)| n).sum()
}

/// Each parameter of [`MLP_PARAMS`] with its number of floats, in order.
fn mlp_param_sizes(o: usize, h: usize, a: usize) -> impl Iterator<Item = (&'static str, usize)> {
    let size = move |d: MlpDim| match d {
        MlpDim::O => o,
        MlpDim::H => h,
        MlpDim::A => a,
        MlpDim::One => 1,
    };
    MLP_PARAMS
        .iter()
        .map(move |&(name, r, c)| (name, size(r) * size(c)))
}

/// Where parameter `name` of [`MLP_PARAMS`] starts in the weight buffer (floats), for an MLP of
/// O = `o`, h = `h`, A = `a`.
pub fn mlp_offset(name: &str, o: usize, h: usize, a: usize) -> usize {
    mlp_param_sizes(o, h, a)
        .take_while(|&(n, _)| n != name)
        .map(|(_, n)| n)
        .sum()
}

/// The constants `shaders/mlp_lanes.wgsl` is compiled with for an MLP of O = `o`, h = `h`,
/// A = `a`: the three sizes and every parameter's offset in the weights (`LANES_W2`, ...).
pub fn lanes_constants(o: usize, h: usize, a: usize) -> String {
    let mut s = format!(
        "const LANES_O: u32 = {o}u;\nconst LANES_H: u32 = {h}u;\nconst LANES_A: u32 = {a}u;\n"
    );
    for &(name, _, _) in MLP_PARAMS {
        let _ = writeln!(
            s,
            "const LANES_{}: u32 = {}u;",
            name.to_uppercase(),
            mlp_offset(name, o, h, a)
        );
    }
    s
}

/// `struct MlpOffsets` and `fn mlp_offsets()`: each parameter's offset in `weights`, from `P`.
fn mlp_offsets_wgsl() -> String {
    let wgsl = |d: MlpDim| match d {
        MlpDim::O => "P.o",
        MlpDim::H => "P.hidden",
        MlpDim::A => "P.a",
        MlpDim::One => "1u",
    };
    let mut s = String::from(
        "struct MlpOffsets {
",
    );
    for (name, _, _) in MLP_PARAMS {
        let _ = writeln!(s, "    {name}: u32,");
    }
    s.push_str(
        "}
fn mlp_offsets() -> MlpOffsets {
    var m: MlpOffsets;
    var at = 0u;
",
    );
    for &(name, r, c) in MLP_PARAMS {
        let _ = writeln!(
            s,
            "    m.{name} = at;
    at += {} * {};",
            wgsl(r),
            wgsl(c)
        );
    }
    s.push_str(
        "    return m;
}
",
    );
    s
}

/// Declares `pub const NAME: u32` codes and the table [`CODES`] the WGSL prelude writes them from.
macro_rules! codes {
    ($( $(#[doc = $doc:literal])* $name:ident = $v:literal ),+ $(,)?) => {
        $( $(#[doc = $doc])* pub const $name: u32 = $v; )+
        /// Every code, as the WGSL prelude declares it.
        pub const CODES: &[(&str, u32)] = &[ $( (stringify!($name), $v) ),+ ];
    };
}

codes! {
    /// `Params::formula`: UCT (2-12).
    FORMULA_UCT = 0,
    /// `Params::formula`: UCT-alpha0, (2-15) or (3-3).
    FORMULA_ALPHA_ZERO = 1,
    /// `Params::formula`: Gumbel (`search::gumbel`, shaders/gumbel.wgsl).
    FORMULA_GUMBEL = 2,
    /// `Params::q_init`: unvisited edges start at Q = 0.
    Q_INIT_ZERO = 0,
    /// `Params::q_init`: at the parent's mean value (3-2-1).
    Q_INIT_PARENT = 1,
    /// `Params::q_norm`: no normalization.
    Q_NORM_NONE = 0,
    /// `Params::q_norm`: moments (3-8), shift and scale from the host per tree.
    Q_NORM_MOMENTS = 1,
    /// `Params::q_norm`: min-max over this search's backed-up Q.
    Q_NORM_MIN_MAX = 2,
    /// `Params::q_norm`: per node, by its mean value and its visited siblings (mctx's).
    Q_NORM_PARENT_SIBLINGS = 3,
    /// `Params::activation`: ELU.
    ACT_ELU = 0,
    /// `Params::activation`: ReLU.
    ACT_RELU = 1,
    /// `Params::activation`: tanh.
    ACT_TANH = 2,
    /// `Params::baseline_kind`: the mean of every variance so far (4-1).
    BASELINE_ALL_HISTORY = 0,
    /// `Params::baseline_kind`: an exponential average at `baseline_rate`.
    BASELINE_EXPONENTIAL = 1,
    /// `Params::baseline_kind`: the mean of the last `window_k` variances (`window`).
    BASELINE_WINDOW = 2,
    /// `Tree::leaf_kind`: the walk stopped at an unexpanded edge.
    KIND_EXPAND = 0,
    /// `Tree::leaf_kind`: at a terminal node.
    KIND_TERMINAL = 1,
    /// `Tree::leaf_kind`: at the depth limit.
    KIND_DEPTH = 2,
    /// The root summary row (`SummaryRow`): n(root, a) as f32 from `SUM_VISITS * A`.
    SUM_VISITS = 0,
    /// Root Q from `SUM_Q * A`.
    SUM_Q = 1,
    /// Normalized root Q from `SUM_Q_NORM * A`.
    SUM_Q_NORM = 2,
    /// The exploration term from `SUM_EXPLORE * A`.
    SUM_EXPLORE = 3,
    /// The root prior from `SUM_PRIOR * A`.
    SUM_PRIOR = 4,
    /// V_hat at `SUM_TAIL * A`, V(root) at `SUM_TAIL * A + 1`, then (Gumbel) the root's visits
    /// at the phase start, `A` of them, from `SUM_TAIL * A + 2`.
    SUM_TAIL = 5,
}

/// The root summary row the `summary` kernel writes per tree (`out` `[B, 6A + 2]`,
/// shaders/summary.wgsl), declared once: the WGSL reads the same `SUM_*` codes from the prelude.
#[derive(Clone, Copy, Debug)]
pub struct SummaryRow {
    /// A.
    pub a: usize,
}

impl SummaryRow {
    /// Floats per tree: 6 A + 2.
    pub const fn width(self) -> usize {
        (SUM_TAIL as usize + 1) * self.a + 2
    }

    /// Where action `k` of the `[A]` column `column` (a `SUM_*` code below `SUM_TAIL`) lies.
    pub const fn at(self, column: u32, k: usize) -> usize {
        column as usize * self.a + k
    }

    /// V_hat, the root's mean value.
    pub const fn root_value(self) -> usize {
        SUM_TAIL as usize * self.a
    }

    /// V(root), the network's value.
    pub const fn network_value(self) -> usize {
        SUM_TAIL as usize * self.a + 1
    }

    /// Action `k` of the root's visits at the phase start (Gumbel).
    pub const fn phase_start(self, k: usize) -> usize {
        SUM_TAIL as usize * self.a + 2 + k
    }
}

/// A `#[repr(C)]` struct of 4-byte scalars shared with WGSL: the Rust struct, its WGSL
/// declaration (`WGSL`, the doc comments as WGSL comments) and its field offsets (`offsets`).
macro_rules! device_struct {
    (
        $(#[doc = $sdoc:literal])*
        $name:ident as $wgsl:literal {
            $( $(#[doc = $fdoc:literal])* $field:ident : $ty:ident ),* $(,)?
        }
    ) => {
        $(#[doc = $sdoc])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
        pub struct $name {
            $( $(#[doc = $fdoc])* pub $field: $ty, )*
        }

        impl $name {
            /// The WGSL declaration of this struct.
            pub const WGSL: &'static str = concat!(
                "struct ", $wgsl, " {\n",
                $( "    ", stringify!($field), ": ", stringify!($ty), ", //", $($fdoc,)* "\n", )*
                "}\n"
            );

            /// `(field, byte offset)` in declaration order.
            pub fn offsets() -> Vec<(&'static str, usize)> {
                vec![$( (stringify!($field), std::mem::offset_of!($name, $field)) ),*]
            }
        }
    };
}

device_struct! {
    /// The uniform block of every pass: the search configuration (`P` in WGSL).
    Params as "Params" {
        /// B
        b: u32,
        /// N
        n: u32,
        /// A
        a: u32,
        /// S
        s: u32,
        /// O
        o: u32,
        /// FORMULA_UCT, FORMULA_ALPHA_ZERO or FORMULA_GUMBEL
        formula: u32,
        /// 1: the "+ 1" of (2-15); 0: (3-3)
        bias: u32,
        /// Q_INIT_ZERO or Q_INIT_PARENT
        q_init: u32,
        /// Q_NORM_NONE, Q_NORM_MOMENTS, Q_NORM_MIN_MAX or Q_NORM_PARENT_SIBLINGS
        q_norm: u32,
        /// deepest edge count walked below the root
        max_depth: u32,
        /// discount
        gamma: f32,
        /// 1 / A, rounded on the host
        uniform_prior: f32,
        /// +infinity (WGSL has no literal for it)
        inf: f32,
        /// MLP h
        hidden: u32,
        /// ACT_ELU, ACT_RELU or ACT_TANH
        activation: u32,
        /// T: entries of each table in `tables`
        table_len: u32,
        /// 1: adaptive n_MCTS (4-1) decided on the device
        adaptive: u32,
        /// n_min of (4-1)
        n_min: u32,
        /// n_max of (4-1)
        n_max: u32,
        /// BASELINE_ALL_HISTORY, BASELINE_EXPONENTIAL or BASELINE_WINDOW
        baseline_kind: u32,
        /// the exponential baseline's rate
        baseline_rate: f32,
        /// 1: the environment's normalized reward variant
        reward_norm: u32,
        /// 1: Dirichlet root noise from `root_noise` mixed into the root priors this search
        noise: u32,
        /// the noise's weight: prior = (1 - f) prior + f eta
        noise_fraction: f32,
        /// K: variances in the window baseline's ring (1 without one)
        window_k: u32,
        /// 1: ties between equal scores are broken by a seeded draw (TieBreak::Random)
        tie_random: u32,
        /// Gumbel: m_max, the most root actions Sequential Halving considers
        gumbel_m: u32,
        /// Gumbel: c_visit of sigma
        c_visit: f32,
        /// Gumbel: c_scale of sigma
        c_scale: f32,
        /// n_base of (4-1): where a Gumbel search's second phase begins
        n_base: u32,
        /// simulations one dispatch of simulate.wgsl runs at most (SIM_CHUNK)
        sim_chunk: u32,
        /// tree reuse: the most nodes of the kept subtree (`SearchConfig::kept_max`)
        kept_max: u32,
        /// 1: a two-player zero-sum game (`BatchEnv::zero_sum`): discount -gamma per move
        zero_sum: u32,
        /// 1: the environment's legal-action masks (`BatchEnv::has_legal_actions`) are applied
        masked: u32,
        /// MuZero's pb_c_base (`SearchConfig::c_base`), 0 for a constant c
        c_base: f32,
        /// 1: a model on the host expands the leaves (`host_model`; `host_*` buffers)
        host_model: u32,
        /// 1: `host_legal` holds the roots' legal actions at `begin` (`Planner::plan_legal`)
        root_masked: u32,
        /// 1: chance nodes at every odd depth (a host model with outcomes, `model::chance`)
        stochastic: u32,
        /// 1: expectimax at chance nodes (`ChanceBackup::Expectimax`); 0: the mean
        chance_expectimax: u32,
        /// unused: the same
        pad2: u32,
    }
}

device_struct! {
    /// One tree's record on the device (`trees[t]` in WGSL): the GPU mirror of the in-search
    /// fields of `search::TreeStat`, the current leaf, and the host's per-tree switches.
    TreeGpu as "Tree" {
        /// exploration constant of this search
        c: f32,
        /// Q normalization (Q - shift) * inv_scale; min-max recomputes it
        shift: f32,
        /// see shift
        inv_scale: f32,
        /// simulations to run in this search (n_MCTS, or n_base then + n_adt)
        sims_wanted: u32,
        /// simulations done in this search
        sims_done: u32,
        /// Welford mean of this search's root returns R_i
        return_mean: f32,
        /// Welford M2 of the same
        return_m2: f32,
        /// min-max normalization: smallest Q backed up this search
        q_min: f32,
        /// min-max normalization: largest Q backed up this search
        q_max: f32,
        /// simulations that found the tree full
        overflow: u32,
        /// 1 while this simulation runs in this tree (select sets it)
        running: u32,
        /// the walk's end node (select -> expand -> backup)
        leaf_node: u32,
        /// the walk's edge (or the action `advance` takes)
        leaf_action: u32,
        /// edges between the root and leaf_node (its parity says a chance node's)
        leaf_depth: u32,
        /// KIND_EXPAND, KIND_TERMINAL or KIND_DEPTH
        leaf_kind: u32,
        /// the node expand created, -1 when none
        leaf_child: i32,
        /// the expanded (or advanced) step terminated
        leaf_done: u32,
        /// 1: evaluate leaf_obs (new non-terminal leaf, or an unevaluated root)
        leaf_eval: u32,
        /// reward of the expanded (or advanced) step
        leaf_reward: f32,
        /// discount d of the expanded step (search::expand::transition_discount, or gamma times
        /// a host model's)
        leaf_discount: f32,
        /// adaptive: the n_base phase is over, n_adt decided
        base_done: u32,
        /// adaptive: extra simulations granted (4-1)
        n_adt: u32,
        /// R~_t (4-1)
        variance: f32,
        /// R~_t / R~_roll
        variance_ratio: f32,
        /// R~_roll
        baseline: f32,
        /// how many variances R~_roll has seen
        baseline_count: u32,
        /// host: 1 where reset_roots replaces the tree by a fresh root
        reset: u32,
        /// host: 1 where advance keeps the subtree under the action (tree reuse)
        reuse: u32,
        /// advance: 1 where the tree kept its subtree
        reused: u32,
        /// advance: nodes of the kept subtree dropped past kept_max
        trimmed: u32,
        /// host: this decision's index (the high half of the tie-break counter)
        decisions: u32,
        /// host: rng::stream_base(seed, key), low 32 bits (random tie-breaks)
        rng_lo: u32,
        /// host: the same, high 32 bits
        rng_hi: u32,
    }
}

/// Where [`ForestLayout`] puts each word of the forest's arrays (the choice itself is in
/// [`super::choices`]).
impl ForestLayout {
    /// K: trees per block.
    pub const fn block(self) -> usize {
        match self {
            ForestLayout::Rows => 1,
            ForestLayout::Blocked => TREE_BLOCK,
        }
    }

    /// Trees the device's forest arrays hold for `b` trees: B rounded up to a whole block.
    pub fn padded(self, b: usize) -> usize {
        b.next_multiple_of(self.block())
    }

    /// Converts one forest array of 4-byte words from the CPU's `[B, N, m]` (`host`) into this
    /// layout (`[padded B / K, N, m, K]`, the padding zeroed); `Rows` copies.
    pub fn to_device(self, host: &[u32], b: usize, n: usize) -> Vec<u32> {
        let k = self.block();
        if k == 1 {
            return host.to_vec();
        }
        let m = host.len() / (b * n).max(1);
        let row = n * m; // one tree's words
        let mut dev = vec![0u32; self.padded(b) * row];
        for (t, tree) in host.chunks_exact(row).enumerate() {
            let block = &mut dev[(t / k) * row * k..(t / k + 1) * row * k];
            for (w, &x) in tree.iter().enumerate() {
                block[w * k + t % k] = x;
            }
        }
        dev
    }

    /// The inverse of [`ForestLayout::to_device`]: `[B, N, m]` from the device's words.
    pub fn to_host(self, dev: &[u32], b: usize, n: usize, m: usize) -> Vec<u32> {
        let k = self.block();
        let row = n * m;
        if k == 1 {
            return dev[..b * row].to_vec();
        }
        let mut host = vec![0u32; b * row];
        for (t, tree) in host.chunks_exact_mut(row).enumerate() {
            let block = &dev[(t / k) * row * k..(t / k + 1) * row * k];
            for (w, x) in tree.iter_mut().enumerate() {
                *x = block[w * k + t % k];
            }
        }
        host
    }
}

/// A dimension of a buffer's shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dim {
    /// Trees.
    B,
    /// Nodes per tree.
    N,
    /// Actions.
    A,
    /// State values.
    S,
    /// Observation values.
    O,
    /// Two actions' worth (`[B, 2A]`: a value and a saved copy).
    A2,
    /// Both tables: 2 T.
    T2,
    /// Network parameters.
    W,
    /// Variances in a window baseline's ring (at least 1).
    K,
    /// The MLP's hidden width h (at least 1).
    H,
    /// A root summary row: 6 A + 2.
    Summary,
}

/// The sizes the dimensions stand for, for one forest.
#[derive(Clone, Copy, Debug)]
pub struct Dims {
    /// B, N, A, S, O.
    pub b: usize,
    /// N
    pub n: usize,
    /// A
    pub a: usize,
    /// S
    pub s: usize,
    /// O
    pub o: usize,
    /// W (at least 1: a buffer may not be empty)
    pub w: usize,
    /// K (at least 1)
    pub k: usize,
    /// H (at least 1; 0 without an MLP)
    pub h: usize,
    /// The forest's layout: the B of a shape with N in it is padded to its block.
    pub layout: ForestLayout,
}

impl Dims {
    /// The number of elements of a buffer of `shape`.
    pub fn len(&self, shape: &[Dim]) -> usize {
        let b = if shape.contains(&Dim::N) {
            self.layout.padded(self.b)
        } else {
            self.b
        };
        shape
            .iter()
            .map(|d| match d {
                Dim::B => b,
                Dim::N => self.n,
                Dim::A => self.a,
                Dim::S => self.s,
                Dim::O => self.o,
                Dim::A2 => 2 * self.a,
                Dim::T2 => 2 * TABLE_LEN,
                Dim::W => self.w.max(1),
                Dim::K => self.k.max(1),
                Dim::H => self.h.max(1),
                Dim::Summary => SummaryRow { a: self.a }.width(),
            })
            .product()
    }
}

/// An element type of a storage buffer, with its WGSL name.
pub trait DeviceElem: bytemuck::Pod {
    /// The type's name in WGSL.
    const WGSL: &'static str;
}

impl DeviceElem for f32 {
    const WGSL: &'static str = "f32";
}
impl DeviceElem for u32 {
    const WGSL: &'static str = "u32";
}
impl DeviceElem for i32 {
    const WGSL: &'static str = "i32";
}
impl DeviceElem for TreeGpu {
    const WGSL: &'static str = "Tree";
}

/// The bind group of the buffers the passes write (read_write).
pub const GROUP_WRITTEN: u32 = 0;

/// The bind group of what the passes only read: the uniform [`Params`] (binding 0) and the
/// buffers of [`READ_ONLY`]. Bound `read`, they need no barrier between two dispatches (wgpu
/// orders every dispatch after the last one that may have written a read_write buffer).
pub const GROUP_READ: u32 = 1;

/// The storage buffers no shader writes (the host fills them): the ln / sqrt tables, the
/// network's parameters and the window baseline's ring. A shader that wrote one would not
/// compile.
pub const READ_ONLY: &[&str] = &["tables", "weights", "window"];

/// `(group, binding)` of the storage buffer `name`, or `None` where the schema has none.
pub fn binding_of(name: &str) -> Option<(u32, u32)> {
    let i = STORAGE.iter().position(|b| b.name == name)?;
    Some((STORAGE[i].group(), i as u32 + 1))
}

/// One storage buffer of the schema.
#[derive(Clone, Copy, Debug)]
pub struct BufferSpec {
    /// Its name, in Rust and in WGSL.
    pub name: &'static str,
    /// The WGSL element type.
    pub elem: &'static str,
    /// Bytes per element.
    pub elem_bytes: usize,
    /// Its shape.
    pub shape: &'static [Dim],
    /// What it holds.
    pub doc: &'static str,
}

impl BufferSpec {
    /// No shader writes it ([`READ_ONLY`]).
    pub fn read_only(&self) -> bool {
        READ_ONLY.contains(&self.name)
    }

    /// Its bind group: [`GROUP_READ`] where read-only, else [`GROUP_WRITTEN`].
    pub fn group(&self) -> u32 {
        if self.read_only() {
            GROUP_READ
        } else {
            GROUP_WRITTEN
        }
    }
}

/// The storage buffers: a struct with one `wgpu::Buffer` per line, the table [`STORAGE`] (binding
/// `i + 1` for row `i`, in the group [`BufferSpec::group`] says; binding 0 of [`GROUP_READ`] is
/// the uniform [`Params`]), and their creation.
macro_rules! storage_buffers {
    ($( $(#[doc = $doc:literal])* $name:ident : $elem:ty [$($dim:ident),+] = $init:expr ),+ $(,)?) => {
        /// The storage buffers on the device, in binding order (see [`STORAGE`]).
        pub struct Storage {
            $( $(#[doc = $doc])* pub $name: wgpu::Buffer, )+
        }

        /// Every storage buffer, in binding order from 1.
        pub const STORAGE: &[BufferSpec] = &[$(
            BufferSpec {
                name: stringify!($name),
                elem: <$elem as DeviceElem>::WGSL,
                elem_bytes: std::mem::size_of::<$elem>(),
                shape: &[$(Dim::$dim),+],
                doc: concat!($($doc),*),
            },
        )+];

        impl Storage {
            /// Every buffer of `dims`, filled with its initial value: `make(name, bytes)` creates
            /// each one ([`super::buffers`]).
            pub fn create(
                dims: &Dims,
                mut make: impl FnMut(&'static str, &[u8]) -> wgpu::Buffer,
            ) -> Self {
                Storage {
                    $( $name: make(stringify!($name), bytemuck::cast_slice::<$elem, u8>(
                        &vec![$init; dims.len(&[$(Dim::$dim),+])],
                    )), )+
                }
            }

            /// The buffers in binding order (binding `i + 1`).
            pub fn in_binding_order(&self) -> Vec<&wgpu::Buffer> {
                vec![$( &self.$name ),+]
            }

            /// The buffer called `name`.
            pub fn by_name(&self, name: &str) -> Option<&wgpu::Buffer> {
                match name {
                    $( stringify!($name) => Some(&self.$name), )+
                    _ => None,
                }
            }
        }
    };
}

// The forest's arrays (declared once, in `forest.rs`, with the CPU executor's forest), then the
// device's own.
crate::forest::forest_arrays!(storage_buffers {
    /// the per-tree records
    trees: TreeGpu [B] = TreeGpu::default(),
    /// the expanded (or advanced) next state; the input of reset_roots
    leaf_state: f32 [B, S] = 0.0,
    /// the evaluator's input
    leaf_obs: f32 [B, O] = 0.0,
    /// the evaluator's priors
    eval_prior: f32 [B, A] = 0.0,
    /// the evaluator's values
    eval_value: f32 [B] = 0.0,
    /// ln n and sqrt n for n < T, as the host computes them
    tables: f32 [T2] = 0.0,
    /// the root summary (see shaders/summary.wgsl)
    out: f32 [B, Summary] = 0.0,
    /// MLP parameters, eval::mlp::PARAM_NAMES order
    weights: f32 [W] = 0.0,
    /// Dirichlet root noise eta [B, A] (from the host), then the saved root priors [B, A]; Gumbel:
    /// its noise g [B, A] (from the host), then the root's visits at the phase start [B, A]
    root_noise: f32 [B, A2] = 0.0,
    /// the window baseline's ring of past variances (from the host, which updates its copy)
    window: f32 [B, K] = 0.0,
    /// the MLP's first hidden layer for every tree's leaf (shaders/mlp.wgsl)
    mlp_h1: f32 [B, H] = 0.0,
    /// the MLP's second hidden layer for every tree's leaf (shaders/mlp.wgsl)
    mlp_h2: f32 [B, H] = 0.0,
    /// a host model's reward of each tree's expanded edge (`host_model`)
    host_reward: f32 [B] = 0.0,
    /// a host model's discount of the same, times gamma
    host_discount: f32 [B] = 0.0,
    /// legal actions as bits from the host: the roots' (plan_legal's, with a model's root mask)
    /// for begin, then a host model's new leaves'
    host_legal: u32 [B] = u32::MAX,
});

/// What every phase shader starts with: the constants (`TREE_BLOCK` from `layout`) and codes,
/// [`Params`], [`TreeGpu`] (as `Tree`), and the bindings of [`STORAGE`]; then
/// `shaders/common.wgsl` follows.
pub fn wgsl_prelude(layout: ForestLayout) -> String {
    let mut s = String::from(
        "// Generated from src/backend/gpu/layout.rs (the one declaration of the device layout).\n",
    );
    let _ = writeln!(s, "const TREE_BLOCK: u32 = {}u;", layout.block());
    let _ = writeln!(s, "const WORKGROUP: u32 = {WORKGROUP}u;");
    let _ = writeln!(s, "const S_MAX: u32 = {S_MAX}u;");
    let _ = writeln!(s, "alias State = array<f32, {S_MAX}>;");
    let _ = writeln!(s, "const MLP_HIDDEN_MAX: u32 = {MLP_HIDDEN_MAX}u;");
    let _ = writeln!(s, "const MLP_OUTPUTS_MAX: u32 = {MLP_OUTPUTS_MAX}u;");
    let _ = writeln!(
        s,
        "const MLP_ROWS_HIDDEN_MAX: u32 = {MLP_ROWS_HIDDEN_MAX}u;"
    );
    for (name, v) in CODES {
        let _ = writeln!(s, "const {name}: u32 = {v}u;");
    }
    s.push_str(Params::WGSL);
    s.push_str(TreeGpu::WGSL);
    let _ = writeln!(
        s,
        "@group({GROUP_READ}) @binding(0) var<uniform> P: Params;"
    );
    s.push_str(&mlp_offsets_wgsl());
    for (i, b) in STORAGE.iter().enumerate() {
        let shape: Vec<String> = b.shape.iter().map(|d| format!("{d:?}")).collect();
        let _ = writeln!(
            s,
            "@group({}) @binding({}) var<storage, {}> {}: array<{}>; // [{}]{}",
            b.group(),
            i + 1,
            if b.read_only() { "read" } else { "read_write" },
            b.name,
            b.elem,
            shape.join(", "),
            b.doc
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// naga's layout of the generated WGSL against Rust's `#[repr(C)]`, field by field, and the
    /// struct sizes (the array stride of `trees`).
    #[test]
    fn wgsl_and_rust_agree_on_every_offset() {
        let src = format!(
            "{}\n@compute @workgroup_size(1) fn main() {{ let x = P.b + trees[0].sims_done; }}",
            wgsl_prelude(ForestLayout::Blocked)
        );
        let module = naga::front::wgsl::parse_str(&src).expect("the prelude parses");
        let mut layouter = naga::proc::Layouter::default();
        layouter
            .update(module.to_ctx())
            .expect("the prelude lays out");
        type Fields = Vec<(&'static str, usize)>;
        let rust: [(&str, Fields, usize); 2] = [
            ("Params", Params::offsets(), std::mem::size_of::<Params>()),
            ("Tree", TreeGpu::offsets(), std::mem::size_of::<TreeGpu>()),
        ];
        for (name, fields, size) in rust {
            let (handle, ty) = module
                .types
                .iter()
                .find(|(_, t)| t.name.as_deref() == Some(name))
                .unwrap_or_else(|| panic!("struct {name} in the prelude"));
            let naga::TypeInner::Struct { members, span } = &ty.inner else {
                panic!("{name} is a struct");
            };
            assert_eq!(members.len(), fields.len(), "{name}: field count");
            for (m, (field, offset)) in members.iter().zip(&fields) {
                assert_eq!(m.name.as_deref(), Some(*field), "{name}: field order");
                assert_eq!(m.offset as usize, *offset, "{name}.{field}: offset");
            }
            assert_eq!(*span as usize, size, "{name}: size");
            assert_eq!(layouter[handle].size as usize, size, "{name}: stride");
        }
        // Params is a uniform block: its size must be a multiple of 16 bytes.
        assert_eq!(std::mem::size_of::<Params>() % 16, 0);
    }

    /// The weight buffer's layout is the candle network's flat parameters, tensor by tensor.
    #[test]
    fn mlp_params_follow_the_network() {
        use crate::eval::{Activation, Mlp, MlpShape};
        let shape = MlpShape {
            obs: 6,
            hidden: 5,
            actions: 3,
            activation: Activation::Elu,
        };
        let flat = Mlp::new(shape, 1).unwrap().flat_params().unwrap();
        assert_eq!(flat.len(), MLP_PARAMS.len());
        let size = |d: MlpDim| match d {
            MlpDim::O => 6,
            MlpDim::H => 5,
            MlpDim::A => 3,
            MlpDim::One => 1,
        };
        for (p, &(name, r, c)) in flat.iter().zip(MLP_PARAMS) {
            assert_eq!(p.len(), size(r) * size(c), "{name}");
        }
        assert_eq!(
            mlp_weights(6, 5, 3),
            flat.iter().map(Vec::len).sum::<usize>()
        );
        // Each parameter's offset is the length of those before it, and `mlp_lanes.wgsl` is
        // compiled with those offsets.
        let lanes = lanes_constants(6, 5, 3);
        let mut at = 0;
        for (p, &(name, _, _)) in flat.iter().zip(MLP_PARAMS) {
            assert_eq!(mlp_offset(name, 6, 5, 3), at, "{name}");
            let line = format!("const LANES_{}: u32 = {at}u;", name.to_uppercase());
            assert!(lanes.contains(&line), "{line} in {lanes}");
            at += p.len();
        }
        for line in [
            "const LANES_O: u32 = 6u;",
            "const LANES_H: u32 = 5u;",
            "const LANES_A: u32 = 3u;",
        ] {
            assert!(lanes.contains(line), "{line} in {lanes}");
        }
    }

    /// The host's conversion puts element j of node i of tree t where the docs (and
    /// `shaders/common.wgsl`'s node_at / edge_at) say, pads B to whole blocks, and goes back.
    #[test]
    fn forest_layouts_place_every_word_and_round_trip() {
        let (b, n, m) = (37, 5, 3);
        let host: Vec<u32> = (0..(b * n * m) as u32).collect();
        for layout in [ForestLayout::Rows, ForestLayout::Blocked] {
            let k = layout.block();
            let dev = layout.to_device(&host, b, n);
            assert_eq!(dev.len(), layout.padded(b) * n * m);
            for t in 0..b {
                for i in 0..n {
                    for j in 0..m {
                        let at = (((t / k) * n + i) * m + j) * k + t % k;
                        assert_eq!(dev[at], host[(t * n + i) * m + j], "{layout:?}");
                    }
                }
            }
            assert_eq!(layout.to_host(&dev, b, n, m), host, "{layout:?}");
        }
        assert_eq!(ForestLayout::Blocked.padded(37), 64);
        assert_eq!(ForestLayout::Rows.padded(37), 37);
    }

    #[test]
    fn every_binding_is_declared_once_in_order() {
        let prelude = wgsl_prelude(ForestLayout::Rows);
        for (i, b) in STORAGE.iter().enumerate() {
            let access = if b.read_only() { "read" } else { "read_write" };
            let decl = format!(
                "@group({}) @binding({}) var<storage, {access}> {}:",
                b.group(),
                i + 1,
                b.name
            );
            assert_eq!(prelude.matches(&decl).count(), 1, "{decl}");
            assert_eq!(binding_of(b.name), Some((b.group(), i as u32 + 1)));
        }
        for name in READ_ONLY {
            assert!(binding_of(name).is_some(), "{name} is a buffer");
        }
        let mut names: Vec<&str> = STORAGE.iter().map(|b| b.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), STORAGE.len(), "buffer names are unique");
    }
}
