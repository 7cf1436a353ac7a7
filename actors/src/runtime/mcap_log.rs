//! The run's MCAP file, readable by Foxglove and the `mcap` readers: JSON
//! messages with JSON-schema schemas — Foxglove's `foxglove.RawImage` for
//! RGB and depth frames, `foxglove.PoseInFrame` / `foxglove.PosesInFrame`
//! for the robot tip and body, `foxglove.ImageAnnotations` for the
//! navigation target, and colonav's own schemas for scalar metrics and
//! episodes. Chunks are zstd-compressed on the calling thread.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::Context;
use base64::Engine as _;
use serde_json::{Value, json};

/// Channels of the run log: `(topic, schema name)`.
pub const CHANNELS: &[(&str, &str)] = &[
    ("/camera/rgb", "foxglove.RawImage"),
    ("/camera/depth", "foxglove.RawImage"),
    ("/camera/target", "foxglove.ImageAnnotations"),
    ("/robot/tip", "foxglove.PoseInFrame"),
    ("/robot/body", "foxglove.PosesInFrame"),
    ("/metrics/update", "colonav.UpdateMetrics"),
    ("/metrics/episode", "colonav.Episode"),
    ("/metrics/runtime", "colonav.RuntimeStats"),
];

fn time_schema() -> Value {
    json!({"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}}})
}

fn pose_schema() -> Value {
    let vec3 = json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}});
    let quat = json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}});
    json!({"type": "object", "properties": {"position": vec3, "orientation": quat}})
}

/// The JSON schema of `name` (Foxglove's published field layout for the `foxglove.*` ones).
pub fn schema(name: &str) -> Value {
    let t = time_schema();
    match name {
        "foxglove.RawImage" => json!({
            "title": "foxglove.RawImage", "type": "object",
            "properties": {
                "timestamp": t, "frame_id": {"type": "string"},
                "width": {"type": "integer"}, "height": {"type": "integer"},
                "encoding": {"type": "string"}, "step": {"type": "integer"},
                "data": {"type": "string", "contentEncoding": "base64"}
            }
        }),
        "foxglove.PoseInFrame" => json!({
            "title": "foxglove.PoseInFrame", "type": "object",
            "properties": {"timestamp": t, "frame_id": {"type": "string"}, "pose": pose_schema()}
        }),
        "foxglove.PosesInFrame" => json!({
            "title": "foxglove.PosesInFrame", "type": "object",
            "properties": {"timestamp": t, "frame_id": {"type": "string"}, "poses": {"type": "array", "items": pose_schema()}}
        }),
        "foxglove.ImageAnnotations" => json!({
            "title": "foxglove.ImageAnnotations", "type": "object",
            "properties": {"points": {"type": "array", "items": {"type": "object", "properties": {
                "timestamp": t, "type": {"type": "integer"},
                "points": {"type": "array", "items": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}}}},
                "outline_color": {"type": "object"}, "thickness": {"type": "number"}
            }}}}
        }),
        other => json!({"title": other, "type": "object", "additionalProperties": true}),
    }
}

/// `{sec, nsec}` of a time in ns.
pub fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// A `foxglove.RawImage` message.
pub fn raw_image(ns: u64, frame_id: &str, width: u32, height: u32, encoding: &str, step: u32, data: &[u8]) -> Value {
    json!({
        "timestamp": stamp(ns), "frame_id": frame_id, "width": width, "height": height,
        "encoding": encoding, "step": step,
        "data": base64::engine::general_purpose::STANDARD.encode(data),
    })
}

/// The run log writer.
pub struct McapLog {
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, u16>,
    sequence: u32,
}

impl McapLog {
    /// Creates `path` with every channel of [`CHANNELS`] declared.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        let file = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // zstd would otherwise spawn a thread per core.
            .compression_threads(0)
            .profile("")
            .library(concat!("colonav ", env!("CARGO_PKG_VERSION")));
        let mut writer = opts.create(BufWriter::new(file)).context("cannot start the MCAP file")?;
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        let mut channels = BTreeMap::new();
        for &(topic, name) in CHANNELS {
            let schema_id = match schemas.get(name) {
                Some(&id) => id,
                None => {
                    let id = writer.add_schema(name, "jsonschema", schema(name).to_string().as_bytes())?;
                    schemas.insert(name, id);
                    id
                }
            };
            let id = writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
            channels.insert(topic, id);
        }
        Ok(Self { writer, channels, sequence: 0 })
    }

    /// Writes `msg` on `topic` (one of [`CHANNELS`]) at time `ns`.
    pub fn write(&mut self, topic: &str, ns: u64, msg: &Value) -> anyhow::Result<()> {
        let channel_id = *self.channels.get(topic).with_context(|| format!("MCAP: unknown topic {topic}"))?;
        self.sequence += 1;
        let header = mcap::records::MessageHeader { channel_id, sequence: self.sequence, log_time: ns, publish_time: ns };
        self.writer.write_to_known_channel(&header, msg.to_string().as_bytes())?;
        Ok(())
    }

    /// Writes the summary and index; the file is then complete.
    pub fn finish(mut self) -> anyhow::Result<()> {
        self.writer.finish().context("cannot finish the MCAP file")?;
        Ok(())
    }
}
