//! Minimal NumPy `.npy` (format 1.0, little-endian `<f4`, C order) reading and writing.

use std::path::Path;

use super::error::DepthError;

/// Bytes of an `.npy` file holding `data` with `shape` (`Π shape = data.len()`).
pub fn encode_f32(shape: &[usize], data: &[f32]) -> Vec<u8> {
    assert_eq!(shape.iter().product::<usize>(), data.len(), "npy: shape/data mismatch");
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_s = if shape.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_s}, }}");
    // Pad so that magic(6) + version(2) + len(2) + header + '\n' is a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + 4 * data.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Parses an `.npy` file of `<f4` or `<f8` (converted to f32), C order:
/// returns `(shape, data)`.
pub fn read_f32(path: &Path) -> Result<(Vec<usize>, Vec<f32>), DepthError> {
    let bytes = std::fs::read(path).map_err(|e| DepthError::io(path, e))?;
    let bad = |m: &str| DepthError::format(path, format!("not a supported .npy file: {m}"));
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad("missing magic"));
    }
    let (hlen, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        2 | 3 => return Err(bad("short header")),
        _ => return Err(bad("unknown version")),
    };
    let header = std::str::from_utf8(bytes.get(start..start + hlen).ok_or_else(|| bad("short header"))?)
        .map_err(|_| bad("header is not UTF-8"))?;
    if header.contains("'fortran_order': True") {
        return Err(bad("Fortran order"));
    }
    let elem = if header.contains("'<f4'") {
        4
    } else if header.contains("'<f8'") {
        8
    } else {
        return Err(bad("dtype must be <f4 or <f8"));
    };
    let s = header.split("'shape':").nth(1).ok_or_else(|| bad("no shape"))?;
    let open = s.find('(').ok_or_else(|| bad("no shape"))? + 1;
    let close = open + s[open..].find(')').ok_or_else(|| bad("no shape"))?;
    let s = &s[open..close];
    let shape: Vec<usize> = s
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<usize>().map_err(|_| bad("bad shape")))
        .collect::<Result<_, _>>()?;
    let n = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or_else(|| bad("shape too large"))?;
    let body = &bytes[start + hlen..];
    if Some(body.len()) != n.checked_mul(elem) {
        return Err(bad(&format!("{} data bytes for shape {shape:?}", body.len())));
    }
    let data = if elem == 4 {
        body.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    } else {
        body.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")) as f32).collect()
    };
    Ok((shape, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let dir = std::env::temp_dir().join(format!("colonav-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.npy");
        let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5 - 3.0).collect();
        let bytes = encode_f32(&[2, 3, 4], &data);
        assert_eq!((bytes.len() - 96) % 4, 0);
        std::fs::write(&p, bytes).unwrap();
        assert_eq!(read_f32(&p).unwrap(), (vec![2, 3, 4], data));
        std::fs::write(&p, b"junk").unwrap();
        assert!(read_f32(&p).unwrap_err().to_string().contains("a.npy"));
        // Hostile headers are errors, not panics: a ')' before the '(', a
        // shape whose size overflows, a version-2 file cut inside its length.
        let header = |h: &str| {
            let mut b = b"\x93NUMPY\x01\x00".to_vec();
            b.extend_from_slice(&(h.len() as u16).to_le_bytes());
            b.extend_from_slice(h.as_bytes());
            b
        };
        for (bytes, want) in [
            (header("{'descr': '<f4', 'shape': ) (3, 8), }"), "data bytes"),
            (header("{'descr': '<f4', 'shape': ) 3, 8, }"), "no shape"),
            (header("{'descr': '<f4', 'shape': (4294967296, 4294967296, 16), }"), "shape too large"),
            (b"\x93NUMPY\x02\x00\x10\x00".to_vec(), "short header"),
        ] {
            std::fs::write(&p, bytes).unwrap();
            let e = read_f32(&p).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("a.npy"), "{e}");
        }
    }
}
