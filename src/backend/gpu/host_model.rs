//! The bridge to a model on the host (`GpuExecutor::for_model`): a wave's expansion, or the
//! roots' evaluation, on the host between two submissions, as `super::host_eval` does for an
//! evaluator. The device keeps the forest and runs selection, the node stores and the backup
//! (`shaders/expand.wgsl`'s `model_prepare` and `expand_model`); the host reads back the flagged
//! trees' states `[B, S]` and their actions, makes the one model call, checks it as the CPU
//! executor does (`backend::cpu`, `expand_with_model`), and writes the results.

use super::buffers::Buffers;
use super::device::GpuContext;
use super::host_eval::wave_key;
use super::layout::TreeGpu;
use crate::backend::check_some_legal;
use crate::error::Result;
use crate::model::{self, Model, RootOut, StepOut};
use crate::search::ForestStats;

/// Legal actions `[A]` (A <= 32, checked where the executor is made) as the bits of `host_legal`.
fn bits(legal: &[bool]) -> u32 {
    legal
        .iter()
        .enumerate()
        .fold(0u32, |b, (k, &l)| b | ((l as u32) << k))
}

/// `host_legal` `[B]` for the roots' mask `root_legal` (`[B, A]`, `Planner::plan_legal`): what an
/// environment's search reads at `begin`, on top of the environment's own mask.
pub(super) fn root_bits(root_legal: &[bool], a: usize) -> Vec<u32> {
    root_legal.chunks(a).map(bits).collect()
}

/// The host half of a model's wave: reads the trees' flags and `leaf_state` back, calls the model
/// on the flagged trees (the unevaluated roots where `sim` is `None`, with `root_legal` on top of
/// the model's root mask; else the expanding leaves of simulation `sim`, their parents' states
/// and actions), with the CPU executor's stream keys, checks the outputs (nothing is written
/// when a row is bad), and writes `leaf_state` (the next states), `host_reward`,
/// `host_discount` (gamma times the model's), `host_legal`, `eval_prior` (softmax over the legal
/// actions where the model gives logits) and `eval_value` (0 where the step ended the episode).
pub(super) fn model_on_host(
    ctx: &GpuContext,
    bufs: &Buffers,
    model: &mut dyn Model,
    stats: &ForestStats,
    sim: Option<u32>,
    gamma: f32,
    root_legal: Option<&[bool]>,
) -> Result<()> {
    let (b, a, s) = (bufs.shape.trees, bufs.shape.actions, bufs.shape.state_size);
    let enc = ctx.device.create_command_encoder(&Default::default());
    let data = ctx.submit_and_read(enc, &[&bufs.trees, &bufs.leaf_state])?;
    let dev: &[TreeGpu] = bytemuck::cast_slice(&data[0]);
    let states_all: &[f32] = bytemuck::cast_slice(&data[1]);
    let flagged: Vec<usize> = (0..b).filter(|&t| dev[t].leaf_eval != 0).collect();
    if flagged.is_empty() {
        return Ok(());
    }
    let l = flagged.len();
    let (mut states, mut keys, mut actions) = (
        Vec::with_capacity(l * s),
        Vec::with_capacity(l),
        Vec::with_capacity(l),
    );
    for &t in &flagged {
        states.extend_from_slice(&states_all[t * s..(t + 1) * s]);
        keys.push(wave_key(stats, t, sim));
        actions.push(dev[t].leaf_action);
    }
    let (mut priors, mut values) = (vec![0.0; l * a], vec![0.0; l]);
    let mut legal = vec![true; l * a];
    let (mut next, mut rewards, mut discounts) = (Vec::new(), vec![0.0; l], vec![1.0; l]);
    // Rows that are afterstates (a decision node's step into a chance node): half a real step,
    // so gamma does not discount them.
    let mut half_step = Vec::new();
    let logits = model.logits();
    match sim {
        None => {
            let out = RootOut {
                priors: &mut priors,
                values: &mut values,
                legal: &mut legal,
            };
            let which = |i: usize| (flagged[i], "root".to_string());
            model::root_checked(model, &states, &keys, out, which)?;
        }
        Some(i) => {
            next = vec![0.0; l * s];
            half_step = vec![false; l];
            // With chance nodes, rows below a decision node (even depth) are afterstates, the
            // rest outcomes: one call each, over its own rows (`backend::cpu`, `expand_group`).
            let stochastic = model.num_outcomes() > 0;
            let kind = |j: usize| stochastic && dev[flagged[j]].leaf_depth.is_multiple_of(2);
            for after in [false, true] {
                let rows: Vec<usize> = (0..l).filter(|&j| kind(j) == after).collect();
                if rows.is_empty() {
                    continue;
                }
                let m = rows.len();
                let pick = |x: &[f32], w: usize| -> Vec<f32> {
                    rows.iter()
                        .flat_map(|&j| x[j * w..(j + 1) * w].iter().copied())
                        .collect()
                };
                let (sub_states, sub_actions, sub_keys) = (
                    pick(&states, s),
                    rows.iter().map(|&j| actions[j]).collect::<Vec<_>>(),
                    rows.iter().map(|&j| keys[j]).collect::<Vec<_>>(),
                );
                let (mut n2, mut r2, mut d2) = (vec![0.0; m * s], vec![0.0; m], vec![1.0; m]);
                let (mut p2, mut v2, mut l2) = (vec![0.0; m * a], vec![0.0; m], vec![true; m * a]);
                let out = StepOut {
                    next: &mut n2,
                    rewards: &mut r2,
                    discounts: &mut d2,
                    priors: &mut p2,
                    values: &mut v2,
                    legal: &mut l2,
                };
                let leaf = |k: usize| (flagged[rows[k]], format!("leaf of simulation {i}"));
                let node = |k: usize| {
                    let t = flagged[rows[k]];
                    (t, dev[t].leaf_action, dev[t].leaf_node)
                };
                let inputs = (&sub_states[..], &sub_actions[..], &sub_keys[..]);
                model::expand_checked(model, after, inputs, out, leaf, node)?;
                for (k, &j) in rows.iter().enumerate() {
                    next[j * s..(j + 1) * s].copy_from_slice(&n2[k * s..(k + 1) * s]);
                    priors[j * a..(j + 1) * a].copy_from_slice(&p2[k * a..(k + 1) * a]);
                    legal[j * a..(j + 1) * a].copy_from_slice(&l2[k * a..(k + 1) * a]);
                    rewards[j] = r2[k];
                    discounts[j] = d2[k];
                    half_step[j] = after;
                    values[j] = v2[k];
                }
            }
        }
    }
    if !model.masks() {
        legal.fill(true);
    }
    // Softmax over the model's legal actions first, then plan_legal's mask on top, as the CPU
    // executor does (its `store_evaluation` renormalizes over both).
    if logits {
        for (row, mask) in priors.chunks_mut(a).zip(legal.chunks(a)) {
            model::softmax_legal(row, mask);
        }
    }
    if let (None, Some(root)) = (sim, root_legal) {
        for (i, &t) in flagged.iter().enumerate() {
            for k in 0..a {
                legal[i * a + k] &= root[t * a + k];
            }
        }
    }
    if sim.is_none() {
        check_some_legal(&legal, a, |i| format!("tree {}'s root", flagged[i]))?;
    }
    let (mut all_priors, mut all_values) = (vec![0.0f32; b * a], vec![0.0f32; b]);
    let mut all_bits = vec![u32::MAX; b];
    let (mut all_rewards, mut all_discounts) = (vec![0.0f32; b], vec![0.0f32; b]);
    let mut all_next = vec![0.0f32; b * s];
    for (i, &t) in flagged.iter().enumerate() {
        all_priors[t * a..(t + 1) * a].copy_from_slice(&priors[i * a..(i + 1) * a]);
        all_bits[t] = bits(&legal[i * a..(i + 1) * a]);
        let d = discounts[i];
        all_values[t] = if d == 0.0 { 0.0 } else { values[i] };
        if sim.is_some() {
            all_rewards[t] = rewards[i];
            all_discounts[t] = if half_step[i] { d } else { gamma * d };
            all_next[t * s..(t + 1) * s].copy_from_slice(&next[i * s..(i + 1) * s]);
        }
    }
    let q = &ctx.queue;
    q.write_buffer(&bufs.eval_prior, 0, bytemuck::cast_slice(&all_priors));
    q.write_buffer(&bufs.eval_value, 0, bytemuck::cast_slice(&all_values));
    q.write_buffer(&bufs.host_legal, 0, bytemuck::cast_slice(&all_bits));
    if sim.is_some() {
        q.write_buffer(&bufs.leaf_state, 0, bytemuck::cast_slice(&all_next));
        q.write_buffer(&bufs.host_reward, 0, bytemuck::cast_slice(&all_rewards));
        q.write_buffer(&bufs.host_discount, 0, bytemuck::cast_slice(&all_discounts));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legal_actions_become_bits_in_action_order() {
        assert_eq!(bits(&[true, false, true]), 0b101);
        assert_eq!(root_bits(&[false, true, true, false], 2), vec![0b10, 0b01]);
    }
}
