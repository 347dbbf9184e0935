//! The files of a phone capture, read with limits: a ZIP archive held in memory (`.r3d`, a zipped Stray
//! export) or, natively, a folder. Every read states the most bytes it accepts, so a zip bomb or a huge
//! entry is refused before it is expanded.

use super::CaptureError;
use std::io::{Cursor, Read};

/// Most entries an archive may list (a 10-minute Stray capture at 60 fps has about 72,000).
pub const MAX_ENTRIES: usize = 100_000;
/// Most an entry may expand relative to its compressed size (JSON and CSV compress 5-20 times; depth
/// that is already LZFSE-compressed not at all).
pub const MAX_RATIO: u64 = 200;
/// Entries up to this size are not held to [`MAX_RATIO`] (tiny files compress arbitrarily well).
const RATIO_FLOOR: u64 = 1 << 20;

/// Named files of one capture, relative paths with `/`.
pub trait Files {
    /// What the files are, for messages ("run.r3d", "the folder scan/").
    fn describe(&self) -> &str;
    /// Every file's relative path.
    fn names(&self) -> &[String];
    /// The whole content of `name`, refused when it is (or expands to) more than `max_bytes`.
    fn read(&mut self, name: &str, max_bytes: u64) -> Result<Vec<u8>, CaptureError>;
}

fn too_big(what: &str, name: &str, size: u64, max: u64) -> CaptureError {
    CaptureError::Invalid(format!(
        "{what}: {name} is {size} bytes, more than the {max} bytes such a file can hold; the capture is \
         damaged or is not what it claims to be"
    ))
}

/// A ZIP archive in memory.
pub struct Archive {
    name: String,
    zip: zip::ZipArchive<Cursor<Vec<u8>>>,
    names: Vec<String>,
}

impl Archive {
    /// Opens the archive `bytes` (called `name` in messages); refuses archives with more than
    /// [`MAX_ENTRIES`] entries.
    pub fn open(bytes: Vec<u8>, name: &str) -> Result<Self, CaptureError> {
        let bad = |e: zip::result::ZipError| {
            CaptureError::Invalid(format!(
                "{name} is not a readable ZIP archive ({e}); is the file complete? Download or export it again"
            ))
        };
        let zip = zip::ZipArchive::new(Cursor::new(bytes)).map_err(bad)?;
        if zip.len() > MAX_ENTRIES {
            return Err(CaptureError::Invalid(format!(
                "{name} lists {} files, more than the {MAX_ENTRIES} a capture can hold",
                zip.len()
            )));
        }
        let names = zip
            .file_names()
            .map(|n| n.map(|n| n.into_owned()))
            .collect::<Result<Vec<String>, _>>()
            .map_err(bad)?
            .into_iter()
            .filter(|n| !n.ends_with('/'))
            .collect();
        Ok(Self {
            name: name.to_owned(),
            zip,
            names,
        })
    }
}

impl Files for Archive {
    fn describe(&self) -> &str {
        &self.name
    }

    fn names(&self) -> &[String] {
        &self.names
    }

    fn read(&mut self, name: &str, max_bytes: u64) -> Result<Vec<u8>, CaptureError> {
        let archive = self.name.clone();
        let bad = |e: String| {
            CaptureError::Invalid(format!(
                "{archive}: cannot read {name} ({e}); the archive is damaged or incomplete, download or export it again"
            ))
        };
        let mut entry = self.zip.by_name(name).map_err(|e| bad(e.to_string()))?;
        let (size, packed) = (entry.size(), entry.compressed_size());
        if size > max_bytes {
            return Err(too_big(&archive, name, size, max_bytes));
        }
        if size > RATIO_FLOOR && size > MAX_RATIO.saturating_mul(packed) {
            return Err(CaptureError::Invalid(format!(
                "{archive}: {name} expands from {packed} to {size} bytes, more than {MAX_RATIO} times: \
                 refused as a zip bomb"
            )));
        }
        // The declared size bounds the read as well: an entry that lies about its size stops there.
        let mut out = Vec::with_capacity(size as usize);
        (&mut entry)
            .take(size + 1)
            .read_to_end(&mut out)
            .map_err(|e| bad(e.to_string()))?;
        if out.len() as u64 != size {
            return Err(bad(format!(
                "it holds {} bytes where its header says {size}",
                out.len()
            )));
        }
        Ok(out)
    }
}

/// A folder on disk (the command line).
#[cfg(not(target_arch = "wasm32"))]
pub struct Folder {
    root: std::path::PathBuf,
    name: String,
    names: Vec<String>,
}

#[cfg(not(target_arch = "wasm32"))]
impl Folder {
    /// Lists `root` two levels deep (a capture's files and its frame folders).
    pub fn open(root: &std::path::Path) -> Result<Self, CaptureError> {
        let io = |path: &std::path::Path, source| CaptureError::Io {
            path: path.display().to_string(),
            source,
        };
        let mut names = Vec::new();
        for top in std::fs::read_dir(root).map_err(|e| io(root, e))? {
            let top = top.map_err(|e| io(root, e))?;
            let top_name = top.file_name().to_string_lossy().into_owned();
            if top.path().is_dir() {
                for inner in std::fs::read_dir(top.path()).map_err(|e| io(&top.path(), e))? {
                    let inner = inner.map_err(|e| io(&top.path(), e))?;
                    if names.len() >= MAX_ENTRIES {
                        return Err(CaptureError::Invalid(format!(
                            "{} holds more than the {MAX_ENTRIES} files a capture can hold",
                            root.display()
                        )));
                    }
                    names.push(format!(
                        "{top_name}/{}",
                        inner.file_name().to_string_lossy()
                    ));
                }
            } else {
                names.push(top_name);
            }
        }
        names.sort();
        Ok(Self {
            root: root.to_owned(),
            name: format!("the folder {}", root.display()),
            names,
        })
    }
}

#[cfg(not(target_arch = "wasm32"))]
impl Files for Folder {
    fn describe(&self) -> &str {
        &self.name
    }

    fn names(&self) -> &[String] {
        &self.names
    }

    fn read(&mut self, name: &str, max_bytes: u64) -> Result<Vec<u8>, CaptureError> {
        let path = self.root.join(name);
        let io = |source| CaptureError::Io {
            path: path.display().to_string(),
            source,
        };
        let size = std::fs::metadata(&path).map_err(io)?.len();
        if size > max_bytes {
            return Err(too_big(&self.name, name, size, max_bytes));
        }
        std::fs::read(&path).map_err(io)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn zip_of(entries: &[(&str, &[u8])], method: zip::CompressionMethod) -> Vec<u8> {
        let mut w = zip::ZipWriter::new(Cursor::new(Vec::new()));
        let opts = zip::write::SimpleFileOptions::default().compression_method(method);
        for (name, data) in entries {
            w.start_file(*name, opts).expect("entry");
            w.write_all(data).expect("write");
        }
        w.finish().expect("finish").into_inner()
    }

    #[test]
    fn entries_are_read_within_their_limits() {
        let bytes = zip_of(
            &[("a/b.txt", b"hello"), ("c", b"12345678")],
            zip::CompressionMethod::Deflated,
        );
        let mut a = Archive::open(bytes, "t.zip").expect("opens");
        assert_eq!(a.names(), ["a/b.txt", "c"]);
        assert_eq!(a.read("a/b.txt", 5).expect("reads"), b"hello");
        let e = a.read("c", 4).expect_err("too big").to_string();
        assert!(e.contains("more than the 4 bytes"), "{e}");
        let e = a.read("missing", 4).expect_err("absent").to_string();
        assert!(e.contains("cannot read missing"), "{e}");
    }

    #[test]
    fn a_zip_bomb_and_a_truncated_archive_are_refused() {
        let zeros = vec![0u8; 8 << 20];
        let bytes = zip_of(&[("zeros", &zeros)], zip::CompressionMethod::Deflated);
        assert!(bytes.len() < 100_000, "deflate packs zeros tightly");
        let mut a = Archive::open(bytes.clone(), "bomb.zip").expect("opens");
        let e = a.read("zeros", 1 << 30).expect_err("bomb").to_string();
        assert!(e.contains("zip bomb"), "{e}");
        let e = Archive::open(bytes[..bytes.len() / 2].to_vec(), "half.zip")
            .err()
            .expect("truncated")
            .to_string();
        assert!(e.contains("not a readable ZIP"), "{e}");
    }
}
