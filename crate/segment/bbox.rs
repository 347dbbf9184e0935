//! The user's box around the object: `x,y,w,h` in pixels of the full image, checked against the image.

use super::SegmentError;

/// Smallest side a box may have, pixels: below it there is too little of the object to model its colours.
pub const MIN_SIDE: u32 = 8;
/// Largest fraction of the image a box may cover: above it nothing outside the box tells the background.
pub const MAX_COVER: f64 = 0.95;

/// A box in pixels: columns `x..x+w`, rows `y..y+h` (the top-left pixel and the size, as BOP's
/// `bbox_visib`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct BoxPx {
    /// Left column.
    pub x: u32,
    /// Top row.
    pub y: u32,
    /// Width in pixels.
    pub w: u32,
    /// Height in pixels.
    pub h: u32,
}

impl std::fmt::Display for BoxPx {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{},{},{},{}", self.x, self.y, self.w, self.h)
    }
}

impl std::str::FromStr for BoxPx {
    type Err = SegmentError;

    /// Parses `x,y,w,h` (integers; spaces allowed around the commas). Only the syntax and the signs are
    /// checked here; [`BoxPx::checked`] checks the box against its image.
    fn from_str(s: &str) -> Result<Self, SegmentError> {
        let bad = |why: String| SegmentError::BadBox(format!("the box {s:?} {why}"));
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if parts.len() != 4 {
            return Err(bad(format!(
                "has {} values: give four integers x,y,w,h (left, top, width, height in pixels)",
                parts.len()
            )));
        }
        let mut v = [0i64; 4];
        for ((o, p), name) in v.iter_mut().zip(&parts).zip(["x", "y", "w", "h"]) {
            *o = p.parse::<i64>().map_err(|_| {
                bad(format!(
                    "has {name} = {p:?}, which is not an integer: give x,y,w,h in whole pixels"
                ))
            })?;
        }
        let [x, y, w, h] = v;
        if x < 0 || y < 0 {
            return Err(bad(format!(
                "starts at ({x}, {y}), left of or above the image: x and y count from the top-left pixel, 0,0"
            )));
        }
        if w <= 0 || h <= 0 {
            return Err(bad(format!(
                "is {w}x{h}: the width and height must be positive (x,y,w,h, not two corners)"
            )));
        }
        let fit = |n: i64| u32::try_from(n).map_err(|_| bad(format!("has {n}, far too large")));
        Ok(BoxPx {
            x: fit(x)?,
            y: fit(y)?,
            w: fit(w)?,
            h: fit(h)?,
        })
    }
}

impl BoxPx {
    /// One past the right column.
    pub fn x1(&self) -> u32 {
        self.x.saturating_add(self.w)
    }

    /// One past the bottom row.
    pub fn y1(&self) -> u32 {
        self.y.saturating_add(self.h)
    }

    /// Whether pixel (x, y) lies inside.
    pub fn contains(&self, x: u32, y: u32) -> bool {
        x >= self.x && x < self.x1() && y >= self.y && y < self.y1()
    }

    /// The centre in pixel coordinates (pixel centres at integers).
    pub fn centre(&self) -> (f64, f64) {
        (
            self.x as f64 + (self.w as f64 - 1.0) / 2.0,
            self.y as f64 + (self.h as f64 - 1.0) / 2.0,
        )
    }

    /// The tight box of a mask's set pixels, or `None` for an empty mask.
    pub fn of_mask(mask: &crate::capture::Mask) -> Option<Self> {
        mask.bbox().map(|(x, y, w, h)| BoxPx { x, y, w, h })
    }

    /// The smallest box holding both.
    pub fn union(&self, other: &BoxPx) -> BoxPx {
        let (x, y) = (self.x.min(other.x), self.y.min(other.y));
        BoxPx {
            x,
            y,
            w: self.x1().max(other.x1()) - x,
            h: self.y1().max(other.y1()) - y,
        }
    }

    /// The box if it can be segmented in a `width` x `height` image, or what is wrong with it and what
    /// to do: it must lie inside the image, be at least [`MIN_SIDE`] pixels a side, and leave some of the
    /// image outside it (the background's colours are learnt there).
    pub fn checked(self, width: u32, height: u32) -> Result<Self, SegmentError> {
        let bad = |why: String| SegmentError::BadBox(format!("the box {self} {why}"));
        if self.w == 0 || self.h == 0 {
            return Err(bad(format!(
                "is {}x{}: the width and height must be positive",
                self.w, self.h
            )));
        }
        if self.x >= width || self.y >= height {
            return Err(bad(format!(
                "starts at ({}, {}), outside the {width}x{height} image: draw it on the object",
                self.x, self.y
            )));
        }
        if self.x1() > width || self.y1() > height {
            return Err(bad(format!(
                "reaches ({}, {}), past the {width}x{height} image's edge: keep it inside the image \
                 (x + w <= {width}, y + h <= {height})",
                self.x1(),
                self.y1()
            )));
        }
        if self.w < MIN_SIDE || self.h < MIN_SIDE {
            return Err(bad(format!(
                "is only {}x{} pixels: draw a box of at least {MIN_SIDE} pixels a side around the whole \
                 object (or use a closer photo)",
                self.w, self.h
            )));
        }
        let cover = (self.w as f64 * self.h as f64) / (width as f64 * height as f64);
        if cover > MAX_COVER {
            return Err(bad(format!(
                "covers {:.0}% of the {width}x{height} image: the background is learnt outside the box, \
                 so draw it around the object only, leaving some background on each side",
                cover * 100.0
            )));
        }
        Ok(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(s: &str, w: u32, h: u32) -> String {
        match s.parse::<BoxPx>().and_then(|b| b.checked(w, h)) {
            Ok(b) => panic!("{s} accepted as {b}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn boxes_parse_and_bad_ones_say_what_is_wrong() {
        let b: BoxPx = " 10, 20,30 ,40".parse().expect("valid");
        assert_eq!(
            b,
            BoxPx {
                x: 10,
                y: 20,
                w: 30,
                h: 40
            }
        );
        assert_eq!(b.to_string(), "10,20,30,40");
        assert_eq!(b.checked(100, 100).expect("inside"), b);
        assert!(err("1,2,3", 100, 100).contains("3 values"));
        assert!(err("1,2,a,4", 100, 100).contains("not an integer"));
        assert!(err("1,2,3.5,4", 100, 100).contains("not an integer"));
        assert!(err("-1,2,30,40", 100, 100).contains("left of or above"));
        assert!(err("1,2,0,40", 100, 100).contains("must be positive"));
        assert!(err("1,2,-5,40", 100, 100).contains("must be positive"));
        assert!(err("100,2,10,10", 100, 100).contains("outside the 100x100 image"));
        assert!(err("95,2,10,10", 100, 100).contains("past the 100x100 image's edge"));
        assert!(err("5,5,4,40", 100, 100).contains("at least 8 pixels"));
        assert!(err("0,0,100,100", 100, 100).contains("covers 100%"));
        assert!(err("1,2,99999999999,4", 100, 100).contains("too large"));
    }

    #[test]
    fn union_and_centre() {
        let a = BoxPx {
            x: 2,
            y: 2,
            w: 4,
            h: 4,
        };
        let b = BoxPx {
            x: 5,
            y: 0,
            w: 4,
            h: 3,
        };
        assert_eq!(
            a.union(&b),
            BoxPx {
                x: 2,
                y: 0,
                w: 7,
                h: 6
            }
        );
        assert_eq!(a.centre(), (3.5, 3.5));
        assert!(a.contains(5, 5) && !a.contains(6, 5));
    }
}
