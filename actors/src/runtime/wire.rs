//! Byte layouts of the runtime's messages (little-endian).
//!
//! Frame batches are laid out so an env actor renders straight into the
//! loaned message: a 64-byte header, a slot table, then per slot the RGB8
//! image and the `f32` depth map, each starting on a 64-byte boundary. All
//! other messages are small and encoded with [`colonav::ppo::codec`].

use colonav::nav::{NavTarget, OBS_DIM, TargetSource};
use colonav::perception::Perceived;
use colonav::ppo::codec::{DecodeError, Reader, Writer};

/// `"CNFR"`: a frame batch.
pub const FRAMES_MAGIC: u32 = 0x5246_4e43;
/// `"CNRP"`: a reply to a frame batch or act request.
pub const REPLY_MAGIC: u32 = 0x5052_4e43;
/// Header bytes of frame and reply messages.
pub const HEADER: usize = 64;
/// Bytes per slot-table entry.
const SLOT_ENTRY: usize = 16;
/// Bytes per reply slot.
pub const REPLY_SLOT: usize = 108;
// Reply slot layout: env, kind 0..8; target 8..36; truth 36..64; obs 64..80;
// μ 80..92; log σ 92..104; value 104..108 (written by `write_reply`).
const _: () = assert!(64 + 4 * OBS_DIM == 80 && 80 + 8 * ACT + 4 == REPLY_SLOT, "reply slot layout");
/// Action dimension `(pitch, yaw, axial)`.
pub const ACT: usize = colonav::train::ACT_DIM;

/// `x` rounded up to a multiple of 64.
pub const fn pad64(x: usize) -> usize {
    x.div_ceil(64) * 64
}

/// What a request message carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestKind {
    /// Frames (RGB + depth) to perceive, then act on.
    Frames = 1,
    /// Observations only (perceived before), to act on with newer weights.
    Act = 2,
}

/// What a slot of a request is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlotKind {
    /// The frame of the state an env's step reached (or its current frame).
    Main = 0,
    /// The first frame of the episode that replaced one that just ended.
    Restart = 1,
}

/// Header of a request (frame batch or act request) from an env actor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RequestHeader {
    /// Frames or observations.
    pub kind: RequestKind,
    /// Sending env actor.
    pub actor: u32,
    /// Which of the actor's two env halves (echoed in the reply).
    pub half: u32,
    /// Number of slots.
    pub slots: u32,
    /// Image width (frames only).
    pub width: u32,
    /// Image height (frames only).
    pub height: u32,
    /// The reply must come from policy weights of at least this version.
    pub min_version: u64,
    /// Sender's sequence number (echoed).
    pub seq: u64,
    /// Send time, ns since the Unix epoch (echoed; for latency).
    pub sent_ns: u64,
}

/// A slot-table entry: which env, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SlotEntry {
    /// Global env index.
    pub env: u32,
    /// Main or restart frame.
    pub kind: SlotKind,
}

/// Geometry of a frame batch of `slots` frames of `width × height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameLayout {
    /// Slots.
    pub slots: usize,
    /// Pixels per frame.
    pub pixels: usize,
}

impl FrameLayout {
    /// The layout of `slots` frames of `width × height`.
    pub fn new(slots: usize, width: u32, height: u32) -> Self {
        Self { slots, pixels: width as usize * height as usize }
    }
    /// Offset of the first slot's pixels.
    pub fn data_offset(&self) -> usize {
        HEADER + pad64(self.slots * SLOT_ENTRY)
    }
    /// Bytes of one slot: padded RGB8 then padded `f32` depth.
    pub fn slot_stride(&self) -> usize {
        pad64(3 * self.pixels) + pad64(4 * self.pixels)
    }
    /// Total message bytes.
    pub fn len(&self) -> usize {
        self.data_offset() + self.slots * self.slot_stride()
    }
    /// Byte range of slot `i`'s RGB and depth.
    pub fn ranges(&self, i: usize) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        let base = self.data_offset() + i * self.slot_stride();
        let rgb = base..base + 3 * self.pixels;
        let d0 = base + pad64(3 * self.pixels);
        (rgb, d0..d0 + 4 * self.pixels)
    }
}

/// Bytes of an act request of `slots` observations.
pub fn act_request_len(slots: usize) -> usize {
    HEADER + pad64(slots * SLOT_ENTRY) + slots * OBS_DIM * 4
}

fn put_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}
fn put_u64(b: &mut [u8], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
fn put_f32(b: &mut [u8], at: usize, v: f32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}
fn get_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}
fn get_u64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}
fn get_f32(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

/// Writes a request header and slot table into `buf`.
pub fn write_request_header(buf: &mut [u8], h: &RequestHeader, entries: &[SlotEntry]) {
    put_u32(buf, 0, FRAMES_MAGIC);
    put_u32(buf, 4, h.kind as u32);
    put_u32(buf, 8, h.actor);
    put_u32(buf, 12, h.half);
    put_u32(buf, 16, h.slots);
    put_u32(buf, 20, h.width);
    put_u32(buf, 24, h.height);
    put_u64(buf, 32, h.min_version);
    put_u64(buf, 40, h.seq);
    put_u64(buf, 48, h.sent_ns);
    for (i, e) in entries.iter().enumerate() {
        let at = HEADER + i * SLOT_ENTRY;
        put_u32(buf, at, e.env);
        put_u32(buf, at + 4, e.kind as u32);
    }
}

/// Reads a request's header and slot table, checking that `buf` is as long as they say.
pub fn read_request_header(buf: &[u8]) -> Result<(RequestHeader, Vec<SlotEntry>), DecodeError> {
    if buf.len() < HEADER || get_u32(buf, 0) != FRAMES_MAGIC {
        return Err(DecodeError("request: bad magic or short header".into()));
    }
    let kind = match get_u32(buf, 4) {
        1 => RequestKind::Frames,
        2 => RequestKind::Act,
        k => return Err(DecodeError(format!("request: unknown kind {k}"))),
    };
    let h = RequestHeader {
        kind,
        actor: get_u32(buf, 8),
        half: get_u32(buf, 12),
        slots: get_u32(buf, 16),
        width: get_u32(buf, 20),
        height: get_u32(buf, 24),
        min_version: get_u64(buf, 32),
        seq: get_u64(buf, 40),
        sent_ns: get_u64(buf, 48),
    };
    let n = h.slots as usize;
    let need = match kind {
        RequestKind::Frames => FrameLayout::new(n, h.width, h.height).len(),
        RequestKind::Act => act_request_len(n),
    };
    if buf.len() < need {
        return Err(DecodeError(format!("request: {} bytes, its header needs {need}", buf.len())));
    }
    let entries = (0..n)
        .map(|i| {
            let at = HEADER + i * SLOT_ENTRY;
            let kind = if get_u32(buf, at + 4) == 1 { SlotKind::Restart } else { SlotKind::Main };
            SlotEntry { env: get_u32(buf, at), kind }
        })
        .collect();
    Ok((h, entries))
}

/// Offset of observation `i` of an act request.
pub fn act_obs_offset(slots: usize, i: usize) -> usize {
    HEADER + pad64(slots * SLOT_ENTRY) + i * OBS_DIM * 4
}

/// Writes observation `obs` as slot `i` of an act request of `slots` slots.
pub fn write_act_obs(buf: &mut [u8], slots: usize, i: usize, obs: &[f32; OBS_DIM]) {
    let at = act_obs_offset(slots, i);
    for (k, v) in obs.iter().enumerate() {
        put_f32(buf, at + 4 * k, *v);
    }
}

/// Reads observation `i` of an act request.
pub fn read_act_obs(buf: &[u8], slots: usize, i: usize) -> [f32; OBS_DIM] {
    let at = act_obs_offset(slots, i);
    std::array::from_fn(|k| get_f32(buf, at + 4 * k))
}

/// `TargetSource` as `(code, level)`.
pub fn source_code(s: TargetSource) -> (u32, u32) {
    match s {
        TargetSource::DepthLevel => (0, 0),
        TargetSource::DepthFartherLevel { level } => (1, level as u32),
        TargetSource::DepthConstant => (2, 0),
        TargetSource::DarkLumen => (3, 0),
        TargetSource::DarkUniform => (4, 0),
        TargetSource::NoValidPixels => (5, 0),
    }
}

/// Inverse of [`source_code`]; unknown codes decode as `NoValidPixels`.
pub fn source_from_code(code: u32, level: u32) -> TargetSource {
    match code {
        0 => TargetSource::DepthLevel,
        1 => TargetSource::DepthFartherLevel { level: level as u16 },
        2 => TargetSource::DepthConstant,
        3 => TargetSource::DarkLumen,
        4 => TargetSource::DarkUniform,
        _ => TargetSource::NoValidPixels,
    }
}

/// What the inference actor answers for one slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplySlot {
    /// Global env index.
    pub env: u32,
    /// The slot's kind, echoed.
    pub kind: SlotKind,
    /// Navigation target of the slot's frame and its truth (the target of
    /// the ground-truth depth).
    pub seen: Perceived,
    /// Observation `o` of the frame.
    pub obs: [f32; OBS_DIM],
    /// Gaussian mean `μ(o)`.
    pub mu: [f32; ACT],
    /// State-independent `log σ`.
    pub log_std: [f32; ACT],
    /// Value estimate `V(o)` in return units.
    pub value: f32,
}

/// Header of a reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReplyHeader {
    /// Which half of the env actor's envs.
    pub half: u32,
    /// Slots.
    pub slots: u32,
    /// Version of the weights that computed it.
    pub policy_version: u64,
    /// The request's sequence number.
    pub seq: u64,
    /// The request's send time (ns since the epoch).
    pub request_sent_ns: u64,
    /// Reply send time (ns since the epoch).
    pub sent_ns: u64,
    /// Rows of the policy forward pass this reply was part of.
    pub batch_rows: u32,
    /// Answers an act request (targets and observations are the request's, not new).
    pub act: bool,
}

/// Bytes of a reply of `slots` slots.
pub fn reply_len(slots: usize) -> usize {
    HEADER + slots * REPLY_SLOT
}

/// Writes a reply into `buf` (of [`reply_len`] bytes).
pub fn write_reply(buf: &mut [u8], h: &ReplyHeader, slots: &[ReplySlot]) {
    put_u32(buf, 0, REPLY_MAGIC);
    put_u32(buf, 4, h.half);
    put_u32(buf, 8, h.slots);
    put_u32(buf, 12, h.batch_rows);
    put_u64(buf, 16, h.policy_version);
    put_u64(buf, 24, h.seq);
    put_u64(buf, 32, h.request_sent_ns);
    put_u64(buf, 40, h.sent_ns);
    put_u32(buf, 48, h.act as u32);
    for (i, s) in slots.iter().enumerate() {
        let at = HEADER + i * REPLY_SLOT;
        put_u32(buf, at, s.env);
        put_u32(buf, at + 4, s.kind as u32);
        put_target(buf, at + 8, &s.seen.target);
        put_target(buf, at + 36, &s.seen.truth);
        for k in 0..OBS_DIM {
            put_f32(buf, at + 64 + 4 * k, s.obs[k]);
        }
        for k in 0..ACT {
            put_f32(buf, at + 80 + 4 * k, s.mu[k]);
            put_f32(buf, at + 92 + 4 * k, s.log_std[k]);
        }
        put_f32(buf, at + 104, s.value);
    }
}

/// Reads a reply.
pub fn read_reply(buf: &[u8]) -> Result<(ReplyHeader, Vec<ReplySlot>), DecodeError> {
    if buf.len() < HEADER || get_u32(buf, 0) != REPLY_MAGIC {
        return Err(DecodeError("reply: bad magic or short header".into()));
    }
    let h = ReplyHeader {
        half: get_u32(buf, 4),
        slots: get_u32(buf, 8),
        batch_rows: get_u32(buf, 12),
        policy_version: get_u64(buf, 16),
        seq: get_u64(buf, 24),
        request_sent_ns: get_u64(buf, 32),
        sent_ns: get_u64(buf, 40),
        act: get_u32(buf, 48) != 0,
    };
    let n = h.slots as usize;
    if buf.len() < reply_len(n) {
        return Err(DecodeError(format!("reply: {} bytes for {n} slots", buf.len())));
    }
    let slots = (0..n)
        .map(|i| {
            let at = HEADER + i * REPLY_SLOT;
            ReplySlot {
                env: get_u32(buf, at),
                kind: if get_u32(buf, at + 4) == 1 { SlotKind::Restart } else { SlotKind::Main },
                seen: Perceived { target: get_target(buf, at + 8), truth: get_target(buf, at + 36) },
                obs: std::array::from_fn(|k| get_f32(buf, at + 64 + 4 * k)),
                mu: std::array::from_fn(|k| get_f32(buf, at + 80 + 4 * k)),
                log_std: std::array::from_fn(|k| get_f32(buf, at + 92 + 4 * k)),
                value: get_f32(buf, at + 104),
            }
        })
        .collect();
    Ok((h, slots))
}

/// Writes a navigation target as 7 little-endian words (28 bytes) at `at`.
fn put_target(buf: &mut [u8], at: usize, t: &NavTarget) {
    let (code, level) = source_code(t.source);
    put_f32(buf, at, t.x);
    put_f32(buf, at + 4, t.y);
    put_u32(buf, at + 8, t.width);
    put_u32(buf, at + 12, t.height);
    put_u32(buf, at + 16, code);
    put_u32(buf, at + 20, level);
    put_u32(buf, at + 24, t.invalid_pixels);
}

/// Reads what [`put_target`] wrote.
fn get_target(buf: &[u8], at: usize) -> NavTarget {
    NavTarget {
        x: get_f32(buf, at),
        y: get_f32(buf, at + 4),
        width: get_u32(buf, at + 8),
        height: get_u32(buf, at + 12),
        source: source_from_code(get_u32(buf, at + 16), get_u32(buf, at + 20)),
        invalid_pixels: get_u32(buf, at + 24),
    }
}

/// A finished episode's summary, as env actors report it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeSummary {
    /// Global env index.
    pub env: u32,
    /// Undiscounted return.
    pub episode_return: f64,
    /// Steps.
    pub length: u32,
    /// Reached the end.
    pub success: bool,
    /// Centerline progress at the end, fraction of `L_c`.
    pub progress: f64,
}

/// A rollout fragment: `horizon` transitions of each of an env actor's `n_envs`
/// envs, step-major (`[t][e]`), plus what the learner needs to finish GAE.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Fragment {
    /// Sending env actor.
    pub actor: u32,
    /// Global index of its first env.
    pub first_env: u32,
    /// Envs.
    pub n_envs: u32,
    /// Steps per env.
    pub horizon: u32,
    /// Rollout index (0-based; the learner's update `rollout + 1` consumes it).
    pub rollout: u64,
    /// When the env actor sent it (ns since the Unix epoch; fragment latency in `colonav bench`).
    pub sent_ns: u64,
    /// `o_t`, `[H·M·OBS_DIM]`.
    pub obs: Vec<f32>,
    /// Sampled (unclipped) actions, `[H·M·ACT]`.
    pub actions: Vec<f32>,
    /// `log π(a_t | o_t)` of the acting policy, `[H·M]`.
    pub log_probs: Vec<f32>,
    /// `V(o_t)` of the acting policy, `[H·M]`.
    pub values: Vec<f32>,
    /// Gaussian means `μ(o_t)` of the acting policy, `[H·M·ACT]`.
    pub mus: Vec<f32>,
    /// `log σ` of the acting policy, `[H·M·ACT]`.
    pub log_stds: Vec<f32>,
    /// `r_t`, `[H·M]`.
    pub rewards: Vec<f32>,
    /// Episode ended by a terminal condition at `t`, `[H·M]`.
    pub terminated: Vec<bool>,
    /// Episode cut by the step limit at `t`, `[H·M]`.
    pub truncated: Vec<bool>,
    /// `V(o_final)` for truncated steps (0 elsewhere), `[H·M]`.
    pub bootstrap: Vec<f32>,
    /// `o_H`, the observation after the last step, `[M·OBS_DIM]`.
    pub last_obs: Vec<f32>,
    /// `V(o_H)` under the acting policy, `[M]`.
    pub last_values: Vec<f32>,
    /// Episodes finished during the fragment.
    pub episodes: Vec<EpisodeSummary>,
    /// Largest policy lag of any action in the fragment (updates).
    pub max_lag: u64,
    /// Env states at the fragment's end (JSON), when a checkpoint needs them.
    pub states: Option<Vec<u8>>,
}

const FRAGMENT_MAGIC: u32 = 0x4752_4e43; // "CNRG"

impl Fragment {
    /// Encodes the fragment.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::default();
        w.u32(FRAGMENT_MAGIC);
        w.u32(self.actor);
        w.u32(self.first_env);
        w.u32(self.n_envs);
        w.u32(self.horizon);
        w.u64(self.rollout);
        w.u64(self.sent_ns);
        w.f32s(&self.obs);
        w.f32s(&self.actions);
        w.f32s(&self.log_probs);
        w.f32s(&self.values);
        w.f32s(&self.mus);
        w.f32s(&self.log_stds);
        w.f32s(&self.rewards);
        w.bytes(&self.terminated.iter().map(|&b| b as u8).collect::<Vec<_>>());
        w.bytes(&self.truncated.iter().map(|&b| b as u8).collect::<Vec<_>>());
        w.f32s(&self.bootstrap);
        w.f32s(&self.last_obs);
        w.f32s(&self.last_values);
        w.u32(self.episodes.len() as u32);
        for e in &self.episodes {
            w.u32(e.env);
            w.f64(e.episode_return);
            w.u32(e.length);
            w.u8(e.success as u8);
            w.f64(e.progress);
        }
        w.u64(self.max_lag);
        match &self.states {
            Some(s) => {
                w.u8(1);
                w.bytes(s);
            }
            None => w.u8(0),
        }
        w.buf
    }

    /// Decodes and checks the array lengths against `n_envs × horizon`.
    pub fn from_bytes(buf: &[u8]) -> Result<Self, DecodeError> {
        let mut r = Reader::new(buf);
        if r.u32("magic")? != FRAGMENT_MAGIC {
            return Err(DecodeError("fragment: bad magic".into()));
        }
        let mut f = Fragment {
            actor: r.u32("actor")?,
            first_env: r.u32("first_env")?,
            n_envs: r.u32("n_envs")?,
            horizon: r.u32("horizon")?,
            rollout: r.u64("rollout")?,
            sent_ns: r.u64("sent_ns")?,
            ..Default::default()
        };
        f.obs = r.f32s("obs")?;
        f.actions = r.f32s("actions")?;
        f.log_probs = r.f32s("log_probs")?;
        f.values = r.f32s("values")?;
        f.mus = r.f32s("mus")?;
        f.log_stds = r.f32s("log_stds")?;
        f.rewards = r.f32s("rewards")?;
        f.terminated = r.bytes("terminated")?.iter().map(|&b| b != 0).collect();
        f.truncated = r.bytes("truncated")?.iter().map(|&b| b != 0).collect();
        f.bootstrap = r.f32s("bootstrap")?;
        f.last_obs = r.f32s("last_obs")?;
        f.last_values = r.f32s("last_values")?;
        let n = r.u32("episodes")?;
        for _ in 0..n {
            f.episodes.push(EpisodeSummary {
                env: r.u32("episode.env")?,
                episode_return: r.f64("episode.return")?,
                length: r.u32("episode.length")?,
                success: r.u8("episode.success")? != 0,
                progress: r.f64("episode.progress")?,
            });
        }
        f.max_lag = r.u64("max_lag")?;
        if r.u8("has_states")? != 0 {
            f.states = Some(r.bytes("states")?.to_vec());
        }
        let (m, h) = (f.n_envs as usize, f.horizon as usize);
        let checks = [
            ("obs", f.obs.len(), h * m * OBS_DIM),
            ("actions", f.actions.len(), h * m * ACT),
            ("log_probs", f.log_probs.len(), h * m),
            ("values", f.values.len(), h * m),
            ("mus", f.mus.len(), h * m * ACT),
            ("log_stds", f.log_stds.len(), h * m * ACT),
            ("rewards", f.rewards.len(), h * m),
            ("terminated", f.terminated.len(), h * m),
            ("truncated", f.truncated.len(), h * m),
            ("bootstrap", f.bootstrap.len(), h * m),
            ("last_obs", f.last_obs.len(), m * OBS_DIM),
            ("last_values", f.last_values.len(), m),
        ];
        for (what, got, want) in checks {
            if got != want {
                return Err(DecodeError(format!("fragment: {what} has {got} values, expected {want}")));
            }
        }
        Ok(f)
    }
}

/// Control messages to every actor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// Finish now (the learner has written its final checkpoint).
    Stop,
    /// Ctrl-C: env actors attach their states to every following fragment; the
    /// learner checkpoints at the first complete rollout with states, then stops the run.
    Drain,
    /// Write a checkpoint at the next complete rollout with states; keep going.
    CheckpointNow,
}

impl Control {
    /// One byte on the wire.
    pub fn to_byte(self) -> u8 {
        match self {
            Control::Stop => 1,
            Control::Drain => 2,
            Control::CheckpointNow => 3,
        }
    }
    /// Inverse of [`Control::to_byte`].
    pub fn from_bytes(b: &[u8]) -> Option<Self> {
        match b.first()? {
            1 => Some(Control::Stop),
            2 => Some(Control::Drain),
            3 => Some(Control::CheckpointNow),
            _ => None,
        }
    }
}

/// A heartbeat: actor, process, a counter and the rollout it works on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heartbeat {
    /// Env actor index (heartbeats come from env actors).
    pub actor: u32,
    /// Its process id.
    pub pid: u32,
    /// Incremented per heartbeat.
    pub beat: u64,
    /// Rollout being collected.
    pub rollout: u64,
}

impl Heartbeat {
    /// 24 bytes.
    pub fn to_bytes(&self) -> [u8; 24] {
        let mut b = [0u8; 24];
        put_u32(&mut b, 0, self.actor);
        put_u32(&mut b, 4, self.pid);
        put_u64(&mut b, 8, self.beat);
        put_u64(&mut b, 16, self.rollout);
        b
    }
    /// Inverse of [`Heartbeat::to_bytes`].
    pub fn from_bytes(b: &[u8]) -> Option<Self> {
        (b.len() >= 24).then(|| Heartbeat { actor: get_u32(b, 0), pid: get_u32(b, 4), beat: get_u64(b, 8), rollout: get_u64(b, 16) })
    }
}

/// Weights message: `u64` version, then [`colonav::ppo::PolicyWeights::to_bytes`].
pub fn weights_message(version: u64, weights: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(8 + weights.len());
    v.extend_from_slice(&version.to_le_bytes());
    v.extend_from_slice(weights);
    v
}

/// Nanoseconds since the Unix epoch (comparable across processes).
pub fn now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_layout_aligns_every_image_to_64_bytes() {
        let l = FrameLayout::new(3, 64, 48);
        for i in 0..3 {
            let (rgb, depth) = l.ranges(i);
            assert_eq!(rgb.start % 64, 0);
            assert_eq!(depth.start % 64, 0);
            assert_eq!(rgb.len(), 3 * 64 * 48);
            assert_eq!(depth.len(), 4 * 64 * 48);
            assert!(depth.end <= l.len());
        }
        assert!(l.ranges(0).1.end <= l.ranges(1).0.start);
    }

    #[test]
    fn request_reply_and_fragment_round_trip() {
        let entries = [SlotEntry { env: 4, kind: SlotKind::Main }, SlotEntry { env: 4, kind: SlotKind::Restart }];
        let h = RequestHeader {
            kind: RequestKind::Frames,
            actor: 1,
            half: 1,
            slots: 2,
            width: 16,
            height: 8,
            min_version: 7,
            seq: 99,
            sent_ns: 123,
        };
        let mut buf = vec![0u8; FrameLayout::new(2, 16, 8).len()];
        write_request_header(&mut buf, &h, &entries);
        let (h2, e2) = read_request_header(&buf).unwrap();
        assert_eq!((h2, e2.as_slice()), (h, &entries[..]));
        assert!(read_request_header(&buf[..buf.len() - 1]).is_err(), "truncated frames are rejected");

        let target = NavTarget { x: 3.5, y: 2.0, width: 16, height: 8, source: TargetSource::DepthFartherLevel { level: 9 }, invalid_pixels: 2 };
        let truth = NavTarget { x: 9.25, source: TargetSource::DepthLevel, invalid_pixels: 0, ..target };
        let slot = ReplySlot { env: 4, kind: SlotKind::Restart, seen: Perceived { target, truth }, obs: [0.1, 0.2, 0.3, 0.4], mu: [1.0, -1.0, 0.5], log_std: [-0.5; 3], value: 2.5 };
        let rh = ReplyHeader { half: 1, slots: 1, policy_version: 3, seq: 99, request_sent_ns: 123, sent_ns: 456, batch_rows: 8, act: false };
        let mut rb = vec![0u8; reply_len(1)];
        write_reply(&mut rb, &rh, &[slot]);
        assert_eq!(read_reply(&rb).unwrap(), (rh, vec![slot]));

        let f = Fragment {
            actor: 1,
            first_env: 2,
            n_envs: 2,
            horizon: 1,
            rollout: 5,
            sent_ns: 77,
            obs: vec![0.5; 8],
            actions: vec![0.1; 6],
            log_probs: vec![-1.0; 2],
            values: vec![3.0; 2],
            mus: vec![0.2; 6],
            log_stds: vec![-0.5; 6],
            rewards: vec![0.2, -0.1],
            terminated: vec![false, true],
            truncated: vec![true, false],
            bootstrap: vec![4.0, 0.0],
            last_obs: vec![0.0; 8],
            last_values: vec![1.0, 2.0],
            episodes: vec![EpisodeSummary { env: 3, episode_return: 9.5, length: 40, success: true, progress: 1.0 }],
            max_lag: 0,
            states: Some(b"[]".to_vec()),
        };
        assert_eq!(Fragment::from_bytes(&f.to_bytes()).unwrap(), f);
        let mut bad = f.clone();
        bad.rewards.pop();
        assert!(Fragment::from_bytes(&bad.to_bytes()).unwrap_err().0.contains("rewards"));
    }
}
