//! Counter-based random numbers: `hash(seed, stream, counter)`.
//!
//! A stateless hash instead of a sequential generator, so that every tree (stream) draws the same
//! numbers whether it is searched alone or in a batch, on the CPU or in a WGSL shader, and a run is
//! reproducible from its seed alone. The mixer is SplitMix64's finalizer (Steele et al., 2014).

/// SplitMix64 finalizer: a bijective 64-bit mixer with good avalanche.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// 64 random bits for `(seed, stream, counter)`.
#[inline]
pub fn bits(seed: u64, stream: u64, counter: u64) -> u64 {
    bits_from(stream_base(seed, stream), counter)
}

/// The half of [`bits`] that depends on `(seed, stream)` only: `bits(seed, stream, c) ==
/// bits_from(stream_base(seed, stream), c)`. The GPU executor uploads it per tree and computes
/// [`bits_from`] in WGSL (`shaders/rng.wgsl`).
#[inline]
pub fn stream_base(seed: u64, stream: u64) -> u64 {
    let a = mix64(seed ^ 0x9e37_79b9_7f4a_7c15);
    mix64(a ^ stream.wrapping_mul(0xd1b5_4a32_d192_ed03))
}

/// The counter half of [`bits`].
#[inline]
pub fn bits_from(base: u64, counter: u64) -> u64 {
    mix64(base ^ counter.wrapping_mul(0x8cb9_2ba7_2f3d_8dd7))
}

/// Uniform f32 in [0, 1) (24 random mantissa bits).
#[inline]
pub fn uniform(seed: u64, stream: u64, counter: u64) -> f32 {
    (bits(seed, stream, counter) >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

/// Uniform f32 in [lo, hi).
#[inline]
pub fn uniform_in(seed: u64, stream: u64, counter: u64, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * uniform(seed, stream, counter)
}

/// Uniform integer in `0..n` (n > 0), by Lemire's multiply-shift (bias below 2^-32 for small n).
#[inline]
pub fn below(seed: u64, stream: u64, counter: u64, n: u32) -> u32 {
    (((bits(seed, stream, counter) >> 32) * n as u64) >> 32) as u32
}

/// A small sequential generator over the same hash, for code that draws many numbers in order.
#[derive(Clone, Debug)]
pub struct Stream {
    seed: u64,
    stream: u64,
    counter: u64,
}

impl Stream {
    /// A generator for `stream` under `seed`, at counter 0.
    pub fn new(seed: u64, stream: u64) -> Self {
        Stream {
            seed,
            stream,
            counter: 0,
        }
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.counter += 1;
        bits(self.seed, self.stream, self.counter)
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f32 {
        self.counter += 1;
        uniform(self.seed, self.stream, self.counter)
    }

    /// Uniform in `0..n`.
    #[inline]
    pub fn below(&mut self, n: u32) -> u32 {
        self.counter += 1;
        below(self.seed, self.stream, self.counter, n)
    }

    /// Standard normal, by Box-Muller (f64 inside for accuracy in the tails).
    pub fn normal(&mut self) -> f64 {
        let u1 = ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64; // (0, 1]
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Gamma(shape, 1) by Marsaglia and Tsang (2000); shape < 1 by the boost x * U^(1/shape).
    pub fn gamma(&mut self, shape: f64) -> f64 {
        if shape < 1.0 {
            let u = ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
            return self.gamma(shape + 1.0) * u.powf(1.0 / shape);
        }
        let d = shape - 1.0 / 3.0;
        let c = 1.0 / (9.0 * d).sqrt();
        loop {
            let x = self.normal();
            let v = (1.0 + c * x).powi(3);
            if v <= 0.0 {
                continue;
            }
            let u = ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
            if u.ln() < 0.5 * x * x + d - d * v + d * v.ln() {
                return d * v;
            }
        }
    }

    /// A sample of Dirichlet(alpha, ..., alpha) written into `out`.
    pub fn dirichlet(&mut self, alpha: f64, out: &mut [f32]) {
        let mut g = Vec::with_capacity(out.len());
        for _ in 0..out.len() {
            g.push(self.gamma(alpha));
        }
        let sum: f64 = g.iter().sum::<f64>().max(f64::MIN_POSITIVE);
        for (o, x) in out.iter_mut().zip(g) {
            *o = (x / sum) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_is_in_range_and_roughly_flat() {
        let mut hist = [0u32; 10];
        for i in 0..100_000 {
            let u = uniform(7, 3, i);
            assert!((0.0..1.0).contains(&u));
            hist[(u * 10.0) as usize] += 1;
        }
        for h in hist {
            assert!((9_500..10_500).contains(&h), "bucket count {h}");
        }
    }

    #[test]
    fn streams_differ_and_repeat() {
        assert_eq!(bits(1, 2, 3), bits(1, 2, 3));
        assert_ne!(bits(1, 2, 3), bits(1, 3, 3));
        assert_ne!(bits(1, 2, 3), bits(2, 2, 3));
    }

    #[test]
    fn dirichlet_sums_to_one() {
        let mut s = Stream::new(0, 0);
        let mut out = [0.0f32; 5];
        for _ in 0..100 {
            s.dirichlet(0.3, &mut out);
            let sum: f32 = out.iter().sum();
            assert!((sum - 1.0).abs() < 1e-5);
            assert!(out.iter().all(|&p| p >= 0.0));
        }
    }
}
