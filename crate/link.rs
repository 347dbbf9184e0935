//! Reproduction links: a run's state in a URL's hash, `#r1.` and the base64url of its deflated JSON. A
//! link reruns the bundled sample with its config, device and boxes, a reproduction bundle at an https
//! address, or a user's own files at https addresses (RGB, depth, K, masks or boxes), and carries the
//! result the run gave, so the page that opens it can say whether it matches.
//! Links come from strangers: the state is read strictly (a known version, sizes capped before they are
//! inflated or allocated, every field typed, no unknown fields), and an address is only ever an https
//! one or one of the page's own origin, without user names (`https://trusted@evil` is refused).

use crate::bundle::Expected;
use crate::solve::SearchConfig;
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};

/// The link format this build writes and reads.
pub const VERSION: u32 = 1;
/// Longest hash read (a state with a full configuration and a result is under 2 kB).
pub const MAX_HASH_CHARS: usize = 16 * 1024;
/// Largest state once inflated.
const MAX_STATE_BYTES: u64 = 64 * 1024;
/// Longest address of a bundle.
const MAX_URL_CHARS: usize = 2048;
/// Largest bundle a link may point at (the page's upload limit).
pub const MAX_BUNDLE_BYTES: u64 = 200 * 1024 * 1024;
/// Longest free text (a backend's name).
const MAX_TEXT_CHARS: usize = 200;

/// What the link reruns.
#[allow(clippy::large_enum_variant)] // one per link, read once
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LinkInputs {
    /// The bundled sample, as the page loads it.
    Sample {
        /// A built-in configuration's name or a configuration's JSON object.
        config: serde_json::Value,
        /// Whether the semantic maps are on.
        semantic: bool,
        /// Which masks.
        masks: SampleMasks,
    },
    /// A reproduction bundle (`estimate --bundle-out` or the page's download) at an address.
    Bundle {
        /// Where it is: https, or the page's own origin.
        url: String,
        /// Its size, shown before anything is fetched; a longer download is stopped.
        bytes: u64,
    },
    /// A user's own files at addresses, as the page's "your own captures" takes them.
    Files {
        /// A built-in configuration's name or a configuration's JSON object.
        config: serde_json::Value,
        /// Whether the semantic maps are on.
        semantic: bool,
        /// The RGB-D reference.
        reference: LinkReference,
        /// The RGB query.
        query: LinkQuery,
    },
}

/// A file at an address.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkFile {
    /// Where it is: https, or the page's own origin.
    pub url: String,
    /// Its size, shown before anything is fetched; another size is refused.
    pub bytes: u64,
}

/// The reference's files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkReference {
    /// Its RGB picture.
    pub rgb: LinkFile,
    /// Its 16-bit depth PNG.
    pub depth: LinkFile,
    /// Metres per raw depth value.
    pub unit: f64,
    /// fx, fy, cx, cy of its RGB picture, in pixels.
    pub k: [f64; 4],
    /// Where the object is.
    pub object: LinkObject,
}

/// The query's files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkQuery {
    /// Its RGB picture.
    pub rgb: LinkFile,
    /// fx, fy, cx, cy of its picture; none: an approximate K from its EXIF.
    pub k: Option<[f64; 4]>,
    /// Where the object is.
    pub object: LinkObject,
}

/// Where the object is in a picture of a files link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LinkObject {
    /// A mask file (white = object).
    Mask {
        /// The mask.
        file: LinkFile,
    },
    /// A box to find it in, `[x, y, w, h]` in image pixels.
    Box {
        /// The box.
        rect: [u32; 4],
    },
}

/// Largest file a files link may name (the page's limit on an uploaded picture).
pub const MAX_FILE_BYTES: u64 = 64 * 1024 * 1024;

/// The sample's masks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SampleMasks {
    /// Its ground-truth masks.
    Gt,
    /// Found from these boxes, `[x, y, w, h]` in image pixels.
    Boxes {
        /// The reference's box.
        reference: [u32; 4],
        /// The query's box.
        query: [u32; 4],
    },
}

/// The device the rerun asks for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkDevice {
    /// The fastest there.
    Auto,
    /// The WebGPU kernels.
    Gpu,
    /// The CPU twins.
    Cpu,
}

/// A link's state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkState {
    /// The device to rerun on.
    pub device: LinkDevice,
    /// What to rerun.
    pub inputs: LinkInputs,
    /// The result the run gave, to compare the rerun with (a bundle's own record must equal it).
    pub expect: Option<Expected>,
}

/// Why a link cannot be opened.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("this link cannot be opened: {0}")]
pub struct LinkError(String);

fn bad(what: impl Into<String>) -> LinkError {
    LinkError(what.into())
}

impl LinkState {
    /// The hash (without `#`) that opens this state.
    pub fn encode(&self) -> Result<String, LinkError> {
        self.check(None)?;
        let json = serde_json::to_vec(self).map_err(|e| bad(format!("cannot write it: {e}")))?;
        let mut z = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::best());
        z.write_all(&json)
            .map_err(|e| bad(format!("cannot compress it: {e}")))?;
        let packed = z
            .finish()
            .map_err(|e| bad(format!("cannot compress it: {e}")))?;
        Ok(format!("r{VERSION}.{}", base64url::encode(&packed)))
    }

    /// Reads a hash (with or without its `#`); `origin` is the page's own (`http://127.0.0.1:8080`),
    /// whose addresses a link may name besides https ones.
    pub fn decode(hash: &str, origin: &str) -> Result<Self, LinkError> {
        let hash = hash.strip_prefix('#').unwrap_or(hash);
        if hash.len() > MAX_HASH_CHARS {
            return Err(bad(format!(
                "it is {} characters long; a refpose link is at most {MAX_HASH_CHARS}",
                hash.len()
            )));
        }
        let (version, payload) = hash
            .strip_prefix('r')
            .and_then(|h| h.split_once('.'))
            .ok_or_else(|| bad("it does not hold a refpose state (#r1. and the state)"))?;
        match version.parse::<u32>() {
            Ok(VERSION) => {}
            Ok(v) => {
                return Err(bad(format!(
                    "it is a version {v} link; this page reads version {VERSION}: open it with the refpose that made it"
                )))
            }
            Err(_) => return Err(bad("it does not hold a refpose state (#r1. and the state)")),
        }
        let packed = base64url::decode(payload).ok_or_else(|| {
            bad("its state is not base64url (cut short, or changed when it was copied?)")
        })?;
        let mut json = Vec::new();
        flate2::read::DeflateDecoder::new(packed.as_slice())
            .take(MAX_STATE_BYTES + 1)
            .read_to_end(&mut json)
            .map_err(|_| bad("its state is cut short or damaged (copy the whole link)"))?;
        if json.len() as u64 > MAX_STATE_BYTES {
            return Err(bad(format!(
                "its state expands past {MAX_STATE_BYTES} bytes"
            )));
        }
        Self::from_json(&json, origin)
    }

    /// A state from the JSON a hash unpacks to, checked as [`decode`](Self::decode) checks it.
    pub fn from_json(json: &[u8], origin: &str) -> Result<Self, LinkError> {
        let state: Self = serde_json::from_slice(json)
            .map_err(|e| bad(format!("its state is not one this page reads ({e})")))?;
        state.check(Some(origin))?;
        Ok(state)
    }

    /// The search configuration of a sample or a files link.
    pub fn config(&self) -> Result<Option<SearchConfig>, LinkError> {
        let (LinkInputs::Sample { config, .. } | LinkInputs::Files { config, .. }) = &self.inputs
        else {
            return Ok(None);
        };
        let cfg = match config {
            serde_json::Value::String(name) => SearchConfig::by_name(name)
                .ok_or_else(|| bad(format!("its config {name:?} is none of paper and fast")))?,
            serde_json::Value::Object(_) => {
                SearchConfig::from_json(&config.to_string(), "its config").map_err(bad)?
            }
            _ => return Err(bad("its config is neither a name nor a configuration")),
        };
        Ok(Some(cfg))
    }

    /// The files a link fetches, with what each is ("bundle", "reference RGB", ...), in order.
    pub fn fetches(&self) -> Vec<(&'static str, LinkFile)> {
        match &self.inputs {
            LinkInputs::Sample { .. } => Vec::new(),
            LinkInputs::Bundle { url, bytes } => vec![(
                "bundle",
                LinkFile {
                    url: url.clone(),
                    bytes: *bytes,
                },
            )],
            LinkInputs::Files {
                reference, query, ..
            } => {
                let mut out = vec![
                    ("reference RGB", reference.rgb.clone()),
                    ("reference depth", reference.depth.clone()),
                ];
                if let LinkObject::Mask { file } = &reference.object {
                    out.push(("reference mask", file.clone()));
                }
                out.push(("query RGB", query.rgb.clone()));
                if let LinkObject::Mask { file } = &query.object {
                    out.push(("query mask", file.clone()));
                }
                out
            }
        }
    }

    /// Every field within its bounds; `origin` as for [`host`].
    fn check(&self, origin: Option<&str>) -> Result<(), LinkError> {
        self.config()?;
        let boxes: Vec<(&str, &[u32; 4])> = match &self.inputs {
            LinkInputs::Sample {
                masks: SampleMasks::Boxes { reference, query },
                ..
            } => vec![("reference", reference), ("query", query)],
            LinkInputs::Files {
                reference, query, ..
            } => [("reference", &reference.object), ("query", &query.object)]
                .into_iter()
                .filter_map(|(what, o)| match o {
                    LinkObject::Box { rect } => Some((what, rect)),
                    LinkObject::Mask { .. } => None,
                })
                .collect(),
            _ => Vec::new(),
        };
        for (what, b) in boxes {
            if b[2] == 0 || b[3] == 0 || b.iter().any(|&v| v > 100_000) {
                return Err(bad(format!("its {what} box {b:?} is no box")));
            }
        }
        let most = match self.inputs {
            LinkInputs::Bundle { .. } => MAX_BUNDLE_BYTES,
            _ => MAX_FILE_BYTES,
        };
        for (what, file) in self.fetches() {
            host(&file.url, origin)?;
            if file.bytes == 0 || file.bytes > most {
                return Err(bad(format!(
                    "its {what} is said to be {} bytes; it must be 1 byte to {} MB",
                    file.bytes,
                    most >> 20
                )));
            }
        }
        if let LinkInputs::Files {
            reference, query, ..
        } = &self.inputs
        {
            if !(reference.unit.is_finite() && reference.unit > 0.0 && reference.unit <= 1.0) {
                return Err(bad(format!(
                    "its reference depth unit is {}; it must be metres per raw value in (0, 1]",
                    reference.unit
                )));
            }
            for (what, k) in [
                ("reference", Some(&reference.k)),
                ("query", query.k.as_ref()),
            ] {
                let plausible = |k: &[f64; 4]| {
                    k.iter().all(|v| v.is_finite() && (0.0..=1e6).contains(v))
                        && k[0] > 0.0
                        && k[1] > 0.0
                };
                if k.is_some_and(|k| !plausible(k)) {
                    return Err(bad(format!(
                        "its {what} K {k:?} is not fx, fy, cx, cy in pixels"
                    )));
                }
            }
        }
        if let Some(e) = &self.expect {
            if e.backend.chars().count() > MAX_TEXT_CHARS || e.backend.chars().any(char::is_control)
            {
                return Err(bad(
                    "its expected backend's name is not a plain line of text",
                ));
            }
            let finite = e.relative_rotation.iter().flatten().all(|v| v.is_finite());
            if !finite || !e.loss.is_finite() {
                return Err(bad("its expected result holds a number that is not finite"));
            }
        }
        Ok(())
    }
}

/// The host of a bundle's address, which the page shows before it asks to fetch it: the address must be
/// https, or start with the page's own `origin`, and name no user. Without an origin (a link being
/// written, for a page whose origin is not known here) an http address is kept too.
pub fn host<'u>(url: &'u str, origin: Option<&str>) -> Result<&'u str, LinkError> {
    if url.len() > MAX_URL_CHARS {
        return Err(bad(format!(
            "its address is {} characters long; at most {MAX_URL_CHARS}",
            url.len()
        )));
    }
    if !url.chars().all(|c| c.is_ascii_graphic()) || url.contains('\\') {
        return Err(bad(
            "its address holds spaces, control characters, backslashes or non-ASCII letters",
        ));
    }
    let own = match origin {
        Some(o) => url
            .strip_prefix(o)
            .is_some_and(|rest| rest.starts_with('/')),
        None => url.starts_with("http://"),
    };
    let rest = match url.strip_prefix("https://") {
        Some(rest) => rest,
        None if own => url.split_once("://").map_or(url, |(_, r)| r),
        None => {
            return Err(bad(format!(
                "it asks for {url}, which is neither https nor this page's own address; refpose fetches nothing else"
            )))
        }
    };
    let authority = rest.split(['/', '?', '#']).next().unwrap_or_default();
    if authority.is_empty() || authority.contains('@') {
        return Err(bad(format!(
            "its address {url} names no host, or a user name before one"
        )));
    }
    Ok(authority)
}

/// Base64 with the URL's alphabet (RFC 4648 section 5), without padding.
mod base64url {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_";

    pub(super) fn encode(bytes: &[u8]) -> String {
        let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
        for chunk in bytes.chunks(3) {
            let b = [
                chunk[0],
                *chunk.get(1).unwrap_or(&0),
                *chunk.get(2).unwrap_or(&0),
            ];
            let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
            for i in 0..=chunk.len() {
                out.push(char::from(ALPHABET[((n >> (18 - 6 * i)) & 63) as usize]));
            }
        }
        out
    }

    /// None where a character is outside the alphabet or the length cannot be base64's.
    pub(super) fn decode(text: &str) -> Option<Vec<u8>> {
        let value = |c: u8| ALPHABET.iter().position(|&a| a == c).map(|v| v as u32);
        let mut out = Vec::with_capacity(text.len() / 4 * 3 + 2);
        for chunk in text.as_bytes().chunks(4) {
            if chunk.len() == 1 {
                return None;
            }
            let mut n = 0;
            for (i, &c) in chunk.iter().enumerate() {
                n |= value(c)? << (18 - 6 * i);
            }
            out.extend_from_slice(&n.to_be_bytes()[1..chunk.len()]);
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> LinkState {
        LinkState {
            device: LinkDevice::Auto,
            inputs: LinkInputs::Sample {
                config: "fast".into(),
                semantic: true,
                masks: SampleMasks::Boxes {
                    reference: [10, 20, 30, 40],
                    query: [1, 2, 3, 4],
                },
            },
            expect: Some(Expected {
                relative_rotation: [[1.0, 0.0, 0.0], [0.0, 0.6, -0.8], [0.0, 0.8, 0.6]],
                loss: 0.162_423,
                backend: "cpu".into(),
            }),
        }
    }

    fn files() -> LinkState {
        let file = |name: &str, bytes| LinkFile {
            url: format!("https://example.org/run/{name}"),
            bytes,
        };
        LinkState {
            inputs: LinkInputs::Files {
                config: "fast".into(),
                semantic: true,
                reference: LinkReference {
                    rgb: file("ref.png", 200_000),
                    depth: file("ref_depth.png", 90_000),
                    unit: 0.001,
                    k: [572.4, 573.6, 325.3, 242.0],
                    object: LinkObject::Box {
                        rect: [100, 80, 70, 110],
                    },
                },
                query: LinkQuery {
                    rgb: file("query.jpg", 150_000),
                    k: None,
                    object: LinkObject::Mask {
                        file: file("query_mask.png", 3_000),
                    },
                },
            },
            ..sample()
        }
    }

    #[test]
    fn a_files_link_names_each_file_and_checks_it() {
        let s = files();
        let hash = s.encode().expect("works");
        assert_eq!(LinkState::decode(&hash, "").expect("works"), s);
        let what: Vec<&str> = s.fetches().iter().map(|f| f.0).collect();
        assert_eq!(
            what,
            [
                "reference RGB",
                "reference depth",
                "query RGB",
                "query mask"
            ]
        );
        let edit = |f: &dyn Fn(&mut LinkReference, &mut LinkQuery)| {
            let mut s = files();
            if let LinkInputs::Files {
                reference, query, ..
            } = &mut s.inputs
            {
                f(reference, query);
            }
            // Written, a link may name http addresses (the page's origin is not known); read, not.
            match s.encode() {
                Ok(hash) => LinkState::decode(&hash, "https://refpose.example")
                    .expect_err("refused")
                    .to_string(),
                Err(e) => e.to_string(),
            }
        };
        let e = edit(&|r, _| r.depth.url = "http://example.org/d.png".into());
        assert!(e.contains("neither https"), "{e}");
        let e = edit(&|r, _| r.unit = 1000.0);
        assert!(e.contains("depth unit"), "{e}");
        let e = edit(&|_, q| q.k = Some([f64::NAN, 1.0, 1.0, 1.0]));
        assert!(e.contains("query K"), "{e}");
        let e = edit(&|_, q| q.rgb.bytes = MAX_FILE_BYTES + 1);
        assert!(e.contains("query RGB is said to be"), "{e}");
        let e = edit(&|r, _| r.object = LinkObject::Box { rect: [0, 0, 0, 5] });
        assert!(e.contains("reference box"), "{e}");
    }

    #[test]
    fn base64url_round_trips_every_length() {
        for n in 0..20u8 {
            let bytes: Vec<u8> = (0..n).map(|i| i.wrapping_mul(97) ^ 0xa5).collect();
            let text = base64url::encode(&bytes);
            assert!(text
                .bytes()
                .all(|c| c.is_ascii_alphanumeric() || c == b'-' || c == b'_'));
            assert_eq!(base64url::decode(&text), Some(bytes));
        }
        assert_eq!(base64url::encode(b"Man"), "TWFu");
        assert_eq!(base64url::decode("TWFu!"), None);
        assert_eq!(base64url::decode("TWFuA"), None);
    }

    #[test]
    fn a_state_round_trips_through_its_hash() {
        let s = sample();
        let hash = s.encode().expect("works");
        assert!(hash.starts_with("r1."), "{hash}");
        assert_eq!(
            LinkState::decode(&format!("#{hash}"), "").expect("works"),
            s
        );
    }

    #[test]
    fn bundle_addresses_are_https_or_the_pages_own() {
        let origin = "http://127.0.0.1:8080";
        let origin = Some(origin);
        assert_eq!(host("https://example.org/a.zip", origin), Ok("example.org"));
        assert_eq!(
            host("http://127.0.0.1:8080/b/a.zip", origin),
            Ok("127.0.0.1:8080")
        );
        // A link is written for a page whose origin is not known yet.
        assert_eq!(
            host("http://127.0.0.1:8080/b/a.zip", None),
            Ok("127.0.0.1:8080")
        );
        assert!(host("ftp://127.0.0.1/a.zip", None).is_err());
        for url in [
            "http://example.org/a.zip",
            "http://127.0.0.1:8080.evil.org/a.zip",
            "https://trusted.org@evil.org/a.zip",
            "javascript:alert(1)",
            "https:///a.zip",
            "https://exa mple.org/",
            "https:\\\\evil.org",
            "/a.zip",
        ] {
            assert!(host(url, origin).is_err(), "{url}");
        }
    }

    #[test]
    fn damaged_or_foreign_links_are_refused_with_the_reason() {
        let hash = sample().encode().expect("works");
        let cut = &hash[..hash.len() / 2];
        let cases = [
            (cut.to_owned(), "cut short"),
            ("r2.AAAA".to_owned(), "version 2"),
            ("x1.AAAA".to_owned(), "does not hold a refpose state"),
            (format!("r1.{}", "A".repeat(MAX_HASH_CHARS)), "at most"),
            ("r1.$$$$".to_owned(), "not base64url"),
        ];
        for (h, expected) in cases {
            let e = LinkState::decode(&h, "").expect_err("refused").to_string();
            assert!(e.contains(expected), "{h}: {e}");
        }
    }

    #[test]
    fn a_states_fields_are_checked() {
        let mut s = sample();
        s.inputs = LinkInputs::Sample {
            config: serde_json::json!({"name": "x"}),
            semantic: false,
            masks: SampleMasks::Gt,
        };
        assert!(s
            .encode()
            .expect_err("refused")
            .to_string()
            .contains("its config"));
        let mut s = sample();
        s.expect.as_mut().expect("works").backend = "a\nb".into();
        assert!(s.encode().is_err());
        let mut s = sample();
        s.inputs = LinkInputs::Bundle {
            url: "https://example.org/run.refpose.zip".into(),
            bytes: MAX_BUNDLE_BYTES + 1,
        };
        assert!(s
            .encode()
            .expect_err("refused")
            .to_string()
            .contains("200 MB"));
        // An unknown field is refused, not ignored.
        let json = br#"{"device":"cpu","inputs":{"kind":"sample","config":"fast","semantic":true,"masks":{"kind":"gt"}},"expect":null,"run":"<script>"}"#;
        let mut z = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::best());
        z.write_all(json).expect("works");
        let hash = format!("r1.{}", base64url::encode(&z.finish().expect("works")));
        let e = LinkState::decode(&hash, "")
            .expect_err("refused")
            .to_string();
        assert!(e.contains("unknown field"), "{e}");
    }
}
