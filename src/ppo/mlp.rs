//! The actor-critic of [`super::network`] computed by hand: forward pass and
//! backward pass (reverse-mode, written out layer by layer) on tiles of rows,
//! over the flat parameter vector, with the kernels of [`super::kernels`].
//!
//! Forward for one tile `x: [t, obs_dim]` (module docs of `network`):
//! `z_l = act(pre_l)`, `pre_1 = x·W₁ + b₁`, `pre_l = z_{l−1}·W_l[..h] + x·W_l[h..] + b_l`
//! (D2RL), `y = z_L·W_h + b_h`. The tape keeps `z_l` and `d_l = act'(pre_l)`.
//!
//! Backward from `∂L/∂y` (`dy: [t, act_dim + 1]`), accumulating into a gradient
//! vector laid out like the parameters:
//! `∂W_h += z_Lᵀ·dy`, `∂b_h += Σ_rows dy`, `δ_L = (dy·W_hᵀ) ⊙ d_L`;
//! for `l = L..1`: `∂W_l[..h] += z_{l−1}ᵀ·δ_l` (`xᵀ·δ_1` for the first layer),
//! `∂W_l[h..] += xᵀ·δ_l`, `∂b_l += Σ_rows δ_l`, `δ_{l−1} = (δ_l·W_l[..h]ᵀ) ⊙ d_{l−1}`.
//! The observation gets no gradient.
//!
//! A row's forward result depends only on that row (kernels' invariant), so a
//! policy acting on a batch gives every row what it would get alone.

use super::config::Activation;
use super::kernels::{Init, Isa, Strided, elu_in_place, gemm, mul_in_place, relu_in_place, tanh_in_place};
use super::network::NetShape;

/// Rows per tile: the tile's activations (`t × 128` and `t × 64` floats twice) stay
/// in the L2 cache; a multiple of the kernels' 6-row register block.
pub(crate) const TILE: usize = 96;

/// One linear layer's place in the flat parameter vector.
#[derive(Debug, Clone)]
struct Layer {
    /// Offset of `W [fan_in, out]`.
    w: usize,
    /// Offset of `b [out]`.
    b: usize,
    /// Width of the previous activation (`obs_dim` for the first layer).
    in_z: usize,
    /// Whether rows `in_z..` of `W` multiply the observation (D2RL, layers after the first).
    dense_x: bool,
    /// Output width.
    out: usize,
}

/// The network bound to one parameter vector, with the transposed weights the
/// backward pass multiplies by (`W[..h]ᵀ`, `[out, in_z]` row-major).
#[derive(Debug)]
pub(crate) struct Net<'p> {
    isa: Isa,
    obs_dim: usize,
    activation: Activation,
    params: &'p [f32],
    /// The hidden layers, then the head.
    layers: Vec<Layer>,
    /// `W_l[..in_z]ᵀ` of every layer but the first (index = layer).
    wt: Vec<Vec<f32>>,
}

impl<'p> Net<'p> {
    /// Binds `params` (`shape.num_params()` values) for forward passes only.
    pub(crate) fn new(isa: Isa, shape: &NetShape, params: &'p [f32]) -> Self {
        assert_eq!(params.len(), shape.num_params(), "parameter count");
        // Offsets as in `NetShape::param_specs`: per linear `W [fan_in, out]`, `b [out]`.
        let n_hidden = shape.hidden.len();
        let mut offset = 0;
        let layers = (shape.linear_dims().into_iter().enumerate())
            .map(|(l, (fan_in, out))| {
                let dense_x = l > 0 && l < n_hidden && shape.d2rl;
                let in_z = if dense_x { fan_in - shape.obs_dim } else { fan_in };
                let ly = Layer { w: offset, b: offset + fan_in * out, in_z, dense_x, out };
                offset += (fan_in + 1) * out;
                ly
            })
            .collect();
        Self { isa, obs_dim: shape.obs_dim, activation: shape.activation, params, layers, wt: Vec::new() }
    }

    /// Binds `params` for forward and backward passes (computes the transposes).
    pub(crate) fn with_backward(isa: Isa, shape: &NetShape, params: &'p [f32]) -> Self {
        let mut net = Self::new(isa, shape, params);
        net.wt = net
            .layers
            .iter()
            .enumerate()
            .map(|(l, ly)| {
                if l == 0 {
                    return Vec::new();
                }
                let w = &params[ly.w..ly.w + ly.in_z * ly.out];
                let mut t = vec![0.0f32; ly.in_z * ly.out];
                for i in 0..ly.in_z {
                    for j in 0..ly.out {
                        t[j * ly.in_z + i] = w[i * ly.out + j];
                    }
                }
                t
            })
            .collect();
        net
    }

    /// The instruction set the kernels run with.
    pub(crate) fn isa(&self) -> Isa {
        self.isa
    }

    /// Observation width.
    pub(crate) fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The bound parameter vector (`NetShape::param_specs` layout; `log σ` last).
    pub(crate) fn params(&self) -> &'p [f32] {
        self.params
    }

    /// Number of parameters (the gradient vector's length).
    pub(crate) fn num_params(&self) -> usize {
        self.params.len()
    }

    /// Width of the head output (`act_dim + 1`).
    pub(crate) fn out_dim(&self) -> usize {
        self.layers.last().expect("a head").out
    }

    fn w(&self, ly: &Layer) -> &'p [f32] {
        &self.params[ly.w..ly.w + (ly.in_z + if ly.dense_x { self.obs_dim } else { 0 }) * ly.out]
    }

    /// Forward pass of `t ≤ TILE` rows `x: [t, obs_dim]` into `tape` (`tape.y` = `[μ | v̂]`).
    pub(crate) fn forward(&self, x: &[f32], t: usize, tape: &mut Tape) {
        let o = self.obs_dim;
        assert!(t <= TILE && x.len() >= t * o, "forward: {t} rows");
        tape.fit(self);
        let n_hidden = self.layers.len() - 1;
        for (l, ly) in self.layers.iter().enumerate() {
            let w = self.w(ly);
            let bias = &self.params[ly.b..ly.b + ly.out];
            let (done, rest) = tape.z.split_at_mut(l);
            let input = if l == 0 { x } else { &done[l - 1][..] };
            let out = if l == n_hidden { &mut tape.y[..] } else { &mut rest[0][..] };
            gemm(self.isa, t, ly.out, ly.in_z, Strided::rows(input, ly.in_z), w, ly.out, out, ly.out, Init::Row(bias));
            if ly.dense_x {
                gemm(self.isa, t, ly.out, o, Strided::rows(x, o), &w[ly.in_z * ly.out..], ly.out, out, ly.out, Init::Accumulate);
            }
            if l < n_hidden {
                let (z, d) = (&mut out[..t * ly.out], &mut tape.d[l][..t * ly.out]);
                match self.activation {
                    Activation::Elu => elu_in_place(self.isa, z, d),
                    Activation::Relu => relu_in_place(self.isa, z, d),
                    Activation::Tanh => tanh_in_place(self.isa, z, d),
                }
            }
        }
    }

    /// Backward pass of the last [`Net::forward`] of these `t` rows from `tape.dy`
    /// (`∂L/∂y`, `[t, act_dim + 1]`), adding `∂L/∂θ` into `grads` (parameter layout).
    /// Needs [`Net::with_backward`].
    pub(crate) fn backward(&self, x: &[f32], t: usize, tape: &mut Tape, grads: &mut [f32]) {
        assert_eq!(self.wt.len(), self.layers.len(), "Net::backward needs Net::with_backward");
        assert_eq!(grads.len(), self.params.len(), "gradient count");
        assert!(t <= TILE && x.len() >= t * self.obs_dim, "backward: {t} rows");
        let n_hidden = self.layers.len() - 1;
        let Tape { z, d, dy, delta, .. } = tape;
        // Head: its input is z_L; ∂L/∂z_L goes to delta[0].
        self.layer_grads(n_hidden, x, &z[n_hidden - 1], dy, t, grads);
        self.input_grad(n_hidden, dy, t, &mut delta[0]);
        let mut c = 0;
        for l in (0..n_hidden).rev() {
            let [d0, d1] = &mut *delta;
            let (cur, other) = if c == 0 { (d0, d1) } else { (d1, d0) };
            let out = self.layers[l].out;
            // δ_l = (∂L/∂z_l) ⊙ act'(pre_l).
            mul_in_place(self.isa, &mut cur[..t * out], &d[l][..t * out]);
            let input = if l == 0 { x } else { &z[l - 1][..] };
            self.layer_grads(l, x, input, cur, t, grads);
            if l > 0 {
                self.input_grad(l, cur, t, other);
                c = 1 - c;
            }
        }
    }

    /// `∂W_l += inputᵀ·δ` (and `xᵀ·δ` for the D2RL rows), `∂b_l += Σ_rows δ`.
    fn layer_grads(&self, l: usize, x: &[f32], input: &[f32], delta: &[f32], t: usize, grads: &mut [f32]) {
        let (ly, isa, o) = (&self.layers[l], self.isa, self.obs_dim);
        let gw = &mut grads[ly.w..];
        gemm(isa, ly.in_z, ly.out, t, Strided::transposed(input, ly.in_z), delta, ly.out, gw, ly.out, Init::Accumulate);
        if ly.dense_x {
            let gx = &mut grads[ly.w + ly.in_z * ly.out..];
            gemm(isa, o, ly.out, t, Strided::transposed(x, o), delta, ly.out, gx, ly.out, Init::Accumulate);
        }
        // Σ_rows δ = a 1×t row of ones times δ.
        let ones = Strided { data: &[1.0], rs: 0, cs: 0 };
        gemm(isa, 1, ly.out, t, ones, delta, ly.out, &mut grads[ly.b..], ly.out, Init::Accumulate);
    }

    /// `∂L/∂z_{l−1} = δ_l·W_l[..in_z]ᵀ` into `out: [t, in_z]`.
    fn input_grad(&self, l: usize, delta: &[f32], t: usize, out: &mut [f32]) {
        let ly = &self.layers[l];
        gemm(self.isa, t, ly.in_z, ly.out, Strided::rows(delta, ly.out), &self.wt[l], ly.in_z, out, ly.in_z, Init::Zero);
    }
}

/// Per-tile activations of [`Net::forward`] and scratch of [`Net::backward`]; reused
/// across calls (sized on first use).
#[derive(Debug, Default)]
pub(crate) struct Tape {
    /// `z_l`, `[TILE, h_l]` per hidden layer.
    z: Vec<Vec<f32>>,
    /// `act'(pre_l)`, `[TILE, h_l]` per hidden layer.
    d: Vec<Vec<f32>>,
    /// Head output `[TILE, act_dim + 1]`.
    pub y: Vec<f32>,
    /// `∂L/∂y`, `[TILE, act_dim + 1]`, filled by the loss.
    pub dy: Vec<f32>,
    /// Two `[TILE, max h]` buffers for `∂L/∂z`.
    delta: [Vec<f32>; 2],
}

impl Tape {
    fn fit(&mut self, net: &Net<'_>) {
        let hidden = &net.layers[..net.layers.len() - 1];
        let ok = self.z.len() == hidden.len()
            && self.z.iter().zip(hidden).all(|(z, ly)| z.len() == TILE * ly.out)
            && self.y.len() == TILE * net.out_dim();
        if ok {
            return;
        }
        self.z = hidden.iter().map(|ly| vec![0.0; TILE * ly.out]).collect();
        self.d = self.z.clone();
        self.y = vec![0.0; TILE * net.out_dim()];
        self.dy = self.y.clone();
        let widest = hidden.iter().map(|ly| ly.out).max().unwrap_or(0);
        self.delta = [vec![0.0; TILE * widest], vec![0.0; TILE * widest]];
    }
}
