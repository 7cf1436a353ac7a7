//! CDEB and the DPT decoder (`cdeb.*`, `depth_head.*`) on NHWC maps.
//!
//! 1. CDEB on each tapped map: `x ← x + u ⊙ σ(W₂·ReLU(W₁·mean(u)))`, `u = PW(DW(x))`.
//! 2. Reassemble: 1 × 1 projections, then ×4 / ×2 transposed convs, identity,
//!    and a 3 × 3 stride-2 conv; `layer{1..4}_rn` 3 × 3 convs to `F` channels.
//! 3. Fusion, deepest first: `o = path (+ rcu₁(skip))`, `o = rcu₂(o)`, bilinear
//!    (align corners) to the next size, 1 × 1 `out_conv`;
//!    `rcu(x) = x + conv₂(ReLU(conv₁(ReLU(x))))`.
//! 4. Head: 3 × 3 conv to `F/2`, bilinear (align corners) to the head size,
//!    3 × 3 conv + ReLU, 1 × 1 conv + ReLU → `[b, H, W]`.

use super::gemm::{Act, GemmScratch};
use super::layers::{Conv, ConvScratch, Dense, Pack, UpConv, tensor};
use super::ops::{self, bilinear_taps};
use crate::depth::config::DepthModelConfig;
use crate::depth::error::DepthError;
use crate::depth::weights::Tensors;

#[derive(Debug, Clone)]
struct Cdeb {
    dw_w: Vec<f32>,
    dw_b: Vec<f32>,
    pw: Conv,
    fc1: Dense,
    fc2: Dense,
}

#[derive(Debug, Clone)]
struct Rcu {
    conv1: Conv,
    conv2: Conv,
}

#[derive(Debug, Clone)]
struct Fusion {
    out_conv: Conv,
    rcu1: Rcu,
    rcu2: Rcu,
}

/// The decoder's weights.
#[derive(Debug, Clone)]
pub struct Decoder {
    d: usize,
    cdeb: Vec<Cdeb>,
    projects: Vec<Conv>,
    up4: UpConv,
    up2: UpConv,
    down2: Conv,
    rn: Vec<Conv>,
    refine: Vec<Fusion>,
    output_conv1: Conv,
    output_conv2_0: Conv,
    /// `output_conv2.2`, 1 × 1 to one channel: weights `[head_hidden]`, bias.
    output_conv2_2: (Vec<f32>, f32),
}

/// An NHWC map of the batch: `[b, h, w, c]` (in a buffer that only grows).
#[derive(Debug, Default)]
struct Map {
    buf: Vec<f32>,
    len: usize,
    h: usize,
    w: usize,
    c: usize,
}

impl Map {
    fn shape(&mut self, b: usize, h: usize, w: usize, c: usize) {
        self.len = b * h * w * c;
        super::ops::grow(&mut self.buf, self.len);
        (self.h, self.w, self.c) = (h, w, c);
    }

    fn data(&self) -> &[f32] {
        &self.buf[..self.len]
    }

    fn data_mut(&mut self) -> &mut [f32] {
        &mut self.buf[..self.len]
    }
}

/// Buffers of [`Decoder::forward`].
#[derive(Debug, Default)]
pub struct DecoderScratch {
    u1: Vec<f32>,
    u: Vec<f32>,
    pooled: Vec<f32>,
    gate: Vec<f32>,
    ch: Vec<f32>,
    dw_t: Vec<f32>,
    proj: Map,
    lay: [Map; 4],
    rn: [Map; 4],
    path: Map,
    o: Map,
    o2: Map,
    t: Map,
    up: Map,
    tmp: Vec<f32>,
    conv: ConvScratch,
    gemm: GemmScratch,
}

impl Decoder {
    /// The decoder of `cfg`.
    pub fn load(t: &Tensors, cfg: &DepthModelConfig, p: Pack) -> Result<Self, DepthError> {
        let (d, f, c) = (cfg.embed_dim, cfg.features, cfg.out_channels);
        let cdeb = if cfg.cdeb {
            let hid = cfg.cdeb_hidden();
            (0..4)
                .map(|j| {
                    let pre = format!("cdeb.{j}");
                    Ok(Cdeb {
                        dw_w: tensor(t, &format!("{pre}.dw.weight"), &[d, 1, 3, 3])?.to_vec(),
                        dw_b: tensor(t, &format!("{pre}.dw.bias"), &[d])?.to_vec(),
                        pw: Conv::load(t, &format!("{pre}.pw"), d, d, 1, 1, 0, true, p)?,
                        fc1: Dense::load(t, &format!("{pre}.ca_fc1"), hid, d, p)?,
                        fc2: Dense::load(t, &format!("{pre}.ca_fc2"), d, hid, p)?,
                    })
                })
                .collect::<Result<Vec<_>, DepthError>>()?
        } else {
            Vec::new()
        };
        let h = "depth_head";
        let conv = |key: &str, o, i, k, s, pad, bias| Conv::load(t, &format!("{h}.{key}"), o, i, k, s, pad, bias, p);
        let rcu = |key: &str| -> Result<Rcu, DepthError> {
            Ok(Rcu { conv1: conv(&format!("{key}.conv1"), f, f, 3, 1, 1, true)?, conv2: conv(&format!("{key}.conv2"), f, f, 3, 1, 1, true)? })
        };
        let fusion = |j: usize| -> Result<Fusion, DepthError> {
            let pre = format!("scratch.refinenet{j}");
            Ok(Fusion {
                out_conv: conv(&format!("{pre}.out_conv"), f, f, 1, 1, 0, true)?,
                rcu1: rcu(&format!("{pre}.resConfUnit1"))?,
                rcu2: rcu(&format!("{pre}.resConfUnit2"))?,
            })
        };
        Ok(Self {
            d,
            cdeb,
            projects: (0..4).map(|j| conv(&format!("projects.{j}"), c[j], d, 1, 1, 0, true)).collect::<Result<_, _>>()?,
            up4: UpConv::load(t, &format!("{h}.resize_layers.0"), c[0], c[0], 4, p)?,
            up2: UpConv::load(t, &format!("{h}.resize_layers.1"), c[1], c[1], 2, p)?,
            down2: conv("resize_layers.3", c[3], c[3], 3, 2, 1, true)?,
            rn: (0..4).map(|j| conv(&format!("scratch.layer{}_rn", j + 1), f, c[j], 3, 1, 1, false)).collect::<Result<_, _>>()?,
            refine: (1..=4).map(fusion).collect::<Result<_, _>>()?,
            output_conv1: conv("scratch.output_conv1", f / 2, f, 3, 1, 1, true)?,
            output_conv2_0: conv("scratch.output_conv2.0", cfg.head_hidden, f / 2, 3, 1, 1, true)?,
            output_conv2_2: (
                tensor(t, &format!("{h}.scratch.output_conv2.2.weight"), &[1, cfg.head_hidden, 1, 1])?.to_vec(),
                tensor(t, &format!("{h}.scratch.output_conv2.2.bias"), &[1])?[0],
            ),
        })
    }

    /// `feats[j] [b, h, w, D]` (modified in place by CDEB) → relative depth
    /// `out [b, head, head]` (≥ 0), the head run at `head × head`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(&self, isa: super::Isa, mut feats: [&mut [f32]; 4], b: usize, h: usize, w: usize, head: (usize, usize), out: &mut Vec<f32>, s: &mut DecoderScratch, times: &mut super::StageTimes) {
        let mut clock = std::time::Instant::now();
        let mut lap = |acc: &mut f64| {
            let now = std::time::Instant::now();
            *acc += (now - clock).as_secs_f64();
            clock = now;
        };
        let d = self.d;
        let hw = h * w;
        // 1. CDEB.
        for (x, c) in feats.iter_mut().zip(&self.cdeb) {
            s.u1.resize(b * hw * d, 0.0);
            s.u.resize(b * hw * d, 0.0);
            ops::depthwise3x3(isa, x, b, h, w, d, &c.dw_w, &c.dw_b, &mut s.u1, &mut s.dw_t);
            c.pw.forward(isa, &s.u1, b, h, w, false, Act::Identity, false, &mut s.u, &mut s.conv);
            s.pooled.resize(b * d, 0.0);
            ops::channel_mean(isa, &s.u, b, hw, d, &mut s.pooled);
            let hid = c.fc1.out();
            s.ch.resize(b * hid, 0.0);
            s.gate.resize(b * d, 0.0);
            c.fc1.forward(isa, b, &s.pooled, d, &mut s.ch, hid, Act::Relu, None, false, &mut s.gemm);
            c.fc2.forward(isa, b, &s.ch, hid, &mut s.gate, d, Act::Identity, None, false, &mut s.gemm);
            ops::sigmoid_in_place(isa, &mut s.gate);
            ops::add_gated(isa, x, &s.u, &s.gate, b, hw, d);
        }
        lap(&mut times.dec_cdeb);
        // 2. Reassemble.
        for j in 0..4 {
            let pj = &self.projects[j];
            s.proj.shape(b, h, w, pj.cout);
            pj.forward(isa, feats[j], b, h, w, false, Act::Identity, false, s.proj.data_mut(), &mut s.conv);
            let lay = &mut s.lay[j];
            match j {
                0 => {
                    lay.shape(b, 4 * h, 4 * w, pj.cout);
                    self.up4.forward(isa, s.proj.data(), b, h, w, lay.data_mut(), &mut s.tmp, &mut s.gemm);
                }
                1 => {
                    lay.shape(b, 2 * h, 2 * w, pj.cout);
                    self.up2.forward(isa, s.proj.data(), b, h, w, lay.data_mut(), &mut s.tmp, &mut s.gemm);
                }
                2 => {
                    lay.shape(b, h, w, pj.cout);
                    lay.data_mut().copy_from_slice(s.proj.data());
                }
                _ => {
                    let (oh, ow) = self.down2.out_size(h, w);
                    lay.shape(b, oh, ow, pj.cout);
                    self.down2.forward(isa, s.proj.data(), b, h, w, false, Act::Identity, false, lay.data_mut(), &mut s.conv);
                }
            }
            let rn = &self.rn[j];
            let (lh, lw) = (lay.h, lay.w);
            s.rn[j].shape(b, lh, lw, rn.cout);
            rn.forward(isa, s.lay[j].data(), b, lh, lw, false, Act::Identity, false, s.rn[j].data_mut(), &mut s.conv);
        }
        lap(&mut times.dec_reassemble);
        // 3. Fusion, deepest first: refinenet4 (no skip) … refinenet1 (×2).
        let [rn1, rn2, rn3, rn4] = &mut s.rn;
        let path = &mut s.path;
        path.shape(b, rn4.h, rn4.w, rn4.c);
        path.data_mut().copy_from_slice(rn4.data());
        let targets = [(rn3.h, rn3.w), (rn2.h, rn2.w), (rn1.h, rn1.w), (2 * rn1.h, 2 * rn1.w)];
        let skips: [Option<&Map>; 4] = [None, Some(rn3), Some(rn2), Some(rn1)];
        for (step, (skip, size)) in skips.into_iter().zip(targets).enumerate() {
            let fb = &self.refine[3 - step];
            let (ph, pw, c) = (path.h, path.w, path.c);
            s.o.shape(b, ph, pw, c);
            match skip {
                Some(sk) => {
                    ops::add(isa, path.data(), sk.data(), s.o.data_mut());
                    rcu_into(isa, &fb.rcu1, sk.data(), b, ph, pw, s.o.data_mut(), &mut s.t, &mut s.conv);
                }
                None => s.o.data_mut().copy_from_slice(path.data()),
            }
            s.o2.shape(b, ph, pw, c);
            s.o2.data_mut().copy_from_slice(s.o.data());
            rcu_into(isa, &fb.rcu2, s.o.data(), b, ph, pw, s.o2.data_mut(), &mut s.t, &mut s.conv);
            let (th, tw) = size;
            s.up.shape(b, th, tw, c);
            resize_ac(isa, &s.o2, b, th, tw, s.up.data_mut());
            path.shape(b, th, tw, c);
            fb.out_conv.forward(isa, s.up.data(), b, th, tw, false, Act::Identity, false, path.data_mut(), &mut s.conv);
        }
        lap(&mut times.dec_fusion);
        // 4. Head.
        let (ph, pw) = (path.h, path.w);
        let c1 = self.output_conv1.cout;
        s.o.shape(b, ph, pw, c1);
        self.output_conv1.forward(isa, path.data(), b, ph, pw, false, Act::Identity, false, s.o.data_mut(), &mut s.conv);
        let (hh, hw2) = head;
        s.up.shape(b, hh, hw2, c1);
        resize_ac(isa, &s.o, b, hh, hw2, s.up.data_mut());
        let c2 = self.output_conv2_0.cout;
        s.o2.shape(b, hh, hw2, c2);
        self.output_conv2_0.forward(isa, s.up.data(), b, hh, hw2, false, Act::Relu, false, s.o2.data_mut(), &mut s.conv);
        ops::grow(out, b * hh * hw2);
        let (w2, b2) = &self.output_conv2_2;
        ops::project_relu(isa, s.o2.data(), c2, w2, *b2, out);
        lap(&mut times.dec_head);
    }
}

/// `out += conv₂(ReLU(conv₁(ReLU(x))))` (the residual unit with `out`
/// holding `x`, or `x` plus another term, on entry).
#[allow(clippy::too_many_arguments)]
fn rcu_into(isa: super::Isa, r: &Rcu, x: &[f32], b: usize, h: usize, w: usize, out: &mut [f32], t: &mut Map, s: &mut ConvScratch) {
    t.shape(b, h, w, r.conv1.cout);
    r.conv1.forward(isa, x, b, h, w, true, Act::Relu, false, t.data_mut(), s);
    r.conv2.forward(isa, t.data(), b, h, w, false, Act::Identity, true, out, s);
}

/// Bilinear (align corners) resize of `m` to `th × tw`, or a copy at the same size.
fn resize_ac(isa: super::Isa, m: &Map, b: usize, th: usize, tw: usize, out: &mut [f32]) {
    if (m.h, m.w) == (th, tw) {
        out.copy_from_slice(m.data());
        return;
    }
    let (ty, tx) = (bilinear_taps(m.h, th, true), bilinear_taps(m.w, tw, true));
    ops::bilinear(isa, m.data(), b, m.h, m.w, m.c, &ty, &tx, out);
}
