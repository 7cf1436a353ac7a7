//! Resampling: bicubic position-embedding resize as explicit interpolation
//! matrices (so it is exact, differentiable and identical to PyTorch's
//! `upsample_bicubic2d`), and the DPT's bilinear `align_corners = true` resize.

use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Tensor, TensorData};

use super::config::PosResize;

/// PyTorch's cubic convolution constant `A`.
const CUBIC_A: f64 = -0.75;

/// Keys' cubic kernel weights of the four taps `x₀−1 … x₀+2` at fraction `t`:
/// `w(|d|) = ((A+2)|d| − (A+3))|d|² + 1` for `|d| ≤ 1`,
/// `w(|d|) = ((A|d| − 5A)|d| + 8A)|d| − 4A` for `1 < |d| < 2`.
fn cubic_weights(t: f64) -> [f64; 4] {
    let near = |x: f64| ((CUBIC_A + 2.0) * x - (CUBIC_A + 3.0)) * x * x + 1.0;
    let far = |x: f64| ((CUBIC_A * x - 5.0 * CUBIC_A) * x + 8.0 * CUBIC_A) * x - 4.0 * CUBIC_A;
    [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)]
}

/// Row-major `[n_out, n_in]` matrix `B` with `y = B·x` the 1-D bicubic resize of
/// PyTorch (`align_corners = False`): source `s = (i + ½)·scale − ½`,
/// `x₀ = ⌊s⌋`, taps `x₀−1 … x₀+2` clamped to `[0, n_in − 1]`.
/// `scale = n_in/(n_out + 0.1)` for [`PosResize::Offset`], `n_in/n_out` for [`PosResize::Exact`].
pub fn bicubic_matrix(n_in: usize, n_out: usize, mode: PosResize) -> Vec<f32> {
    let scale = match mode {
        PosResize::Offset => n_in as f64 / (n_out as f64 + 0.1),
        PosResize::Exact => n_in as f64 / n_out as f64,
    };
    let mut m = vec![0.0f64; n_out * n_in];
    for i in 0..n_out {
        let s = (i as f64 + 0.5) * scale - 0.5;
        let x0 = s.floor();
        let w = cubic_weights(s - x0);
        for (k, wk) in w.iter().enumerate() {
            let j = (x0 as i64 - 1 + k as i64).clamp(0, n_in as i64 - 1) as usize;
            m[i * n_in + j] += wk;
        }
    }
    m.into_iter().map(|v| v as f32).collect()
}

/// Resizes patch position embeddings `[1, M², D]` (row-major `M×M` grid) to
/// `[1, h·w, D]` as `P' = B_h · P · B_wᵀ` per channel, with [`bicubic_matrix`].
pub fn resize_pos_embed(patch_pos: Tensor<3>, grid: usize, h: usize, w: usize, mode: PosResize) -> Tensor<3> {
    let device = patch_pos.device();
    let [_, _, d] = patch_pos.dims();
    let bh = matrix(bicubic_matrix(grid, h, mode), [h, grid], &device);
    let bw = matrix(bicubic_matrix(grid, w, mode), [w, grid], &device);
    // [M, M, D] → [D, M, M]
    let p = patch_pos.reshape([grid, grid, d]).permute([2, 0, 1]);
    let rows = bh.unsqueeze::<3>().expand([d, h, grid]).matmul(p); // [D, h, M]
    let out = rows.matmul(bw.transpose().unsqueeze::<3>().expand([d, grid, w])); // [D, h, w]
    out.permute([1, 2, 0]).reshape([1, h * w, d])
}

fn matrix(v: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// Bilinear resize of `[B, C, H, W]` to `[B, C, h, w]` with `align_corners = true`
/// (the DPT decoder's `F.interpolate(..., mode="bilinear", align_corners=True)`).
pub fn bilinear_align_corners(x: Tensor<4>, h: usize, w: usize) -> Tensor<4> {
    let [_, _, h0, w0] = x.dims();
    if (h0, w0) == (h, w) {
        return x;
    }
    interpolate(x, InterpolateOptions::new(InterpolateMode::Bilinear).with_align_corners(true).with_output_size([h, w]))
}

/// Bilinear resize with half-pixel centres (`align_corners = false`), used to bring
/// camera frames to the model's input size and depth maps back.
pub fn bilinear_half_pixel(x: Tensor<4>, h: usize, w: usize) -> Tensor<4> {
    let [_, _, h0, w0] = x.dims();
    if (h0, w0) == (h, w) {
        return x;
    }
    interpolate(x, InterpolateOptions::new(InterpolateMode::Bilinear).with_align_corners(false).with_output_size([h, w]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_sum_to_one_and_exact_same_size_is_identity() {
        for (a, b) in [(2, 3), (37, 5), (5, 37), (4, 4)] {
            for mode in [PosResize::Offset, PosResize::Exact] {
                let m = bicubic_matrix(a, b, mode);
                for i in 0..b {
                    let s: f32 = m[i * a..(i + 1) * a].iter().sum();
                    assert!((s - 1.0).abs() < 1e-6, "{a}->{b} row {i} sums to {s}");
                }
            }
        }
        let m = bicubic_matrix(4, 4, PosResize::Exact);
        for i in 0..4 {
            for j in 0..4 {
                assert!((m[i * 4 + j] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-7);
            }
        }
    }

    #[test]
    fn upsampling_two_to_three_matches_pytorch() {
        // torch.nn.functional.interpolate(torch.tensor([[[[0., 1.]]]]), size=(1, 3),
        //   mode="bicubic", align_corners=False) → [-0.08680556, 0.5, 1.08680556]
        let m = bicubic_matrix(2, 3, PosResize::Exact);
        let y: Vec<f32> = (0..3).map(|i| m[i * 2 + 1]).collect();
        for (a, b) in y.iter().zip([-0.08680556f32, 0.5, 1.08680556]) {
            assert!((a - b).abs() < 1e-6, "{y:?}");
        }
    }

    #[test]
    fn pos_embed_resize_applies_the_separable_matrices() {
        let device = Device::flex();
        let (g, d, h, w) = (3, 2, 4, 5);
        let vals: Vec<f32> = (0..g * g * d).map(|i| (i as f32 * 0.37).sin()).collect();
        let p = Tensor::<3>::from_data(TensorData::new(vals.clone(), [1, g * g, d]), &device);
        let out = resize_pos_embed(p, g, h, w, PosResize::Offset).into_data();
        let out = out.as_slice::<f32>().unwrap();
        let (bh, bw) = (bicubic_matrix(g, h, PosResize::Offset), bicubic_matrix(g, w, PosResize::Offset));
        for y in 0..h {
            for x in 0..w {
                for c in 0..d {
                    let mut s = 0.0f32;
                    for i in 0..g {
                        for j in 0..g {
                            s += bh[y * g + i] * bw[x * g + j] * vals[(i * g + j) * d + c];
                        }
                    }
                    assert!((out[(y * w + x) * d + c] - s).abs() < 1e-5);
                }
            }
        }
    }
}
