//! Deterministic mutations of a case: one to four edits of its parts (bit flips, byte overwrites,
//! truncations, splices with another seed, duplicated chunks, grown integer fields, format-aware size
//! fields, JSON numbers and binary floats set to extreme values), or a part removed.

use super::case::Case;
use super::fields;
use refpose::geometry::rotation::SplitMix64;

/// A uniform index below `n` (`n` > 0).
pub(crate) fn below(rng: &mut SplitMix64, n: usize) -> usize {
    (rng.next_u64() % n as u64) as usize
}

fn pick<'a, T>(rng: &mut SplitMix64, items: &'a [T]) -> &'a T {
    &items[below(rng, items.len())]
}

/// Values a length, size or count field is set to: the boundaries decoders get wrong.
const BIG_U32: [u32; 8] = [
    0,
    1,
    0xffff,
    0x1_0000,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_fffe,
    0xffff_ffff,
];

/// Numbers written over a JSON number: out of range, negative, fractional, or not a number at all.
const JSON_TOKENS: [&str; 16] = [
    "0",
    "-1",
    "1e999",
    "-1e999",
    "1e308",
    "4294967296",
    "18446744073709551616",
    "-0",
    "1e-320",
    "0.5",
    "999999999",
    "NaN",
    "null",
    "\"1\"",
    "[]",
    "{}",
];

/// Floats written over an 8-byte slot of a binary part (K values, units).
const FLOATS: [f64; 9] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    1e308,
    -1e308,
    0.0,
    -1.0,
    5e-324,
    1e9,
];

fn flip_bit(data: &mut [u8], rng: &mut SplitMix64) {
    if !data.is_empty() {
        let i = below(rng, data.len());
        data[i] ^= 1 << below(rng, 8);
    }
}

fn overwrite_byte(data: &mut [u8], rng: &mut SplitMix64) {
    if !data.is_empty() {
        let i = below(rng, data.len());
        let values = [0, 1, 0x7f, 0x80, 0xff, rng.next_u64() as u8];
        data[i] = *pick(rng, &values);
    }
}

fn truncate(data: &mut Vec<u8>, rng: &mut SplitMix64) {
    let len = below(rng, data.len() + 1);
    data.truncate(len);
}

/// This part's head followed by another seed's tail.
fn splice(data: &mut Vec<u8>, donor: &[u8], rng: &mut SplitMix64) {
    let cut = below(rng, data.len() + 1);
    data.truncate(cut);
    data.extend_from_slice(&donor[below(rng, donor.len() + 1)..]);
}

fn duplicate_chunk(data: &mut Vec<u8>, rng: &mut SplitMix64) {
    if data.is_empty() {
        return;
    }
    let start = below(rng, data.len());
    let len = 1 + below(rng, (data.len() - start).min(256));
    let chunk = data[start..start + len].to_vec();
    let at = below(rng, data.len() + 1);
    data.splice(at..at, chunk);
}

/// A 16- or 32-bit value anywhere, in either byte order, set large.
fn grow_any_field(data: &mut [u8], rng: &mut SplitMix64) {
    let width = *pick(rng, &[2, 4]);
    if data.len() >= width {
        let field = fields::Field {
            offset: below(rng, data.len() - width + 1),
            width,
            big_endian: rng.next_u64() & 1 == 0,
        };
        field.set(data, *pick(rng, &BIG_U32) >> (32 - 8 * width));
    }
}

/// A size or count field of the part's format set to a boundary value or off by one.
fn grow_format_field(data: &mut [u8], rng: &mut SplitMix64) {
    let found = fields::find(data);
    if found.is_empty() {
        return grow_any_field(data, rng);
    }
    let field = *pick(rng, &found);
    let now = field.get(data);
    let max = u32::MAX >> (32 - 8 * field.width);
    let values = [
        now.wrapping_add(1) & max,
        now.wrapping_sub(1) & max,
        now.saturating_mul(16).min(max),
        *pick(rng, &BIG_U32) & max,
    ];
    field.set(data, *pick(rng, &values));
}

/// A number of a JSON or CSV text replaced by an extreme or ill-typed token.
fn replace_number(data: &mut Vec<u8>, rng: &mut SplitMix64) {
    let is_num = |b: u8| b.is_ascii_digit() || b"-+.eE".contains(&b);
    let starts: Vec<usize> = (0..data.len())
        .filter(|&i| {
            (data[i].is_ascii_digit() || data[i] == b'-') && (i == 0 || !is_num(data[i - 1]))
        })
        .collect();
    if starts.is_empty() {
        return flip_bit(data, rng);
    }
    let start = *pick(rng, &starts);
    let end = (start..data.len())
        .find(|&i| !is_num(data[i]))
        .unwrap_or(data.len());
    let token = pick(rng, &JSON_TOKENS).as_bytes().to_vec();
    data.splice(start..end, token);
}

/// An aligned 8-byte slot set to an extreme float (little-endian, as the harness stores K).
fn extreme_float(data: &mut [u8], rng: &mut SplitMix64) {
    if data.len() >= 8 {
        let at = 8 * below(rng, data.len() / 8);
        data[at..at + 8].copy_from_slice(&pick(rng, &FLOATS).to_le_bytes());
    }
}

fn mutate_part(data: &mut Vec<u8>, donor: &[u8], rng: &mut SplitMix64) {
    match below(rng, 10) {
        0 => flip_bit(data, rng),
        1 => overwrite_byte(data, rng),
        2 => truncate(data, rng),
        3 => splice(data, donor, rng),
        4 => duplicate_chunk(data, rng),
        5 => grow_any_field(data, rng),
        6 | 7 => grow_format_field(data, rng),
        8 => replace_number(data, rng),
        _ => extreme_float(data, rng),
    }
    // Most mutations of a PNG break a CRC, which stops the decoder early: repair them half the time.
    if data.starts_with(fields::PNG_SIGNATURE) && rng.next_u64() & 1 == 0 {
        fields::fix_png_crcs(data);
    }
}

/// A seed of `corpus` with one to four mutations.
pub(crate) fn mutated(corpus: &[Case], rng: &mut SplitMix64) -> Case {
    let mut case = pick(rng, corpus).clone();
    for _ in 0..1 + below(rng, 4) {
        if case.parts.is_empty() {
            break;
        }
        let i = below(rng, case.parts.len());
        // One edit in 16 removes the part, as a missing file.
        if case.parts.len() > 1 && below(rng, 16) == 0 {
            case.parts.remove(i);
            continue;
        }
        let donor_case = pick(rng, corpus);
        let donor = donor_case
            .get(&case.parts[i].0)
            .unwrap_or_else(|| pick(rng, &donor_case.parts).1.as_slice())
            .to_vec();
        mutate_part(&mut case.parts[i].1, &donor, rng);
    }
    case
}
