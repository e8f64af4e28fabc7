//! Small products computed as one FMA chain per output, in `k` order:
//!
//! ```text
//! out[r, n] = sum_k lhs[r, k] rhs[k, n]          Init::Zero:     acc = 0
//! out[0, n] = b[n] + sum_k lhs[0, k] rhs[k, n]   Init::Chain(b): acc = b[n]   (one row)
//! out[r, n] = b[r] + sum_k lhs[r, k] rhs[k, n]   Init::Rows(b):  acc = b[r]   (its transpose)
//! ```
//!
//! where the sum is the chain `acc = fma(lhs[r, k], rhs[k, n], acc)` for k = 0, 1, ... These are
//! exactly the orders `gemm` uses for the shapes grove hands it (a product of several rows: the
//! chain from 0, and a bias is added to its end; one row: the chain from the bias), so replacing
//! a `gemm` call by this kernel changes no bit of a result (`tests` below, against `gemm` itself)
//! and a run reproduces runs recorded before it.
//!
//! Why: two shapes where `gemm`'s fixed costs dominate.
//! - The training step's `z2 = a1 W2^T` at minibatch 16 reads W2 by columns; `gemm` needed W2^T
//!   packed first (a 256 KiB transpose, a fifth of a step). Here W2 is the row-major *left*
//!   operand and the minibatch lies in the SIMD lanes of the right one (`a1^T`, `[h, M]`).
//! - The search's one-leaf forward (`[1, h]` times `[h, h]`): `gemm`'s per-call setup was most of
//!   a leaf's time.

use super::matrix::MatRef;

/// Lanes of one accumulator block (an AVX-512 register of f32).
const W: usize = 16;

/// Where each output's chain starts.
#[derive(Clone, Copy, Debug)]
pub(super) enum Init<'a> {
    /// From 0: `out = lhs rhs` (`gemm`'s order for several rows, before it adds a bias).
    Zero,
    /// From `b[n]` (`gemm`'s order for one row).
    Chain(&'a [f32]),
    /// From `b[r]`: the one-row product computed transposed (`out^T = rhs^T lhs^T`).
    Rows(&'a [f32]),
}

/// `out [R, N] = init + lhs [R, K] rhs [K, N]` with `rhs` row-major (`rhs[k * n + j]`), `lhs` any
/// strided view, each output one FMA chain in `k` order (see the module docs for the orders).
pub(super) fn chain_matmul(out: &mut [f32], lhs: MatRef<'_>, rhs: &[f32], n: usize, init: Init) {
    let (r, k) = (lhs.rows, lhs.cols);
    assert!(
        lhs.in_bounds() && rhs.len() >= k * n && out.len() >= r * n,
        "chain_matmul operands out of shape"
    );
    match init {
        Init::Chain(b) => assert!(b.len() >= n, "chain_matmul bias shorter than a row"),
        Init::Rows(b) => assert!(b.len() >= r, "chain_matmul bias shorter than a column"),
        Init::Zero => {}
    }
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("fma") {
            // SAFETY: the features are present; the body indexes only within the asserted shapes.
            return unsafe { chain_avx512(out, lhs, rhs, n, init) };
        }
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            // SAFETY: as above.
            return unsafe { chain_avx2(out, lhs, rhs, n, init) };
        }
    }
    body::<Portable, 6, 4>(out, lhs, rhs, n, init);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
unsafe fn chain_avx512(out: &mut [f32], lhs: MatRef<'_>, rhs: &[f32], n: usize, init: Init) {
    // 12 rows keep 12 chains in flight (FMA latency 4 x 2 ports needs at least 8); one row uses
    // 8 column blocks for the same reason.
    body::<Avx512, 12, 8>(out, lhs, rhs, n, init);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn chain_avx2(out: &mut [f32], lhs: MatRef<'_>, rhs: &[f32], n: usize, init: Init) {
    // A block is two 8-lane registers here (LLVM vectorizes the portable tile), 16 of them.
    body::<Portable, 6, 4>(out, lhs, rhs, n, init);
}

/// Row tiles of `TR` rows x one block, or for a single row, tiles of `TC` blocks; the columns past
/// the last whole block one at a time.
#[inline(always)]
fn body<T: Tile, const TR: usize, const TC: usize>(
    out: &mut [f32],
    lhs: MatRef<'_>,
    rhs: &[f32],
    n: usize,
    init: Init,
) {
    let r = lhs.rows;
    let whole = n / W * W;
    if r == 1 {
        let mut j = 0;
        while j + TC * W <= whole {
            T::tile::<1, TC>(out, lhs, rhs, n, init, 0, j);
            j += TC * W;
        }
        while j < whole {
            T::tile::<1, 1>(out, lhs, rhs, n, init, 0, j);
            j += W;
        }
    } else {
        for j in (0..whole).step_by(W) {
            let mut i = 0;
            while i + TR <= r {
                T::tile::<TR, 1>(out, lhs, rhs, n, init, i, j);
                i += TR;
            }
            while i + 4 <= r {
                T::tile::<4, 1>(out, lhs, rhs, n, init, i, j);
                i += 4;
            }
            while i < r {
                T::tile::<1, 1>(out, lhs, rhs, n, init, i, j);
                i += 1;
            }
        }
    }
    for i in 0..r {
        for j in whole..n {
            let mut acc = match init {
                Init::Chain(b) => b[j],
                Init::Rows(b) => b[i],
                Init::Zero => 0.0,
            };
            for c in 0..lhs.cols {
                acc = lhs.get(i, c).mul_add(rhs[c * n + j], acc);
            }
            out[i * n + j] = acc;
        }
    }
}

/// One register tile: rows `i0..i0 + R`, columns `j0..j0 + C W`, in registers for the whole `k`
/// loop. The caller keeps the tile inside `out`, `lhs` and `rhs` (`chain_matmul`'s asserts).
trait Tile {
    fn tile<const R: usize, const C: usize>(
        out: &mut [f32],
        lhs: MatRef<'_>,
        rhs: &[f32],
        n: usize,
        init: Init,
        i0: usize,
        j0: usize,
    );
}

/// Plain Rust that LLVM vectorizes (to 256-bit registers: it will not choose 512 by itself).
struct Portable;

impl Tile for Portable {
    #[inline(always)]
    fn tile<const R: usize, const C: usize>(
        out: &mut [f32],
        lhs: MatRef<'_>,
        rhs: &[f32],
        n: usize,
        init: Init,
        i0: usize,
        j0: usize,
    ) {
        let mut acc = [[[0.0f32; W]; C]; R];
        for (t, row) in acc.iter_mut().enumerate() {
            for (blk, a) in row.iter_mut().enumerate() {
                match init {
                    Init::Chain(b) => a.copy_from_slice(&b[j0 + blk * W..j0 + (blk + 1) * W]),
                    Init::Rows(b) => a.fill(b[i0 + t]),
                    Init::Zero => {}
                }
            }
        }
        for c in 0..lhs.cols {
            let b = &rhs[c * n + j0..c * n + j0 + W * C];
            for (t, row) in acc.iter_mut().enumerate() {
                let x = lhs.get(i0 + t, c);
                for (blk, a) in row.iter_mut().enumerate() {
                    for (l, a) in a.iter_mut().enumerate() {
                        *a = x.mul_add(b[blk * W + l], *a);
                    }
                }
            }
        }
        for (t, row) in acc.iter().enumerate() {
            for (blk, a) in row.iter().enumerate() {
                let at = (i0 + t) * n + j0 + blk * W;
                out[at..at + W].copy_from_slice(a);
            }
        }
    }
}

/// AVX-512 registers, one 16-lane block each; only called from `chain_avx512`.
#[cfg(target_arch = "x86_64")]
struct Avx512;

#[cfg(target_arch = "x86_64")]
impl Tile for Avx512 {
    #[inline(always)]
    fn tile<const R: usize, const C: usize>(
        out: &mut [f32],
        lhs: MatRef<'_>,
        rhs: &[f32],
        n: usize,
        init: Init,
        i0: usize,
        j0: usize,
    ) {
        use std::arch::x86_64::*;
        // SAFETY: inlined into `chain_avx512` only (AVX-512F and FMA present); the tile's rows
        // and columns lie inside the operands (asserted by `chain_matmul`, kept by `body`).
        unsafe {
            let mut acc = [[_mm512_setzero_ps(); C]; R];
            for (t, row) in acc.iter_mut().enumerate() {
                for (blk, a) in row.iter_mut().enumerate() {
                    match init {
                        Init::Chain(b) => *a = _mm512_loadu_ps(b.as_ptr().add(j0 + blk * W)),
                        Init::Rows(b) => *a = _mm512_set1_ps(b[i0 + t]),
                        Init::Zero => {}
                    }
                }
            }
            let (lp, rp) = (lhs.data.as_ptr(), rhs.as_ptr());
            for c in 0..lhs.cols {
                let base = rp.add(c * n + j0);
                let mut b = [_mm512_setzero_ps(); C];
                for (blk, b) in b.iter_mut().enumerate() {
                    *b = _mm512_loadu_ps(base.add(blk * W));
                }
                for (t, row) in acc.iter_mut().enumerate() {
                    let x = _mm512_set1_ps(*lp.add((i0 + t) * lhs.rs + c * lhs.cs));
                    for (a, &b) in row.iter_mut().zip(&b) {
                        *a = _mm512_fmadd_ps(x, b, *a);
                    }
                }
            }
            let op = out.as_mut_ptr();
            for (t, row) in acc.iter().enumerate() {
                for (blk, &a) in row.iter().enumerate() {
                    _mm512_storeu_ps(op.add((i0 + t) * n + j0 + blk * W), a);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::fused::{MatRef, matmul};
    use super::*;

    fn data(len: usize, seed: usize, scale: f32) -> Vec<f32> {
        (0..len)
            .map(|i| ((i * 7919 + seed * 104_729) % 1009) as f32 / 504.5 - 1.0)
            .map(|x| x * scale)
            .collect()
    }

    /// Bit for bit against `gemm`: `Init::Chain` against a one-row product into the bias,
    /// `Init::Zero` against a product that does not accumulate; row-major and transposed views.
    #[test]
    fn every_bit_as_gemm() {
        let shapes = [
            (16, 256, 256),
            (3, 256, 256),
            (17, 33, 40),
            (2, 4, 256),
            (29, 255, 17),
            (1, 256, 256),
            (1, 4, 256),
            (1, 256, 3),
            (1, 9, 131),
        ];
        for (m, k, n) in shapes {
            let x = data(m * k, 1, 1.7);
            let w = data(k * n, 2, 0.13);
            let b = data(n, 3, 0.9);
            for transposed in [false, true] {
                let lhs = if transposed {
                    MatRef::row_major(&x, k, m).t()
                } else {
                    MatRef::row_major(&x, m, k)
                };
                let rhs = MatRef::row_major(&w, k, n);
                let mut got = vec![f32::NAN; m * n];
                let mut want = vec![0.0; m * n];
                if m == 1 {
                    // gemm itself (`dense` would take this kernel's path for one row).
                    want.copy_from_slice(&b);
                    matmul(&mut want, lhs, rhs, true, gemm::Parallelism::None);
                    chain_matmul(&mut got, lhs, &w, n, Init::Chain(&b));
                } else {
                    matmul(&mut want, lhs, rhs, false, gemm::Parallelism::None);
                    chain_matmul(&mut got, lhs, &w, n, Init::Zero);
                }
                let same = want
                    .iter()
                    .zip(&got)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{m}x{k}x{n} (lhs transposed: {transposed})");
                if m == 1 {
                    // The same one-row product transposed: w^T [n, k] times x^T [k, 1 -> 16 lanes].
                    let mut xt = vec![0.0; k * W];
                    (0..k).for_each(|c| xt[c * W] = lhs.get(0, c));
                    let mut t = vec![0.0; n * W];
                    let wt = MatRef::row_major(&w, k, n).t();
                    chain_matmul(&mut t, wt, &xt, W, Init::Rows(&b));
                    let same = (0..n).all(|j| t[j * W].to_bits() == want[j].to_bits());
                    assert!(same, "1x{k}x{n} transposed, chained from the bias");
                }
                // Independent of gemm: an f64 product, so a wrong index cannot hide in both.
                for i in 0..m {
                    for j in 0..n {
                        let bias = if m == 1 { b[j] as f64 } else { 0.0 };
                        let exact: f64 = bias
                            + (0..k)
                                .map(|c| lhs.get(i, c) as f64 * w[c * n + j] as f64)
                                .sum::<f64>();
                        let err = (got[i * n + j] as f64 - exact).abs();
                        assert!(
                            err < 1e-4 * (1.0 + exact.abs()),
                            "{m}x{k}x{n} at ({i}, {j})"
                        );
                    }
                }
            }
        }
    }
}
