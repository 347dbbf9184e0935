//! One fuzz input: named parts (the files a target reads), stored as one `.case` file that stays readable
//! where the parts are text: a header line, then per part a line `NAME LENGTH` and the part's bytes.

use std::path::{Path, PathBuf};

const HEADER: &[u8] = b"refpose-fuzz-case 1\n";

/// Named parts; a target treats a missing part as an absent file.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Case {
    pub(crate) parts: Vec<(String, Vec<u8>)>,
}

impl Case {
    pub(crate) fn new(parts: Vec<(&str, Vec<u8>)>) -> Self {
        Self {
            parts: parts.into_iter().map(|(n, b)| (n.to_owned(), b)).collect(),
        }
    }

    /// The part called `name`, if the case has it.
    pub(crate) fn get(&self, name: &str) -> Option<&[u8]> {
        self.parts
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, b)| b.as_slice())
    }

    /// The part called `name`, empty where the case lacks it (a decoder then sees an empty file).
    pub(crate) fn bytes(&self, name: &str) -> &[u8] {
        self.get(name).unwrap_or_default()
    }

    pub(crate) fn encode(&self) -> Vec<u8> {
        let mut out = HEADER.to_vec();
        for (name, bytes) in &self.parts {
            out.extend_from_slice(format!("{name} {}\n", bytes.len()).as_bytes());
            out.extend_from_slice(bytes);
            out.push(b'\n');
        }
        out
    }

    pub(crate) fn decode(data: &[u8]) -> Result<Self, String> {
        let mut rest = data
            .strip_prefix(HEADER)
            .ok_or("not a fuzz case (no header line)")?;
        let mut parts = Vec::new();
        while !rest.is_empty() {
            let eol = rest
                .iter()
                .position(|&b| b == b'\n')
                .ok_or("a part line has no end")?;
            let line = std::str::from_utf8(&rest[..eol]).map_err(|e| e.to_string())?;
            let (name, len) = line
                .rsplit_once(' ')
                .ok_or("a part line is not NAME LENGTH")?;
            let len: usize = len.parse().map_err(|_| format!("bad length in {line:?}"))?;
            let body = &rest[eol + 1..];
            if body.len() < len + 1 || body[len] != b'\n' {
                return Err(format!("part {name} is shorter than its {len} bytes"));
            }
            parts.push((name.to_owned(), body[..len].to_vec()));
            rest = &body[len + 1..];
        }
        Ok(Self { parts })
    }

    /// A short stable name for the case's content.
    pub(crate) fn digest(&self) -> String {
        format!("{:016x}", fnv1a(&self.encode()))
    }
}

/// FNV-1a, a stable 64-bit hash (the standard library's hashers may change between releases).
pub(crate) fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Every `.case` file in `dir` (none if it does not exist), sorted by name.
pub(crate) fn load_dir(dir: &Path) -> Vec<(PathBuf, Case)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| Some(e.ok()?.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "case"))
        .collect();
    paths.sort();
    paths
        .into_iter()
        .map(|p| {
            let data = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let case = Case::decode(&data).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (p, case)
        })
        .collect()
}

/// The first `max` bytes of a part as hex, 32 a line, for the report of a crash.
pub(crate) fn hex_dump(bytes: &[u8], max: usize) -> String {
    let mut out = String::new();
    for line in bytes[..bytes.len().min(max)].chunks(32) {
        for b in line {
            out += &format!("{b:02x}");
        }
        out.push('\n');
    }
    if bytes.len() > max {
        out += &format!("... ({} bytes in all)\n", bytes.len());
    }
    out
}
