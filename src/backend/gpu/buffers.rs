//! The buffers of [`super::layout`] on the device, and the two bind groups every pass shares:
//! [`GROUP_WRITTEN`] with the buffers the passes write, [`GROUP_READ`] with the uniform
//! [`Params`] (binding 0) and the read-only buffers; the storage buffer of row `i` of [`STORAGE`]
//! is binding `i + 1` of its group (shapes and element types are declared there, once). The forest's arrays lie in
//! the context's [`ForestLayout`]; [`Buffers::upload`] and [`Buffers::download`] convert from and
//! to the CPU's. Every buffer grove makes is made here: [`GpuContext::storage`],
//! [`GpuContext::uniform`] and the readback of [`GpuContext::submit_and_read`].

use super::choices::ForestLayout;
use super::device::GpuContext;
use super::layout::{
    Dim, Dims, GROUP_READ, GROUP_WRITTEN, Params, STORAGE, Storage, TABLE_LEN, WORKGROUP,
};
use crate::error::{Error, Result};
use crate::forest::{Forest, Shape};

/// Storage buffers in the bind group (bindings 1..=STORAGE_BUFFERS).
pub const STORAGE_BUFFERS: u32 = STORAGE.len() as u32;

/// The device-resident forest and scratch buffers (deref to [`Storage`] for each one by name),
/// with the bind group over all of them.
pub struct Buffers {
    /// B, N, A, S.
    pub shape: Shape,
    /// O.
    pub obs: usize,
    /// How the forest's arrays lie (the shaders' `TREE_BLOCK`).
    pub forest_layout: ForestLayout,
    /// The uniform [`Params`].
    pub params: wgpu::Buffer,
    /// Every storage buffer of the schema.
    pub storage: Storage,
    /// The layouts of `bind_groups`, by group index.
    pub layouts: [wgpu::BindGroupLayout; 2],
    /// [`GROUP_WRITTEN`] and [`GROUP_READ`], by group index.
    pub bind_groups: [wgpu::BindGroup; 2],
}

impl std::ops::Deref for Buffers {
    type Target = Storage;
    fn deref(&self) -> &Storage {
        &self.storage
    }
}

/// The dimensions of a forest of `shape` in `layout` with O = `obs`, `weights` network
/// parameters, a window baseline of `window` variances and an MLP of hidden width `hidden` (0:
/// none).
fn dims(
    shape: Shape,
    layout: ForestLayout,
    obs: usize,
    weights: usize,
    window: usize,
    hidden: usize,
) -> Dims {
    Dims {
        layout,
        h: hidden,
        b: shape.trees,
        n: shape.capacity,
        a: shape.actions,
        s: shape.state_size,
        o: obs,
        w: weights,
        k: window,
    }
}

/// Bytes of the largest storage buffer (a `[B, N, max(A, S)]` array in practice).
fn largest_bytes(d: &Dims) -> u64 {
    STORAGE
        .iter()
        .filter(|b| b.shape != [Dim::W])
        .map(|b| (d.len(b.shape) * b.elem_bytes) as u64)
        .max()
        .unwrap_or(0)
}

/// Checks that the forest fits the device's buffer limits; the error names the largest B x N
/// (or B x h, for an MLP of hidden width `hidden`).
pub fn check_fits(ctx: &GpuContext, shape: Shape, weights: usize, hidden: usize) -> Result<()> {
    let limit = ctx
        .limits
        .max_storage_buffer_binding_size
        .min(ctx.limits.max_buffer_size);
    let per = 4 * shape.actions.max(shape.state_size) as u64;
    let hidden_bytes = 4 * shape.trees as u64 * hidden as u64;
    if hidden_bytes > limit {
        return Err(Error::config(format!(
            "B x h = {} x {hidden} hidden activations ({hidden_bytes} bytes) exceed the largest storage buffer of GPU adapter {} ({limit} bytes); lower the number of trees or the network's hidden width, or use the CPU backend",
            shape.trees, ctx.adapter.name
        )));
    }
    let bytes = largest_bytes(&dims(shape, ctx.forest_layout, 1, weights, 1, 0));
    if bytes > limit {
        return Err(Error::config(format!(
            "B x N = {} x {} = {} nodes is too large for GPU adapter {}: its largest storage buffer is {} bytes, and a node takes {} bytes in the [B, N, {}] arrays, so B x N may be at most {}; lower the number of trees or `capacity`, or use the CPU backend",
            shape.trees,
            shape.capacity,
            shape.trees as u64 * shape.capacity as u64,
            ctx.adapter.name,
            limit,
            per,
            shape.actions.max(shape.state_size),
            limit / per
        )));
    }
    if 4 * weights as u64 > limit {
        return Err(Error::config(format!(
            "the network's {weights} parameters do not fit one storage buffer of GPU adapter {} ({limit} bytes)",
            ctx.adapter.name
        )));
    }
    let need = STORAGE_BUFFERS;
    let have = ctx.limits.max_storage_buffers_per_shader_stage;
    if have < need {
        return Err(Error::config(format!(
            "GPU adapter {} binds {have} storage buffers per shader stage; grove's search needs {need}",
            ctx.adapter.name
        )));
    }
    let groups = (shape.trees as u64).div_ceil(WORKGROUP as u64);
    let max_groups = ctx.limits.max_compute_workgroups_per_dimension as u64;
    if groups > max_groups * max_groups {
        return Err(Error::config(format!(
            "B = {} trees exceed what GPU adapter {} can dispatch",
            shape.trees, ctx.adapter.name
        )));
    }
    Ok(())
}

/// The layouts and bind groups of [`GROUP_WRITTEN`] and [`GROUP_READ`] over `params` and
/// `storage`.
fn bind_groups(
    ctx: &GpuContext,
    params: &wgpu::Buffer,
    storage: &Storage,
) -> ([wgpu::BindGroupLayout; 2], [wgpu::BindGroup; 2]) {
    // (group, binding, buffer, binding type) of every binding.
    let uniform = (GROUP_READ, 0, params, wgpu::BufferBindingType::Uniform);
    let all: Vec<_> = std::iter::once(uniform)
        .chain(
            STORAGE
                .iter()
                .zip(storage.in_binding_order())
                .enumerate()
                .map(|(i, (spec, buf))| {
                    let ty = wgpu::BufferBindingType::Storage {
                        read_only: spec.read_only(),
                    };
                    (spec.group(), i as u32 + 1, buf, ty)
                }),
        )
        .collect();
    let group = |g: u32| {
        let mine = || all.iter().filter(move |b| b.0 == g);
        let entries: Vec<wgpu::BindGroupLayoutEntry> = mine()
            .map(|&(_, binding, _, ty)| wgpu::BindGroupLayoutEntry {
                binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        let layout = ctx
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("grove forest"),
                entries: &entries,
            });
        let entries: Vec<wgpu::BindGroupEntry> = mine()
            .map(|&(_, binding, buf, _)| wgpu::BindGroupEntry {
                binding,
                resource: buf.as_entire_binding(),
            })
            .collect();
        let bind_group = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("grove forest"),
            layout: &layout,
            entries: &entries,
        });
        (layout, bind_group)
    };
    let (l0, g0) = group(GROUP_WRITTEN);
    let (l1, g1) = group(GROUP_READ);
    ([l0, l1], [g0, g1])
}

impl Buffers {
    /// Sets both bind groups of `pass`.
    pub fn bind(&self, pass: &mut wgpu::ComputePass<'_>) {
        for (g, group) in self.bind_groups.iter().enumerate() {
            pass.set_bind_group(g as u32, group, &[]);
        }
    }

    /// Buffers for `shape` (every tree one unevaluated root with zero state), O = `obs`, a
    /// weight buffer of `weights` floats, a window ring of `window` variances per tree (each at
    /// least one) and the hidden layers of an MLP of width `hidden` per tree (0: none).
    pub fn new(
        ctx: &GpuContext,
        shape: Shape,
        obs: usize,
        weights: usize,
        window: usize,
        hidden: usize,
    ) -> Result<Self> {
        check_fits(ctx, shape, weights, hidden)?;
        let mut tables = vec![0f32; 2 * TABLE_LEN];
        for i in 0..TABLE_LEN {
            tables[i] = (i as f32).ln();
            tables[TABLE_LEN + i] = (i as f32).sqrt();
        }
        let params = ctx.uniform("params", &Params::default());
        let oom = ctx.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let layout_of_forest = ctx.forest_layout;
        let storage = Storage::create(
            &dims(shape, layout_of_forest, obs, weights, window, hidden),
            |name, bytes| ctx.storage(name, bytes),
        );
        if let Some(e) = pollster::block_on(oom.pop()) {
            return Err(Error::device(format!(
                "out of device memory for a forest of B x N = {} x {} nodes: {e}; lower the number of trees or `capacity`",
                shape.trees, shape.capacity
            )));
        }
        ctx.queue
            .write_buffer(&storage.tables, 0, bytemuck::cast_slice(&tables));
        let (layouts, bind_groups) = bind_groups(ctx, &params, &storage);
        Ok(Buffers {
            shape,
            obs,
            forest_layout: layout_of_forest,
            params,
            storage,
            layouts,
            bind_groups,
        })
    }

    /// Words per node of the forest array `name` (1, A or S), or `None` for a per-tree array
    /// (`next_free`), which every layout keeps as it is.
    fn per_node(&self, name: &str) -> Option<usize> {
        let spec = STORAGE.iter().find(|b| b.name == name)?;
        if !spec.shape.contains(&Dim::N) {
            return None;
        }
        let d = dims(self.shape, self.forest_layout, self.obs, 1, 1, 0);
        Some(d.len(&spec.shape[2..]))
    }

    /// Writes every array of [`Forest::ARRAYS`] of `forest` (of this shape) into the buffer of the
    /// same name, in this layout: a checkpoint's trees.
    pub fn upload(&self, ctx: &GpuContext, forest: &Forest) {
        let (b, n) = (self.shape.trees, self.shape.capacity);
        for name in Forest::ARRAYS {
            let buf = self
                .storage
                .by_name(name)
                .expect("every forest array is a buffer");
            let bytes = forest.array_bytes(name).expect("a forest array");
            match self.per_node(name) {
                Some(_) => {
                    let words = self
                        .forest_layout
                        .to_device(bytemuck::cast_slice(bytes), b, n);
                    ctx.queue.write_buffer(buf, 0, bytemuck::cast_slice(&words));
                }
                None => ctx.queue.write_buffer(buf, 0, bytes),
            }
        }
    }

    /// The whole forest, copied back to the host in the CPU's layout (for tests, debugging,
    /// checkpoints and growth; a search never needs it): every array of [`Forest::ARRAYS`] from
    /// the buffer of the same name.
    pub fn download(&self, ctx: &GpuContext) -> Result<Forest> {
        let (b, n) = (self.shape.trees, self.shape.capacity);
        let enc = ctx.device.create_command_encoder(&Default::default());
        let bufs: Vec<&wgpu::Buffer> = Forest::ARRAYS
            .iter()
            .map(|name| {
                self.storage
                    .by_name(name)
                    .expect("every forest array is a buffer")
            })
            .collect();
        let data = ctx.submit_and_read(enc, &bufs)?;
        let mut forest = Forest::new(self.shape);
        for (name, bytes) in Forest::ARRAYS.iter().zip(&data) {
            let dst = forest.array_bytes_mut(name).expect("a forest array");
            let len = dst.len();
            match self.per_node(name) {
                Some(m) => {
                    let words = self
                        .forest_layout
                        .to_host(bytemuck::cast_slice(bytes), b, n, m);
                    dst.copy_from_slice(bytemuck::cast_slice(&words));
                }
                None => dst.copy_from_slice(&bytes[..len]),
            }
        }
        Ok(forest)
    }
}

/// Every buffer grove makes on a device: storage, uniform and readback.
impl GpuContext {
    /// A storage buffer holding `data` (also usable as copy source and destination).
    pub fn storage<T: bytemuck::Pod>(&self, label: &str, data: &[T]) -> wgpu::Buffer {
        use wgpu::util::DeviceExt;
        let bytes: &[u8] = bytemuck::cast_slice(data);
        // wgpu rejects zero-sized bindings: keep at least one word.
        let pad = [0u8; 4];
        self.device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: if bytes.is_empty() { &pad } else { bytes },
                usage: wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::COPY_SRC
                    | wgpu::BufferUsages::COPY_DST,
            })
    }

    /// A uniform buffer holding `value`.
    pub fn uniform<T: bytemuck::Pod>(&self, label: &str, value: &T) -> wgpu::Buffer {
        use wgpu::util::DeviceExt;
        self.device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytemuck::bytes_of(value),
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            })
    }

    /// Copies `buffers` (each whole) into one staging buffer in `encoder`'s order, submits the
    /// encoder and blocks until the copies are mapped; returns each buffer's bytes.
    pub fn submit_and_read(
        &self,
        mut encoder: wgpu::CommandEncoder,
        buffers: &[&wgpu::Buffer],
    ) -> Result<Vec<Vec<u8>>> {
        let total: u64 = buffers.iter().map(|b| b.size()).sum();
        // One staging buffer for the context, grown when a readback needs more (a search reads
        // back the same buffers every time, so after the first it is never made again).
        let mut slot = self.staging.lock().unwrap_or_else(|p| p.into_inner());
        let staging = match slot.take() {
            Some(b) if b.size() >= total => b,
            _ => self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("grove readback"),
                size: total.max(4),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
        };
        let mut offset = 0;
        for b in buffers {
            encoder.copy_buffer_to_buffer(b, 0, &staging, offset, b.size());
            offset += b.size();
        }
        self.queue.submit([encoder.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, ..total.max(4), move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::device(format!("lost while waiting: {e}")))?;
        rx.recv()
            .map_err(|_| Error::device("the readback was cancelled"))?
            .map_err(|e| Error::device(format!("the readback failed: {e}")))?;
        let view = staging
            .get_mapped_range(..total.max(4))
            .map_err(|e| Error::device(format!("the readback failed: {e}")))?;
        let mut out = Vec::with_capacity(buffers.len());
        let mut offset = 0usize;
        for b in buffers {
            let n = b.size() as usize;
            out.push(view[offset..offset + n].to_vec());
            offset += n;
        }
        drop(view);
        staging.unmap();
        *slot = Some(staging);
        Ok(out)
    }
}
