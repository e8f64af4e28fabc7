//! The bridge to an evaluator without a shader (`GpuEvaluator::Host`): a search's evaluation step
//! on the host, between two submissions.

use super::buffers::Buffers;
use super::device::GpuContext;
use super::layout::TreeGpu;
use crate::error::Result;
use crate::eval::Evaluator;
use crate::search::{self, ForestStats};

/// The host half of an evaluate pass: reads the trees' leaf flags, observations and states
/// back, evaluates the flagged leaves (of simulation `sim`, or the roots) in one call with the
/// CPU executor's stream keys, checks the outputs as it does, and writes them to `eval_prior`
/// `[B, A]` and `eval_value` `[B]`.
pub(super) fn evaluate_on_host(
    ctx: &GpuContext,
    bufs: &Buffers,
    evaluator: &mut dyn Evaluator,
    stats: &ForestStats,
    sim: Option<u32>,
) -> Result<()> {
    let (b, a, s, o) = (
        bufs.shape.trees,
        bufs.shape.actions,
        bufs.shape.state_size,
        bufs.obs,
    );
    // The leaf flags, and only the inputs the evaluator reads.
    let inputs = evaluator.inputs();
    let mut wanted = vec![&bufs.trees];
    if inputs.obs {
        wanted.push(&bufs.leaf_obs);
    }
    if inputs.states {
        wanted.push(&bufs.leaf_state);
    }
    let enc = ctx.device.create_command_encoder(&Default::default());
    let data = ctx.submit_and_read(enc, &wanted)?;
    let dev: &[TreeGpu] = bytemuck::cast_slice(&data[0]);
    let obs_all: &[f32] = if inputs.obs {
        bytemuck::cast_slice(&data[1])
    } else {
        &[]
    };
    let states_all: &[f32] = if inputs.states {
        bytemuck::cast_slice(data.last().expect("the states were read"))
    } else {
        &[]
    };
    let flagged: Vec<usize> = (0..b).filter(|&t| dev[t].leaf_eval != 0).collect();
    if flagged.is_empty() {
        return Ok(());
    }
    let (mut obs, mut states, mut keys) = (Vec::new(), Vec::new(), Vec::new());
    for &t in &flagged {
        if inputs.obs {
            obs.extend_from_slice(&obs_all[t * o..(t + 1) * o]);
        }
        if inputs.states {
            states.extend_from_slice(&states_all[t * s..(t + 1) * s]);
        }
        keys.push(wave_key(stats, t, sim));
    }
    let l = flagged.len();
    let (mut priors, mut values) = (vec![0.0; l * a], vec![0.0; l]);
    let leaves = crate::eval::Leaves {
        states: &states,
        obs: &obs,
        keys: &keys,
    };
    evaluator.evaluate(leaves, &mut priors, &mut values)?;
    crate::eval::check_outputs(evaluator.name(), &priors, &values, a, |i| {
        let leaf = match sim {
            None => "root".to_string(),
            Some(i) => format!("leaf of simulation {i}"),
        };
        (flagged[i], leaf)
    })?;
    let (mut all_priors, mut all_values) = (vec![0.0f32; b * a], vec![0.0f32; b]);
    for (i, &t) in flagged.iter().enumerate() {
        all_priors[t * a..(t + 1) * a].copy_from_slice(&priors[i * a..(i + 1) * a]);
        all_values[t] = values[i];
    }
    let q = &ctx.queue;
    q.write_buffer(&bufs.eval_prior, 0, bytemuck::cast_slice(&all_priors));
    q.write_buffer(&bufs.eval_value, 0, bytemuck::cast_slice(&all_values));
    Ok(())
}

/// The stream key of tree `t`'s leaf in simulation `sim` (its root where `None`), as the CPU
/// executor keys them (`search::leaf_key`).
pub(super) fn wave_key(stats: &ForestStats, t: usize, sim: Option<u32>) -> u64 {
    let stat = &stats.trees[t];
    search::leaf_key(stat.key, stat.decisions, sim.unwrap_or(u32::MAX))
}
