//! The two file formats refpose writes itself, with only what its files need: PNG (8-bit grey or RGB,
//! rows unfiltered, zlib-compressed) and ZIP (entries stored or deflated, no ZIP64). The browser's wasm
//! writes reproduction bundles with them, so it carries no general encoders (the png and zip crates'
//! writers were 0.19 MB of it).

use std::io::Write;

/// A PNG's pixel layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PngColour {
    /// One byte per pixel.
    Grey,
    /// Three bytes per pixel.
    Rgb,
}

impl PngColour {
    fn channels(self) -> usize {
        match self {
            PngColour::Grey => 1,
            PngColour::Rgb => 3,
        }
    }

    /// The colour type of the PNG header.
    fn code(self) -> u8 {
        match self {
            PngColour::Grey => 0,
            PngColour::Rgb => 2,
        }
    }
}

/// The PNG of `pixels` (rows top to bottom, `width` x `height` x the colour's channels).
pub fn png(width: u32, height: u32, colour: PngColour, pixels: &[u8]) -> Result<Vec<u8>, String> {
    let row = width as usize * colour.channels();
    if width == 0 || height == 0 || pixels.len() != row * height as usize {
        return Err(format!(
            "a {width}x{height} picture of {} byte(s) per pixel cannot hold {} bytes",
            colour.channels(),
            pixels.len()
        ));
    }
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    for line in pixels.chunks_exact(row) {
        // Filter type 0 (none) before each row.
        z.write_all(&[0])
            .and_then(|()| z.write_all(line))
            .map_err(|e| e.to_string())?;
    }
    let idat = z.finish().map_err(|e| e.to_string())?;
    let mut ihdr = Vec::with_capacity(13);
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, colour.code(), 0, 0, 0]);
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    for (kind, data) in [
        (b"IHDR", &ihdr[..]),
        (b"IDAT", &idat[..]),
        (b"IEND", &[][..]),
    ] {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let start = out.len();
        out.extend_from_slice(kind);
        out.extend_from_slice(data);
        let crc = crc32fast::hash(&out[start..]);
        out.extend_from_slice(&crc.to_be_bytes());
    }
    Ok(out)
}

/// One file of a ZIP.
pub struct ZipEntry<'a> {
    /// Its name (UTF-8).
    pub name: &'a str,
    /// Its bytes.
    pub data: &'a [u8],
    /// Deflate it (else stored: for bytes compressed already, such as PNGs).
    pub deflate: bool,
}

/// The ZIP of `entries`: local headers, then the central directory and its end record, as every
/// reader takes them. Each entry and the whole must stay under 4 GiB (no ZIP64).
pub fn zip(entries: &[ZipEntry<'_>]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut central = Vec::new();
    let small = |n: usize, what: &str| {
        u32::try_from(n).map_err(|_| format!("{what} is 4 GiB or more: a refpose ZIP holds less"))
    };
    for e in entries {
        let packed = if e.deflate {
            let mut z =
                flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::default());
            z.write_all(e.data).map_err(|err| err.to_string())?;
            z.finish().map_err(|err| err.to_string())?
        } else {
            e.data.to_vec()
        };
        let name = e.name.as_bytes();
        let fields = |h: &mut Vec<u8>| -> Result<(), String> {
            // Version 2.0, UTF-8 names, the method, time 0 of 1980-01-01, CRC, sizes, name length, no extra.
            h.extend_from_slice(&20u16.to_le_bytes());
            h.extend_from_slice(&0x0800u16.to_le_bytes());
            h.extend_from_slice(&(if e.deflate { 8u16 } else { 0 }).to_le_bytes());
            h.extend_from_slice(&0u16.to_le_bytes());
            h.extend_from_slice(&0x21u16.to_le_bytes());
            h.extend_from_slice(&crc32fast::hash(e.data).to_le_bytes());
            h.extend_from_slice(&small(packed.len(), e.name)?.to_le_bytes());
            h.extend_from_slice(&small(e.data.len(), e.name)?.to_le_bytes());
            h.extend_from_slice(&(name.len() as u16).to_le_bytes());
            h.extend_from_slice(&0u16.to_le_bytes());
            Ok(())
        };
        let offset = small(out.len(), "the archive")?;
        out.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        fields(&mut out)?;
        out.extend_from_slice(name);
        out.extend_from_slice(&packed);
        central.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        central.extend_from_slice(&20u16.to_le_bytes()); // made by: version 2.0
        fields(&mut central)?;
        // No comment, disk 0, no internal or external attributes, then where the local header is.
        central.extend_from_slice(&[0; 10]);
        central.extend_from_slice(&offset.to_le_bytes());
        central.extend_from_slice(name);
    }
    let count = u16::try_from(entries.len()).map_err(|_| "more than 65535 entries".to_string())?;
    let directory_at = small(out.len(), "the archive")?;
    let directory_size = small(central.len(), "the directory")?;
    out.extend_from_slice(&central);
    out.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    out.extend_from_slice(&[0; 4]); // disk 0, the directory on disk 0
    out.extend_from_slice(&count.to_le_bytes());
    out.extend_from_slice(&count.to_le_bytes());
    out.extend_from_slice(&directory_size.to_le_bytes());
    out.extend_from_slice(&directory_at.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    #[test]
    fn pngs_decode_to_their_pixels() {
        let rgb: Vec<u8> = (0..5 * 3 * 3).map(|i| (i * 17) as u8).collect();
        let back = image::load_from_memory(&png(5, 3, PngColour::Rgb, &rgb).expect("png"))
            .expect("decodes");
        assert_eq!(back.to_rgb8().into_raw(), rgb);
        let grey = [0, 255, 7, 9];
        let back = image::load_from_memory(&png(2, 2, PngColour::Grey, &grey).expect("png"))
            .expect("decodes");
        assert_eq!(back.to_luma8().into_raw(), grey);
        assert!(png(2, 2, PngColour::Rgb, &grey).is_err());
    }

    #[test]
    fn zips_read_back_entry_by_entry() {
        let big = vec![42u8; 10_000];
        let bytes = zip(&[
            ZipEntry {
                name: "a.json",
                data: b"{}",
                deflate: true,
            },
            ZipEntry {
                name: "dir/b.bin",
                data: &big,
                deflate: true,
            },
            ZipEntry {
                name: "c.png",
                data: b"stored",
                deflate: false,
            },
        ])
        .expect("zip");
        assert!(bytes.len() < 1000, "deflated: {} bytes", bytes.len());
        let mut a = ::zip::ZipArchive::new(std::io::Cursor::new(bytes)).expect("reads");
        for (name, want) in [
            ("a.json", &b"{}"[..]),
            ("dir/b.bin", &big),
            ("c.png", b"stored"),
        ] {
            let mut got = Vec::new();
            a.by_name(name)
                .expect(name)
                .read_to_end(&mut got)
                .expect("entry");
            assert_eq!(got, want, "{name}");
        }
    }
}
