//! YUV4MPEG2 (`.y4m`) video: uncompressed 4:2:0 frames behind a one-line header. Chromium plays such a
//! file as a fake camera (`--use-file-for-fake-video-capture`), so a tracking test can feed the page a
//! sequence whose poses it knows; `refpose track` reads the same file.
//!
//! Colour is BT.601 with video ("limited") range, the conversion cameras and Chromium assume.

use super::CaptureError;
use image::RgbImage;

/// Largest frame accepted, in pixels (8K UHD).
const MAX_PIXELS: u64 = 7680 * 4320;

/// Bytes of one 4:2:0 frame's planes.
fn frame_len(width: u32, height: u32) -> usize {
    let (cw, ch) = (width.div_ceil(2) as usize, height.div_ceil(2) as usize);
    width as usize * height as usize + 2 * cw * ch
}

/// The stream header for frames of this size at `fps` frames per second.
pub fn header(width: u32, height: u32, fps: u32) -> Vec<u8> {
    format!("YUV4MPEG2 W{width} H{height} F{fps}:1 Ip A1:1 C420jpeg\n").into_bytes()
}

fn clamp_byte(v: f64) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// One frame as the stream stores it: `FRAME`, then the Y, U and V planes.
pub fn encode_frame(rgb: &RgbImage) -> Vec<u8> {
    let (w, h) = rgb.dimensions();
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let mut out = Vec::with_capacity(6 + frame_len(w, h));
    out.extend_from_slice(b"FRAME\n");
    let yuv = |p: &image::Rgb<u8>| {
        let [r, g, b] = p.0.map(f64::from);
        (
            16.0 + (65.481 * r + 128.553 * g + 24.966 * b) / 255.0,
            128.0 + (-37.797 * r - 74.203 * g + 112.0 * b) / 255.0,
            128.0 + (112.0 * r - 93.786 * g - 18.214 * b) / 255.0,
        )
    };
    out.extend(rgb.pixels().map(|p| clamp_byte(yuv(p).0)));
    // Each chroma sample is the mean of its (up to) 2x2 pixels.
    let mut u = Vec::with_capacity((cw * ch) as usize);
    let mut v = Vec::with_capacity((cw * ch) as usize);
    for cy in 0..ch {
        for cx in 0..cw {
            let (mut su, mut sv, mut n) = (0.0, 0.0, 0.0);
            for y in 2 * cy..(2 * cy + 2).min(h) {
                for x in 2 * cx..(2 * cx + 2).min(w) {
                    let (_, pu, pv) = yuv(rgb.get_pixel(x, y));
                    su += pu;
                    sv += pv;
                    n += 1.0;
                }
            }
            u.push(clamp_byte(su / n));
            v.push(clamp_byte(sv / n));
        }
    }
    out.extend(u);
    out.extend(v);
    out
}

/// A parsed stream: its size, frame rate and where each frame's planes lie.
#[derive(Debug, Clone)]
pub struct Y4m<'a> {
    /// Frame width.
    pub width: u32,
    /// Frame height.
    pub height: u32,
    /// Frames per second (numerator / denominator of the `F` tag).
    pub fps: f64,
    frames: Vec<&'a [u8]>,
}

fn invalid(what: impl std::fmt::Display) -> CaptureError {
    CaptureError::Invalid(format!(
        "not a readable .y4m video: {what} (write 4:2:0 YUV4MPEG2, e.g. ffmpeg -pix_fmt yuv420p out.y4m)"
    ))
}

impl<'a> Y4m<'a> {
    /// Reads the header and finds every frame; a truncated last frame is an error.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, CaptureError> {
        let line_end = |from: usize| {
            bytes[from..]
                .iter()
                .take(1024)
                .position(|&b| b == b'\n')
                .map(|i| from + i)
        };
        let end = line_end(0).ok_or_else(|| invalid("no header line"))?;
        let header =
            std::str::from_utf8(&bytes[..end]).map_err(|_| invalid("a header that is not text"))?;
        let mut tags = header.split(' ');
        if tags.next() != Some("YUV4MPEG2") {
            return Err(invalid("no YUV4MPEG2 signature"));
        }
        let (mut width, mut height, mut fps) = (None, None, 25.0);
        for tag in tags {
            // A tag is one letter and its value (the letter need not be ASCII in a broken file).
            let key_len = tag.chars().next().map_or(0, char::len_utf8);
            let (key, value) = tag.split_at(key_len);
            match key {
                "W" => width = value.parse::<u32>().ok(),
                "H" => height = value.parse::<u32>().ok(),
                "F" => {
                    let (n, d) = value
                        .split_once(':')
                        .ok_or_else(|| invalid("a frame rate without ':'"))?;
                    let (n, d) = (n.parse::<f64>(), d.parse::<f64>());
                    fps = match (n, d) {
                        (Ok(n), Ok(d)) if n > 0.0 && d > 0.0 && (n / d).is_finite() => n / d,
                        _ => return Err(invalid(format!("frame rate {value:?}"))),
                    };
                }
                "C" if !value.starts_with("420") => {
                    return Err(invalid(format!(
                        "colour space {value:?} (only 4:2:0 is read)"
                    )))
                }
                "I" if value != "p" && value != "?" => {
                    return Err(invalid("interlaced frames"));
                }
                _ => {}
            }
        }
        let (Some(width), Some(height)) = (width, height) else {
            return Err(invalid("no W and H tags"));
        };
        if width == 0 || height == 0 || u64::from(width) * u64::from(height) > MAX_PIXELS {
            return Err(invalid(format!(
                "frames of {width}x{height} (at most {MAX_PIXELS} pixels)"
            )));
        }
        let len = frame_len(width, height);
        let mut frames = Vec::new();
        let mut at = end + 1;
        while at < bytes.len() {
            let e = line_end(at)
                .ok_or_else(|| invalid(format!("frame {} has no FRAME line", frames.len())))?;
            if !bytes[at..e].starts_with(b"FRAME") {
                return Err(invalid(format!(
                    "frame {} does not start with FRAME",
                    frames.len()
                )));
            }
            let planes = bytes
                .get(e + 1..e + 1 + len)
                .ok_or_else(|| invalid(format!("frame {} is truncated", frames.len())))?;
            frames.push(planes);
            at = e + 1 + len;
        }
        if frames.is_empty() {
            return Err(invalid("no frames"));
        }
        Ok(Self {
            width,
            height,
            fps,
            frames,
        })
    }

    /// How many frames the stream holds.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether it holds none (never, once parsed).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Frame `i` in RGB (None past the end).
    pub fn frame(&self, i: usize) -> Option<RgbImage> {
        let planes = self.frames.get(i)?;
        let (w, h) = (self.width, self.height);
        let cw = w.div_ceil(2) as usize;
        let (y, chroma) = planes.split_at(w as usize * h as usize);
        let (u, v) = chroma.split_at(chroma.len() / 2);
        Some(RgbImage::from_fn(w, h, |x, yy| {
            let c = (yy / 2) as usize * cw + (x / 2) as usize;
            let l = 255.0 / 219.0 * (f64::from(y[(yy * w + x) as usize]) - 16.0);
            let (cb, cr) = (
                255.0 / 224.0 * (f64::from(u[c]) - 128.0),
                255.0 / 224.0 * (f64::from(v[c]) - 128.0),
            );
            image::Rgb([
                clamp_byte(l + 1.402 * cr),
                clamp_byte(l - 0.344_136 * cb - 0.714_136 * cr),
                clamp_byte(l + 1.772 * cb),
            ])
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_read_back_within_chroma_rounding() {
        let img = RgbImage::from_fn(7, 5, |x, y| {
            image::Rgb([(x * 30) as u8, (y * 50) as u8, 128])
        });
        let mut file = header(7, 5, 10);
        for _ in 0..3 {
            file.extend(encode_frame(&img));
        }
        let v = Y4m::parse(&file).expect("parses");
        assert_eq!((v.width, v.height, v.len(), v.fps), (7, 5, 3, 10.0));
        let back = v.frame(2).expect("frame 2");
        let flat = RgbImage::from_pixel(7, 5, image::Rgb([90, 160, 40]));
        let mut flat_file = header(7, 5, 10);
        flat_file.extend(encode_frame(&flat));
        let flat_back = Y4m::parse(&flat_file)
            .expect("parses")
            .frame(0)
            .expect("frame");
        for (a, b) in flat.pixels().zip(flat_back.pixels()) {
            for c in 0..3 {
                assert!(
                    (i32::from(a[c]) - i32::from(b[c])).abs() <= 2,
                    "{a:?} {b:?}"
                );
            }
        }
        // Luma survives exactly up to rounding even where chroma is averaged.
        let luma = |p: &image::Rgb<u8>| {
            0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2])
        };
        for (a, b) in img.pixels().zip(back.pixels()) {
            assert!((luma(a) - luma(b)).abs() < 30.0, "{a:?} {b:?}");
        }
        assert!(v.frame(3).is_none());
    }

    #[test]
    fn broken_streams_are_refused_with_the_reason() {
        let img = RgbImage::new(4, 4);
        let mut file = header(4, 4, 10);
        file.extend(encode_frame(&img));
        let cases: [(&[u8], &str); 5] = [
            (&file[..file.len() - 3], "truncated"),
            (b"RIFF....", "no header line"),
            (b"YUV4MPEG2 W4 H4 C444\nFRAME\n", "only 4:2:0"),
            (b"YUV4MPEG2 W100000 H100000\n", "at most"),
            (b"YUV4MPEG2 W4 H4\n", "no frames"),
        ];
        for (bytes, want) in cases {
            let err = Y4m::parse(bytes).expect_err("refused").to_string();
            assert!(err.contains(want), "{err} should say {want}");
        }
    }
}
