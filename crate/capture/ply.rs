//! Polygon files (`.ply`, ASCII or binary little-endian) with per-vertex colour, as BOP ships its object
//! models (millimetres). A model is read into a [`Mesh`] only to render test sequences with known poses:
//! the estimate itself never sees a model.

use super::CaptureError;
use crate::mesh::{Mesh, ATTRIBUTES};

/// Most vertices or faces read (BOP's models have at most a few hundred thousand).
const MAX_ELEMENTS: usize = 5_000_000;

#[derive(Debug, Clone, Copy)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    fn read_le(self, b: &[u8]) -> f64 {
        match self {
            Self::I8 => f64::from(b[0] as i8),
            Self::U8 => f64::from(b[0]),
            Self::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            Self::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            Self::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Self::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Self::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Self::F64 => f64::from_le_bytes(b[..8].try_into().unwrap_or([0; 8])),
        }
    }
}

#[derive(Debug, Clone)]
enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

fn bad(what: impl std::fmt::Display) -> CaptureError {
    CaptureError::Invalid(format!("not a readable .ply model: {what}"))
}

/// Reads values one at a time from an ASCII or binary body.
enum Body<'a> {
    Ascii(std::str::SplitAsciiWhitespace<'a>),
    Binary(&'a [u8]),
}

impl Body<'_> {
    fn next(&mut self, t: Scalar) -> Result<f64, CaptureError> {
        match self {
            Body::Ascii(words) => words
                .next()
                .ok_or_else(|| bad("the file ends early"))?
                .parse::<f64>()
                .map_err(|_| bad("a value that is not a number")),
            Body::Binary(bytes) => {
                let n = t.size();
                if bytes.len() < n {
                    return Err(bad("the file ends early"));
                }
                let v = t.read_le(&bytes[..n]);
                *bytes = &bytes[n..];
                Ok(v)
            }
        }
    }
}

/// A model whose positions are in millimetres, as a mesh in metres with its vertex colours.
pub fn read_model(bytes: &[u8]) -> Result<Mesh, CaptureError> {
    let end = bytes
        .windows(11)
        .take(64 * 1024)
        .position(|w| w == b"end_header\n")
        .ok_or_else(|| bad("no end_header line in the first 64 kB"))?;
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| bad("a header that is not text"))?;
    let mut lines = header.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err(bad("no ply signature"));
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["format", f, _] => format = Some(*f),
            ["element", name, count] => {
                let count = count
                    .parse::<usize>()
                    .ok()
                    .filter(|&c| c <= MAX_ELEMENTS)
                    .ok_or_else(|| {
                        bad(format!("element count {count:?} (at most {MAX_ELEMENTS})"))
                    })?;
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            ["property", "list", n, t, name] => {
                let (Some(n), Some(t)) = (Scalar::parse(n), Scalar::parse(t)) else {
                    return Err(bad(format!("list types in {line:?}")));
                };
                elements
                    .last_mut()
                    .ok_or_else(|| bad("a property before any element"))?
                    .properties
                    .push(Property::List(name.to_string(), n, t));
            }
            ["property", t, name] => {
                let t = Scalar::parse(t).ok_or_else(|| bad(format!("type in {line:?}")))?;
                elements
                    .last_mut()
                    .ok_or_else(|| bad("a property before any element"))?
                    .properties
                    .push(Property::Scalar(name.to_string(), t));
            }
            _ => {}
        }
    }
    let rest = &bytes[end + 11..];
    let mut body = match format {
        Some("ascii") => Body::Ascii(
            std::str::from_utf8(rest)
                .map_err(|_| bad("an ASCII body that is not text"))?
                .split_ascii_whitespace(),
        ),
        Some("binary_little_endian") => Body::Binary(rest),
        f => return Err(bad(format!("format {f:?} (ascii or binary_little_endian)"))),
    };
    let mut mesh = Mesh {
        positions: Vec::new(),
        attributes: Vec::new(),
        pixels: Vec::new(),
        triangles: Vec::new(),
    };
    for element in &elements {
        for _ in 0..element.count {
            let mut values: Vec<(&str, f64)> = Vec::new();
            let mut face: Vec<u32> = Vec::new();
            for p in &element.properties {
                match p {
                    Property::Scalar(name, t) => values.push((name, body.next(*t)?)),
                    Property::List(name, n, t) => {
                        let count = body.next(*n)?;
                        if !(0.0..=64.0).contains(&count) {
                            return Err(bad(format!("a face of {count} vertices")));
                        }
                        for _ in 0..count as usize {
                            let v = body.next(*t)?;
                            if name == "vertex_indices" || name == "vertex_index" {
                                face.push(v as u32);
                            }
                        }
                    }
                }
            }
            let get = |k: &str| values.iter().find(|(n, _)| *n == k).map(|&(_, v)| v);
            match element.name.as_str() {
                "vertex" => {
                    let (Some(x), Some(y), Some(z)) = (get("x"), get("y"), get("z")) else {
                        return Err(bad("a vertex without x, y and z"));
                    };
                    if ![x, y, z].iter().all(|v| v.is_finite()) {
                        return Err(bad("a vertex position that is not finite"));
                    }
                    let colour = |k: &str| (get(k).unwrap_or(128.0) / 255.0).clamp(0.0, 1.0) as f32;
                    let mut a = [0.0f32; ATTRIBUTES];
                    a[..3].copy_from_slice(&[colour("red"), colour("green"), colour("blue")]);
                    mesh.positions.push([x, y, z].map(|v| (v / 1000.0) as f32));
                    mesh.attributes.push(a);
                    mesh.pixels.push([0, 0]);
                }
                "face" => {
                    // A polygon as a fan of triangles.
                    for i in 1..face.len().saturating_sub(1) {
                        mesh.triangles.push([face[0], face[i], face[i + 1]]);
                    }
                }
                _ => {}
            }
        }
    }
    let n = mesh.positions.len() as u32;
    if n == 0 || mesh.triangles.is_empty() {
        return Err(bad("no vertices or no faces"));
    }
    if mesh.triangles.iter().flatten().any(|&i| i >= n) {
        return Err(bad("a face that names a vertex past the last"));
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    const ASCII: &str = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\
0 0 0 255 0 0\n1000 0 0 0 255 0\n1000 1000 0 0 0 255\n0 1000 0 10 20 30\n4 0 1 2 3\n";

    #[test]
    fn an_ascii_quad_becomes_two_coloured_triangles_in_metres() {
        let m = read_model(ASCII.as_bytes()).expect("reads");
        assert_eq!(m.positions[2], [1.0, 1.0, 0.0]);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(&m.attributes[1][..3], &[0.0, 1.0, 0.0]);
    }

    #[test]
    fn the_same_quad_in_binary_reads_the_same() {
        let header = "ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
        let mut b = header.as_bytes().to_vec();
        for (p, c) in [
            ([0.0f32, 0.0, 0.0], [255u8, 0, 0]),
            ([1000.0, 0.0, 0.0], [0, 255, 0]),
            ([1000.0, 1000.0, 0.0], [0, 0, 255]),
            ([0.0, 1000.0, 0.0], [10, 20, 30]),
        ] {
            for v in p {
                b.extend(v.to_le_bytes());
            }
            b.extend(c);
        }
        b.push(4);
        for i in [0i32, 1, 2, 3] {
            b.extend(i.to_le_bytes());
        }
        let m = read_model(&b).expect("reads");
        let a = read_model(ASCII.as_bytes()).expect("reads");
        assert_eq!((m.positions, m.triangles), (a.positions, a.triangles));
        assert!(read_model(&b[..b.len() - 2])
            .expect_err("truncated")
            .to_string()
            .contains("ends early"));
    }

    #[test]
    fn bad_models_are_refused() {
        let bad_index = ASCII.replace("4 0 1 2 3", "3 0 1 9");
        for (text, want) in [
            (bad_index.as_str(), "past the last"),
            (
                "ply\nformat ascii 1.0\nelement vertex 99999999999\nend_header\n",
                "element count",
            ),
            ("solid x\n", "end_header"),
        ] {
            let err = read_model(text.as_bytes())
                .expect_err("refused")
                .to_string();
            assert!(err.contains(want), "{err} should say {want}");
        }
    }
}
