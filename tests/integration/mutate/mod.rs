//! Mutations of valid files for the fuzz tests (`tests/integration/fuzz_files.rs`, and
//! the sweep-file test of `colonav-actors`): a bounded, seeded mutation loop
//! on the stable toolchain.
//!
//! - [`Mutation::Bytes`]: truncation, bit flips, byte runs, insertions,
//!   deletions, duplicated ranges, and little-endian huge integers
//!   (`u32::MAX`, `u64::MAX`, `i32::MAX`, …) written over 4 or 8 bytes —
//!   the "declared length" of binary formats;
//! - [`Mutation::Text`]: the byte mutations plus token edits — a number
//!   replaced by `NaN`, `inf`, `-1`, `0`, `1e39`, a 20-digit integer; a
//!   token replaced by a value of another type (`true`, `"s"`, `[1, 2]`,
//!   `{}`); lines dropped or repeated;
//! - [`Mutation::Toml`]: structure-aware — one to three leaves of the parsed
//!   document replaced by a hostile value of any type, or a table dropped or
//!   emptied, then serialised again;
//! - [`Mutation::BytesThen`]: byte mutations followed by a fix-up (e.g. a
//!   checksum recomputed so the mutation reaches the payload decoder).

#![allow(dead_code)]

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// How a campaign mutates its seeds.
#[derive(Clone, Copy)]
pub enum Mutation {
    /// Binary mutations.
    Bytes,
    /// Binary mutations and token edits of text.
    Text,
    /// Structure-aware TOML mutations (falls back to text edits when a seed does not parse).
    Toml,
    /// Binary mutations, then the fix-up.
    BytesThen(fn(&mut [u8])),
}

impl std::fmt::Debug for Mutation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Bytes => "bytes",
            Self::Text => "text",
            Self::Toml => "structured TOML",
            Self::BytesThen(_) => "bytes, fixed up",
        })
    }
}

/// Integers a hostile file declares as lengths or counts.
const HUGE: [u64; 8] = [u32::MAX as u64, u64::MAX, i32::MAX as u64, 0x8000_0000, 1 << 40, 0xFFFF_FFFF_FFFF_FFF0, 65_536, 0];

/// Numbers that are no good, as text.
const BAD_NUMBERS: [&str; 14] = [
    "NaN", "nan", "inf", "-inf", "-1", "0", "-0", "1e39", "-1e39", "99999999999999999999", "4294967296", "1e-45", "0x7fffffff", "1.7976931348623157e308",
];

/// Values of other types, as text (TOML/JSON-ish).
const OTHER_TYPES: [&str; 9] = ["true", "\"s\"", "[1, 2]", "{}", "[]", "\"\"", "[[1]]", "{a = 1}", "null"];

impl Mutation {
    /// A mutated copy of `seed` (at most 4× its size).
    pub fn apply(&self, rng: &mut ChaCha8Rng, seed: &[u8]) -> Vec<u8> {
        let mut out = match self {
            Self::Bytes => bytes(rng, seed),
            Self::BytesThen(fix) => {
                let mut b = bytes(rng, seed);
                fix(&mut b);
                b
            }
            Self::Text => {
                if rng.random_bool(0.6) {
                    text(rng, seed)
                } else {
                    bytes(rng, seed)
                }
            }
            Self::Toml => match std::str::from_utf8(seed).ok().and_then(|s| s.parse::<toml::Table>().ok()) {
                Some(t) if rng.random_bool(0.8) => toml_doc(rng, t),
                _ => text(rng, seed),
            },
        };
        out.truncate(4 * seed.len().max(64));
        out
    }
}

/// One to four binary edits.
pub fn bytes(rng: &mut ChaCha8Rng, seed: &[u8]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        let n = b.len();
        let at = |rng: &mut ChaCha8Rng| if n == 0 { 0 } else { rng.random_range(0..n) };
        match rng.random_range(0..8) {
            0 => {
                let cut = at(rng);
                b.truncate(cut);
            }
            1 => {
                for _ in 0..rng.random_range(1..=8) {
                    if !b.is_empty() {
                        let i = at(rng);
                        b[i] ^= 1 << rng.random_range(0..8);
                    }
                }
            }
            2 => {
                if !b.is_empty() {
                    let i = at(rng);
                    b[i] = [0x00, 0xFF, 0x7F, 0x80, rng.random()][rng.random_range(0..5)];
                }
            }
            3 => {
                let i = at(rng);
                let k = rng.random_range(1..=16);
                let fill: Vec<u8> = (0..k).map(|_| rng.random()).collect();
                b.splice(i..i, fill);
            }
            4 => {
                if n > 1 {
                    let i = at(rng);
                    let j = (i + rng.random_range(1..=64)).min(n);
                    b.drain(i..j);
                }
            }
            5 => {
                if n > 1 {
                    let i = at(rng);
                    let j = (i + rng.random_range(1..=256)).min(n);
                    let dup = b[i..j].to_vec();
                    let k = at(rng);
                    b.splice(k..k, dup);
                }
            }
            _ => {
                let w = if rng.random_bool(0.5) { 4 } else { 8 };
                if n >= w {
                    let i = rng.random_range(0..=n - w);
                    let v = HUGE[rng.random_range(0..HUGE.len())];
                    b[i..i + w].copy_from_slice(&v.to_le_bytes()[..w]);
                }
            }
        }
    }
    b
}

/// Token edits of text (any bytes; non-UTF-8 parts are kept as they are).
pub fn text(rng: &mut ChaCha8Rng, seed: &[u8]) -> Vec<u8> {
    let s = String::from_utf8_lossy(seed).into_owned();
    let mut lines: Vec<String> = s.lines().map(str::to_string).collect();
    if lines.is_empty() {
        return bytes(rng, seed);
    }
    for _ in 0..rng.random_range(1..=3) {
        let li = rng.random_range(0..lines.len());
        match rng.random_range(0..6) {
            0 => {
                lines.remove(li);
                if lines.is_empty() {
                    lines.push(String::new());
                }
            }
            1 => {
                let l = lines[li].clone();
                for _ in 0..rng.random_range(1..=50) {
                    lines.insert(li, l.clone());
                }
            }
            k => {
                // Replace a number (k = 2, 3), or any token (k ≥ 4).
                let line = &lines[li];
                let spans = token_spans(line, k <= 3);
                if let Some(&(a, b)) = spans.get(rng.random_range(0..spans.len().max(1))) {
                    let with = if k <= 3 || rng.random_bool(0.5) {
                        BAD_NUMBERS[rng.random_range(0..BAD_NUMBERS.len())]
                    } else {
                        OTHER_TYPES[rng.random_range(0..OTHER_TYPES.len())]
                    };
                    lines[li] = format!("{}{}{}", &line[..a], with, &line[b..]);
                }
            }
        }
    }
    let mut out = lines.join("\n");
    out.push('\n');
    out.into_bytes()
}

/// Byte ranges of the numbers (or of all word-like tokens) of a line.
fn token_spans(line: &str, numbers_only: bool) -> Vec<(usize, usize)> {
    let b = line.as_bytes();
    let mut spans = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let is_tok = |c: u8| c.is_ascii_alphanumeric() || matches!(c, b'.' | b'-' | b'+' | b'_' | b'"');
        if is_tok(b[i]) {
            let start = i;
            while i < b.len() && is_tok(b[i]) {
                i += 1;
            }
            let tok = &line[start..i];
            let numeric = tok.trim_matches('"').parse::<f64>().is_ok();
            if !numbers_only || numeric {
                spans.push((start, i));
            }
        } else {
            i += 1;
        }
    }
    spans
}

/// A hostile TOML value of a random type.
fn hostile_value(rng: &mut ChaCha8Rng) -> toml::Value {
    use toml::Value as V;
    match rng.random_range(0..12) {
        0 => V::Float(f64::NAN),
        1 => V::Float(if rng.random_bool(0.5) { f64::INFINITY } else { f64::NEG_INFINITY }),
        2 => V::Float(rng.random_range(-1e12..1e12)),
        3 => V::Integer([-1, 0, i64::MAX, i64::MIN, 1 << 40, 4_294_967_296][rng.random_range(0..6)]),
        4 => V::Integer(rng.random_range(-1000..100_000)),
        5 => V::Boolean(rng.random()),
        6 => V::String(["", "x", "c9", "../../etc/passwd", "nonexistent.obj", "model"][rng.random_range(0..6)].into()),
        7 => V::Array(vec![]),
        8 => V::Array((0..rng.random_range(1..6)).map(|_| V::Float(rng.random_range(-1e6..1e6))).collect()),
        9 => V::Array(vec![V::Integer(-3), V::String("a".into())]),
        10 => V::Table(toml::Table::new()),
        _ => V::Float(1e39),
    }
}

/// The dotted paths of a table's leaves (arrays count as leaves) and tables.
fn paths(t: &toml::Table, prefix: &mut Vec<String>, leaves: &mut Vec<Vec<String>>, tables: &mut Vec<Vec<String>>) {
    for (k, v) in t {
        prefix.push(k.clone());
        match v {
            toml::Value::Table(sub) => {
                tables.push(prefix.clone());
                paths(sub, prefix, leaves, tables);
            }
            _ => leaves.push(prefix.clone()),
        }
        prefix.pop();
    }
}

fn get_mut<'a>(t: &'a mut toml::Table, path: &[String]) -> Option<&'a mut toml::Value> {
    let (last, head) = path.split_last()?;
    let mut cur = t;
    for k in head {
        cur = cur.get_mut(k)?.as_table_mut()?;
    }
    cur.get_mut(last)
}

/// One to three structural edits of a parsed TOML document, serialised.
pub fn toml_doc(rng: &mut ChaCha8Rng, mut t: toml::Table) -> Vec<u8> {
    let (mut leaves, mut tables) = (Vec::new(), Vec::new());
    paths(&t, &mut Vec::new(), &mut leaves, &mut tables);
    for _ in 0..rng.random_range(1..=3) {
        match rng.random_range(0..10) {
            0 if !tables.is_empty() => {
                let p = &tables[rng.random_range(0..tables.len())];
                if let Some(v) = get_mut(&mut t, p) {
                    *v = if rng.random_bool(0.5) { toml::Value::Table(Default::default()) } else { hostile_value(rng) };
                }
            }
            1 => {
                // An unknown key.
                t.insert(format!("unknown_{}", rng.random_range(0..100)), hostile_value(rng));
            }
            _ if !leaves.is_empty() => {
                let p = &leaves[rng.random_range(0..leaves.len())];
                if let Some(v) = get_mut(&mut t, p) {
                    *v = hostile_value(rng);
                }
            }
            _ => {}
        }
    }
    toml::to_string(&t).unwrap_or_default().into_bytes()
}
