//! Inference: versioned policy-weight snapshots and the batched policy forward pass.

use rand::Rng;
use rand_distr::StandardNormal;

use super::codec::{Reader, Writer};
use super::config::Activation;
use super::error::PpoError;
use super::kernels::Isa;
use super::mlp::Net;
use super::network::{NetShape, gaussian_log_prob};
use super::reduce::for_each_tile;
use super::normalizer::RunningMeanStd;

/// Magic bytes of an encoded [`PolicyWeights`].
pub const WEIGHTS_MAGIC: [u8; 8] = *b"CNAVPW\0\0";
/// Encoding version of [`PolicyWeights::to_bytes`].
pub const WEIGHTS_FORMAT_VERSION: u32 = 1;

/// Everything a [`Policy`] needs to act: a plain snapshot the learner publishes
/// after each update (the actor runtime broadcasts [`PolicyWeights::to_bytes`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyWeights {
    /// Policy version: number of PPO updates that produced these weights.
    pub version: u64,
    /// Network architecture.
    pub shape: NetShape,
    /// Flat parameters in [`NetShape::param_specs`] order, `[num_params]`.
    pub params: Vec<f32>,
    /// Whether observations are normalised by `obs_rms`.
    pub normalize_input: bool,
    /// Clip of normalised observations, `x̂ ∈ [−obs_clip, obs_clip]`.
    pub obs_clip: f32,
    /// Observation statistics, `[obs_dim]`.
    pub obs_rms: RunningMeanStd,
    /// Whether the value head predicts normalised returns (denormalised by `value_rms`).
    pub normalize_value: bool,
    /// Return statistics, `[1]`.
    pub value_rms: RunningMeanStd,
}

impl PolicyWeights {
    /// Checks that `params` and the normaliser dimensions fit `shape`.
    pub fn check(&self) -> Result<(), PpoError> {
        let n = self.shape.num_params();
        if self.params.len() != n {
            return Err(PpoError::shape("policy weights: params", n, self.params.len()));
        }
        if self.shape.obs_dim == 0 || self.shape.act_dim == 0 {
            return Err(PpoError::ZeroDimension { what: "policy weights: obs_dim/act_dim" });
        }
        if self.obs_rms.dim() != self.shape.obs_dim {
            return Err(PpoError::shape("policy weights: obs_rms dim", self.shape.obs_dim, self.obs_rms.dim()));
        }
        if self.value_rms.dim() != 1 {
            return Err(PpoError::shape("policy weights: value_rms dim", 1, self.value_rms.dim()));
        }
        Ok(())
    }

    /// `[log σ_i]`, the state-independent log-std, `[act_dim]`.
    pub fn log_std(&self) -> &[f32] {
        &self.params[self.shape.log_std_offset()..]
    }

    /// Little-endian encoding: magic, format version, then every field; floats
    /// are raw IEEE-754 bits, so decoding is lossless.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::default();
        w.buf.extend_from_slice(&WEIGHTS_MAGIC);
        w.u32(WEIGHTS_FORMAT_VERSION);
        self.encode(&mut w);
        w.buf
    }

    /// Inverse of [`PolicyWeights::to_bytes`]; rejects other magic/versions and truncated input.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, PpoError> {
        if bytes.len() < 12 || bytes[..8] != WEIGHTS_MAGIC {
            return Err(PpoError::Decode("not a policy-weight snapshot (bad magic)".into()));
        }
        let mut r = Reader::new(&bytes[8..]);
        let version = r.u32("format version").map_err(|e| PpoError::Decode(e.0))?;
        if version != WEIGHTS_FORMAT_VERSION {
            return Err(PpoError::Decode(format!(
                "format version {version}, this build reads {WEIGHTS_FORMAT_VERSION}"
            )));
        }
        let w = Self::decode(&mut r).map_err(|e| PpoError::Decode(e.0))?;
        if r.remaining() != 0 {
            return Err(PpoError::Decode(format!("{} trailing bytes", r.remaining())));
        }
        w.check()?;
        Ok(w)
    }

    pub(crate) fn encode(&self, w: &mut Writer) {
        w.u64(self.version);
        encode_shape(&self.shape, w);
        w.f32s(&self.params);
        w.u8(self.normalize_input as u8);
        w.f32(self.obs_clip);
        encode_rms(&self.obs_rms, w);
        w.u8(self.normalize_value as u8);
        encode_rms(&self.value_rms, w);
    }

    pub(crate) fn decode(r: &mut Reader<'_>) -> Result<Self, super::codec::DecodeError> {
        Ok(Self {
            version: r.u64("version")?,
            shape: decode_shape(r)?,
            params: r.f32s("params")?,
            normalize_input: r.u8("normalize_input")? != 0,
            obs_clip: r.f32("obs_clip")?,
            obs_rms: decode_rms(r, "obs_rms")?,
            normalize_value: r.u8("normalize_value")? != 0,
            value_rms: decode_rms(r, "value_rms")?,
        })
    }
}

pub(crate) fn encode_shape(s: &NetShape, w: &mut Writer) {
    w.u64(s.obs_dim as u64);
    w.u64(s.act_dim as u64);
    w.u64(s.hidden.len() as u64);
    for &h in &s.hidden {
        w.u64(h as u64);
    }
    w.u32(s.activation.code());
    w.u8(s.d2rl as u8);
}

pub(crate) fn decode_shape(r: &mut Reader<'_>) -> Result<NetShape, super::codec::DecodeError> {
    use super::codec::DecodeError;
    let obs_dim = r.u64("obs_dim")? as usize;
    let act_dim = r.u64("act_dim")? as usize;
    let n = r.u64("hidden layers")?;
    if n > 64 {
        return Err(DecodeError(format!("{n} hidden layers")));
    }
    let hidden = (0..n).map(|_| r.u64("hidden width").map(|h| h as usize)).collect::<Result<Vec<_>, _>>()?;
    if obs_dim > 1 << 20 || act_dim > 1 << 20 || hidden.iter().any(|&h| h > 1 << 20) {
        return Err(DecodeError("implausible network dimensions".into()));
    }
    let code = r.u32("activation")?;
    let activation = Activation::from_code(code).ok_or_else(|| DecodeError(format!("unknown activation code {code}")))?;
    let d2rl = r.u8("d2rl")? != 0;
    Ok(NetShape { obs_dim, act_dim, hidden, activation, d2rl })
}

pub(crate) fn encode_rms(rms: &RunningMeanStd, w: &mut Writer) {
    w.f64s(&rms.mean);
    w.f64s(&rms.var);
    w.f64(rms.count);
}

pub(crate) fn decode_rms(r: &mut Reader<'_>, what: &str) -> Result<RunningMeanStd, super::codec::DecodeError> {
    let mean = r.f64s(&format!("{what}.mean"))?;
    let var = r.f64s(&format!("{what}.var"))?;
    let count = r.f64(&format!("{what}.count"))?;
    if mean.len() != var.len() {
        return Err(super::codec::DecodeError(format!("{what}: mean has {} entries, var {}", mean.len(), var.len())));
    }
    Ok(RunningMeanStd { mean, var, count })
}

/// Outputs of one batched policy step over `n` envs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ActOut {
    /// Actions `[n, act_dim]`: unclipped Gaussian samples (or the mean, deterministic);
    /// clip to `[−1, 1]` only when applying them to the env.
    pub actions: Vec<f32>,
    /// `log π(a | s)` of `actions`, `[n]`.
    pub log_probs: Vec<f32>,
    /// Value estimates in return units (denormalised), `[n]`.
    pub values: Vec<f32>,
    /// Gaussian means `μ(s)`, `[n, act_dim]`.
    pub mus: Vec<f32>,
    /// State-independent `log σ`, `[act_dim]`.
    pub log_std: Vec<f32>,
}

/// Rows from which [`Policy`] runs its forward pass on several threads.
pub(crate) const PARALLEL_ROWS: usize = 1024;

/// The policy for acting: normalise, one forward pass for all envs, sample.
///
/// `x̂ = clip((x − μ_obs)/√(σ²_obs + ε), ±obs_clip)`; `[μ | v̂] = net(x̂)`;
/// `a = μ + σ·ξ, ξ ~ N(0, I)`; `V = μ_ret + v̂·√(σ²_ret + ε)`.
///
/// Invariant: each row's outputs depend only on that row's observation (and the
/// weights), never on the other rows of the batch or on the thread count
/// ([`super::mlp`]); the actor runtime's layout-independence relies on it.
#[derive(Debug)]
pub struct Policy {
    weights: PolicyWeights,
    isa: Isa,
    obs_shift: Vec<f32>,
    obs_scale: Vec<f32>,
    x: Vec<f32>,
    y: Vec<f32>,
}

impl Policy {
    /// A policy acting with `weights` on the CPU.
    pub fn new(weights: PolicyWeights) -> Result<Self, PpoError> {
        weights.check()?;
        let (obs_shift, obs_scale) = weights.obs_rms.affine();
        Ok(Self { weights, isa: Isa::detect(), obs_shift, obs_scale, x: Vec::new(), y: Vec::new() })
    }

    /// Replaces the weights with a newer snapshot of the same architecture.
    pub fn load(&mut self, weights: &PolicyWeights) -> Result<(), PpoError> {
        weights.check()?;
        if weights.shape != self.weights.shape {
            return Err(PpoError::shape(
                "policy weights: network shape",
                format!("{:?}", self.weights.shape),
                format!("{:?}", weights.shape),
            ));
        }
        (self.obs_shift, self.obs_scale) = weights.obs_rms.affine();
        self.weights = weights.clone();
        Ok(())
    }

    /// The weights in use.
    pub fn weights(&self) -> &PolicyWeights {
        &self.weights
    }

    /// Version of the weights in use.
    pub fn version(&self) -> u64 {
        self.weights.version
    }

    /// Network architecture.
    pub fn shape(&self) -> &NetShape {
        &self.weights.shape
    }

    /// Stochastic step for a batch: `obs: [n, obs_dim]` → `out` (resized to `n`).
    pub fn act(&mut self, obs: &[f32], rng: &mut impl Rng, out: &mut ActOut) -> Result<(), PpoError> {
        self.run(obs, out)?;
        let a = self.weights.shape.act_dim;
        let log_std = &out.log_std;
        let std: Vec<f32> = log_std.iter().map(|l| l.exp()).collect();
        for (e, lp) in out.log_probs.iter_mut().enumerate() {
            let mu = &out.mus[e * a..(e + 1) * a];
            let act = &mut out.actions[e * a..(e + 1) * a];
            for i in 0..a {
                let xi: f32 = rng.sample(StandardNormal);
                act[i] = mu[i] + std[i] * xi;
            }
            *lp = gaussian_log_prob(act, mu, log_std);
        }
        Ok(())
    }

    /// Deterministic step: `a = μ(s)` (log-probs are those of the mean).
    pub fn act_deterministic(&mut self, obs: &[f32], out: &mut ActOut) -> Result<(), PpoError> {
        self.run(obs, out)?;
        out.actions.copy_from_slice(&out.mus);
        let a = self.weights.shape.act_dim;
        for (e, lp) in out.log_probs.iter_mut().enumerate() {
            *lp = gaussian_log_prob(&out.mus[e * a..(e + 1) * a], &out.mus[e * a..(e + 1) * a], &out.log_std);
        }
        Ok(())
    }

    /// Value estimates in return units for `obs: [n, obs_dim]`, `[n]` — e.g. of the final
    /// observations of truncated episodes (the GAE bootstrap).
    pub fn values(&mut self, obs: &[f32]) -> Result<Vec<f32>, PpoError> {
        let mut out = ActOut::default();
        self.run(obs, &mut out)?;
        Ok(out.values)
    }

    /// Normalise, forward, split `[μ | v̂]`, denormalise `v̂`.
    fn run(&mut self, obs: &[f32], out: &mut ActOut) -> Result<(), PpoError> {
        let w = &self.weights;
        let (o, a) = (w.shape.obs_dim, w.shape.act_dim);
        if !obs.len().is_multiple_of(o) {
            return Err(PpoError::shape("policy observations", format!("[n, {o}]"), format!("{} values", obs.len())));
        }
        let n = obs.len() / o;
        self.x.clear();
        self.x.extend_from_slice(obs);
        if w.normalize_input {
            for row in self.x.chunks_exact_mut(o) {
                for ((v, &shift), &scale) in row.iter_mut().zip(&self.obs_shift).zip(&self.obs_scale) {
                    *v = ((*v - shift) * scale).clamp(-w.obs_clip, w.obs_clip);
                }
            }
        }
        out.actions.resize(n * a, 0.0);
        out.log_probs.resize(n, 0.0);
        out.values.resize(n, 0.0);
        out.mus.resize(n * a, 0.0);
        out.log_std.clear();
        out.log_std.extend_from_slice(w.log_std());
        if n == 0 {
            return Ok(());
        }
        let net = Net::new(self.isa, &w.shape, &w.params);
        let width = a + 1;
        self.y.resize(n * width, 0.0);
        let x = &self.x;
        for_each_tile(n, width, &mut self.y, PARALLEL_ROWS, &|start, t, tape, rows| {
            net.forward(&x[start * o..(start + t) * o], t, tape);
            rows.copy_from_slice(&tape.y[..t * width]);
        });
        let y = &self.y;
        for e in 0..n {
            let row = &y[e * (a + 1)..(e + 1) * (a + 1)];
            out.mus[e * a..(e + 1) * a].copy_from_slice(&row[..a]);
            out.values[e] = if w.normalize_value { w.value_rms.denormalize_scalar(0, row[a]) } else { row[a] };
        }
        Ok(())
    }
}
