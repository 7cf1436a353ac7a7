//! Sums per-row gradients over a minibatch in parallel with a summation order that
//! depends only on the number of rows, never on the thread count.
//!
//! Rows `0..m` are cut into `⌈m / leaf⌉` leaves of `leaf = max(TILE, ⌈m / MAX_LEAVES⌉
//! rounded up to a TILE multiple)` rows; a leaf walks its rows tile by tile
//! ([`TILE`]), accumulating into its own gradient vector; leaves are combined by a
//! fixed binary tree (`[lo, hi)` splits at `lo + (hi − lo)/2`, left + right), whose
//! two halves rayon may run on two threads. Same rows ⇒ same leaves ⇒ same tree ⇒
//! the same bits, whether 1 or 64 threads ran it.

use std::cell::RefCell;

use super::loss::LossSums;
use super::mlp::{TILE, Tape};

/// Most leaves per minibatch: enough to keep a few threads busy, few enough that
/// combining their gradient vectors stays negligible.
pub(crate) const MAX_LEAVES: usize = 32;

/// Gradient vector (parameter layout) and diagnostic sums of a set of rows.
#[derive(Debug, Clone)]
pub(crate) struct Partial {
    /// `Σ ∂L/∂θ` over the rows.
    pub grads: Vec<f32>,
    /// Loss diagnostics over the rows.
    pub sums: LossSums,
}

impl Partial {
    fn zeros(n: usize) -> Self {
        Self { grads: vec![0.0; n], sums: LossSums::default() }
    }

    fn add(&mut self, other: &Partial) {
        for (g, &o) in self.grads.iter_mut().zip(&other.grads) {
            *g += o;
        }
        self.sums.add(&other.sums);
    }
}

/// Rows per leaf for an `m`-row minibatch (module docs).
pub(crate) fn leaf_rows(m: usize) -> usize {
    m.div_ceil(MAX_LEAVES).div_ceil(TILE).max(1) * TILE
}

thread_local! {
    static TAPE: RefCell<Tape> = RefCell::new(Tape::default());
}

/// `Σ_tiles tile(start, t, tape, partial)` over rows `0..m` in the fixed order of the
/// module docs; `tile` handles rows `start..start + t` (`t ≤ TILE`) and adds into
/// `partial` (`n_params` gradients).
pub(crate) fn sum_over_rows<F>(m: usize, n_params: usize, tile: &F) -> Partial
where
    F: Fn(usize, usize, &mut Tape, &mut Partial) + Sync,
{
    let leaf = leaf_rows(m);
    let node = |lo: usize, hi: usize| tree(lo, hi, leaf, m, n_params, tile);
    node(0, m.div_ceil(leaf).max(1))
}

fn tree<F>(lo: usize, hi: usize, leaf: usize, m: usize, n_params: usize, tile: &F) -> Partial
where
    F: Fn(usize, usize, &mut Tape, &mut Partial) + Sync,
{
    if hi - lo <= 1 {
        let mut p = Partial::zeros(n_params);
        let (start, end) = (lo * leaf, ((lo + 1) * leaf).min(m));
        TAPE.with_borrow_mut(|tape| {
            for s in (start..end).step_by(TILE) {
                tile(s, TILE.min(end - s), tape, &mut p);
            }
        });
        return p;
    }
    let mid = lo + (hi - lo) / 2;
    let (mut left, right) =
        rayon::join(|| tree(lo, mid, leaf, m, n_params, tile), || tree(mid, hi, leaf, m, n_params, tile));
    left.add(&right);
    left
}

/// Runs `tile(start, t, tape, out_rows)` for the tiles of rows `0..n`, where
/// `out_rows` is that tile's `t·width` slice of `out`; tiles run in parallel when
/// there are at least `min_parallel` rows. Each tile writes only its own rows.
pub(crate) fn for_each_tile<F>(n: usize, width: usize, out: &mut [f32], min_parallel: usize, tile: &F)
where
    F: Fn(usize, usize, &mut Tape, &mut [f32]) + Sync,
{
    use rayon::prelude::*;
    let run = |(k, rows): (usize, &mut [f32])| {
        let start = k * TILE;
        TAPE.with_borrow_mut(|tape| tile(start, TILE.min(n - start), tape, rows));
    };
    let out = &mut out[..n * width];
    if n >= min_parallel {
        out.par_chunks_mut(TILE * width).enumerate().for_each(run);
    } else {
        out.chunks_mut(TILE * width).enumerate().for_each(run);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leaves_cover_the_rows_and_depend_only_on_m() {
        assert_eq!(leaf_rows(1), TILE);
        assert_eq!(leaf_rows(1024), TILE);
        assert_eq!(leaf_rows(65536), 2112);
        for m in [1, 95, 96, 97, 1000, 4096, 65536, 100_000] {
            let leaf = leaf_rows(m);
            assert_eq!(leaf % TILE, 0);
            assert!(m.div_ceil(leaf) <= MAX_LEAVES, "m = {m}");
        }
    }

    #[test]
    fn the_sum_is_bitwise_the_same_on_any_number_of_threads() {
        // Values whose float sum depends on the order.
        let m = 5000;
        let vals: Vec<f32> = (0..m).map(|i| ((i * 7919) % 1013) as f32 * 1.37e-3 + 1e4 * ((i % 3) as f32 - 1.0)).collect();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                sum_over_rows(m, 2, &|s, t, _tape: &mut Tape, p: &mut Partial| {
                    for &v in &vals[s..s + t] {
                        p.grads[0] += v;
                        p.grads[1] += v * v;
                        p.sums.pg += v as f64;
                    }
                })
            })
        };
        let one = run(1);
        for threads in [2, 3, 8] {
            let p = run(threads);
            assert_eq!(p.grads[0].to_bits(), one.grads[0].to_bits());
            assert_eq!(p.grads[1].to_bits(), one.grads[1].to_bits());
            assert_eq!(p.sums.pg.to_bits(), one.sums.pg.to_bits());
        }
        let exact: f64 = vals.iter().map(|&v| v as f64).sum();
        assert!((one.sums.pg - exact).abs() < 1e-6 * exact.abs().max(1.0));
    }
}
