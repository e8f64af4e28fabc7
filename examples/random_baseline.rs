//! Mean return of uniformly random play on every environment (the baseline a trained agent is
//! compared against): `cargo run --release --example random_baseline`.

use grove::{env, rng};

fn main() -> grove::Result<()> {
    let episodes = 1000;
    for spec in env::registry() {
        let e = env::make(spec.name)?;
        let (s, a) = (e.state_size(), e.num_actions() as u32);
        let mut states = vec![0.0; episodes * s];
        e.reset(1, &mut states)?;
        let mut next = states.clone();
        let mut returns = vec![0.0f64; episodes];
        let mut alive = vec![true; episodes];
        let (mut rewards, mut done) = (vec![0.0; episodes], vec![false; episodes]);
        let mut actions = vec![0u32; episodes];
        for t in 0..e.episode_limit() {
            for (i, act) in actions.iter_mut().enumerate() {
                *act = rng::below(7, i as u64, t as u64, a);
            }
            e.step(&states, &actions, &mut next, &mut rewards, &mut done)?;
            for i in 0..episodes {
                if alive[i] {
                    returns[i] += rewards[i] as f64;
                    alive[i] = !done[i];
                }
            }
            std::mem::swap(&mut states, &mut next);
        }
        let mean = returns.iter().sum::<f64>() / episodes as f64;
        let sd = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / episodes as f64).sqrt();
        println!(
            "{:<12} random play over {episodes} episodes: mean return {mean:.2} (sd {sd:.2})",
            spec.name
        );
    }
    Ok(())
}
