//! Where the length, size and count fields of the formats the decoders read sit in a file, so that the
//! mutator can grow them: PNG chunk lengths and IHDR dimensions, JPEG segment lengths and SOF
//! dimensions, ZIP local/central header sizes and entry counts, LZFSE block sizes.

/// An unsigned integer field inside a file.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Field {
    pub(crate) offset: usize,
    /// 2 or 4 bytes.
    pub(crate) width: usize,
    pub(crate) big_endian: bool,
}

impl Field {
    fn new(offset: usize, width: usize, big_endian: bool) -> Self {
        Self {
            offset,
            width,
            big_endian,
        }
    }

    pub(crate) fn get(&self, data: &[u8]) -> u32 {
        let bytes = &data[self.offset..self.offset + self.width];
        let push = |v: u32, b: &u8| v << 8 | u32::from(*b);
        if self.big_endian {
            bytes.iter().fold(0, push)
        } else {
            bytes.iter().rev().fold(0, push)
        }
    }

    pub(crate) fn set(&self, data: &mut [u8], v: u32) {
        let all = v.to_be_bytes();
        let be = &all[4 - self.width..];
        let dst = &mut data[self.offset..self.offset + self.width];
        if self.big_endian {
            dst.copy_from_slice(be);
        } else {
            dst.iter_mut()
                .zip(be.iter().rev())
                .for_each(|(d, s)| *d = *s);
        }
    }
}

pub(crate) const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";

/// Each PNG chunk as (offset of its length field, data length), while the chunks fit in `data`.
fn png_chunks(data: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut at = PNG_SIGNATURE.len();
    while data.starts_with(PNG_SIGNATURE) && at + 12 <= data.len() {
        let len = Field::new(at, 4, true).get(data) as usize;
        if at + 12 + len > data.len() {
            break;
        }
        out.push((at, len));
        at += 12 + len;
    }
    out
}

/// Rewrites every whole chunk's CRC, so that a mutated chunk reaches the code behind the CRC check.
pub(crate) fn fix_png_crcs(data: &mut [u8]) {
    for (at, len) in png_chunks(data) {
        let mut crc = flate2::Crc::new();
        crc.update(&data[at + 4..at + 8 + len]);
        data[at + 8 + len..at + 12 + len].copy_from_slice(&crc.sum().to_be_bytes());
    }
}

fn png_fields(data: &[u8], out: &mut Vec<Field>) {
    for (at, len) in png_chunks(data) {
        out.push(Field::new(at, 4, true));
        if &data[at + 4..at + 8] == b"IHDR" && len >= 8 {
            out.push(Field::new(at + 8, 4, true));
            out.push(Field::new(at + 12, 4, true));
        }
    }
}

/// Segment lengths after every marker that has one, and the frame size of SOF markers.
fn jpeg_fields(data: &[u8], out: &mut Vec<Field>) {
    if !data.starts_with(&[0xff, 0xd8]) {
        return;
    }
    for at in 2..data.len().saturating_sub(8) {
        let marker = data[at + 1];
        if data[at] != 0xff || !(0xc0..=0xfe).contains(&marker) || (0xd0..=0xd9).contains(&marker) {
            continue;
        }
        out.push(Field::new(at + 2, 2, true));
        let sof = (0xc0..=0xcf).contains(&marker) && ![0xc4, 0xc8, 0xcc].contains(&marker);
        if sof {
            out.push(Field::new(at + 5, 2, true));
            out.push(Field::new(at + 7, 2, true));
        }
    }
}

/// A record's signature and its little-endian fields as (offset from the signature, width).
type Record = (&'static [u8], &'static [(usize, usize)]);

/// ZIP records' size and count fields.
const ZIP_RECORDS: [Record; 3] = [
    // Local file header: compressed and uncompressed sizes, name and extra lengths.
    (b"PK\x03\x04", &[(18, 4), (22, 4), (26, 2), (28, 2)]),
    // Central directory header: sizes, name/extra/comment lengths, the local header's offset.
    (
        b"PK\x01\x02",
        &[(20, 4), (24, 4), (28, 2), (30, 2), (32, 2), (42, 4)],
    ),
    // End of central directory: entry counts, directory size and offset, comment length.
    (b"PK\x05\x06", &[(8, 2), (10, 2), (12, 4), (16, 4), (20, 2)]),
];

/// LZFSE block magics and the offsets of their size fields (raw bytes, payload bytes).
const LZFSE_BLOCKS: [Record; 3] = [
    (b"bvx-", &[(4, 4)]),
    (b"bvxn", &[(4, 4), (8, 4), (12, 4)]),
    (b"bvx2", &[(4, 4), (8, 4), (12, 4)]),
];

fn little_endian_records(data: &[u8], records: &[Record], out: &mut Vec<Field>) {
    for (magic, fields) in records {
        let starts = data.windows(magic.len()).enumerate();
        for (at, _) in starts.filter(|(_, w)| w == magic) {
            out.extend(
                fields
                    .iter()
                    .filter(|(off, w)| at + off + w <= data.len())
                    .map(|&(off, w)| Field::new(at + off, w, false)),
            );
        }
    }
}

/// The size and count fields found in `data`, of whichever of the formats it holds.
pub(crate) fn find(data: &[u8]) -> Vec<Field> {
    let mut out = Vec::new();
    png_fields(data, &mut out);
    jpeg_fields(data, &mut out);
    little_endian_records(data, &ZIP_RECORDS, &mut out);
    little_endian_records(data, &LZFSE_BLOCKS, &mut out);
    out
}
