//! Object crops: the image is cut around the object's mask box and K follows by the same affine.
//!
//! Two levels in both modes: crop 1 for the mesh and the features, crop 2 for rendering and the loss.
//! Paper protocol (DESIGN.md §1 step 2): crop 1 is S x S, crop 2 480 x 360. Product mode: squares of side
//! 1.5 * max(w, h) around the mask box, so a tall object is never cut off.

use crate::capture::{DepthMap, Frame, Mask, Plane};
use crate::geometry::{Affine2, Intrinsics};
use glam::DVec2;
use thiserror::Error;

/// Width and height of the paper's crop 2, where rendering and the loss happen.
pub const PAPER_LOSS_SIZE: (u32, u32) = (480, 360);

/// Side of the product mode's crop 2: about the paper's pixel count (416^2 vs 480 x 360), square.
pub const PRODUCT_LOSS_SIDE: u32 = 416;

/// Largest side of the product mode's crop 1: the mesh has one vertex per crop-1 pixel of the object, so
/// a phone capture's 2000-pixel object is brought down to at most this.
pub const PRODUCT_MESH_SIDE: u32 = 640;

/// An RGB image with channels in [0, 1].
pub type Rgb = Plane<[f32; 3]>;

/// Why a crop cannot be made.
#[derive(Debug, Error)]
pub enum CropError {
    /// The mask has no set pixel.
    #[error("the object mask of {0} is empty: give a mask with the object's pixels set (> 0)")]
    EmptyMask(String),
    /// The mask does not match the image size.
    #[error("the mask of {what} is {mask:?} but the image is {image:?}: masks must be aligned with the image")]
    Misaligned {
        /// The frame.
        what: String,
        /// Mask size.
        mask: (u32, u32),
        /// Image size.
        image: (u32, u32),
    },
}

/// One crop of a frame.
#[derive(Debug, Clone)]
pub struct Crop {
    /// Masked RGB (background black).
    pub rgb: Rgb,
    /// The RGB before this crop's mask was applied: the object among its surroundings for a crop cut from
    /// the frame (a crop cut from another crop, as the paper's crop 2, has that crop's black background).
    pub context: Rgb,
    /// The object mask (warped, then thresholded at > 0).
    pub mask: Mask,
    /// Depth in metres where the frame had depth (0 = invalid).
    pub depth: Option<DepthMap>,
    /// Intrinsics of the crop.
    pub k: Intrinsics,
    /// Original-image pixel -> crop pixel.
    pub from_frame: Affine2,
}

/// The two crop levels of a frame.
#[derive(Debug, Clone)]
pub struct Crops {
    /// Mesh and features (paper: S x S crop of box1; product: a square at the image's scale).
    pub crop1: Crop,
    /// Rendering and loss (paper: 480 x 360 from crop 1; product: 416 x 416).
    pub crop2: Crop,
}

impl Crops {
    /// The crop-1 -> crop-2 affine (both crops know their map from the frame).
    pub fn crop1_to_crop2(&self) -> Affine2 {
        let (a1, a2) = (self.crop1.from_frame, self.crop2.from_frame);
        let scale = a2.scale / a1.scale;
        Affine2 {
            scale,
            offset: a2.offset - scale * a1.offset,
        }
    }
}

/// An 8-bit RGB image as floats in [0, 1].
pub fn rgb_of(img: &image::RgbImage) -> Rgb {
    let (w, h) = img.dimensions();
    let mut out = Rgb::new(w, h);
    for (o, p) in out.data.iter_mut().zip(img.pixels()) {
        *o = p.0.map(|c| c as f32 / 255.0);
    }
    out
}

fn checked_bbox(frame: &Frame) -> Result<(u32, u32, u32, u32), CropError> {
    if (frame.mask.width, frame.mask.height) != frame.rgb.dimensions() {
        return Err(CropError::Misaligned {
            what: frame.provenance.clone(),
            mask: (frame.mask.width, frame.mask.height),
            image: frame.rgb.dimensions(),
        });
    }
    frame
        .mask
        .bbox()
        .ok_or_else(|| CropError::EmptyMask(frame.provenance.clone()))
}

/// The paper's crop chain.
pub fn paper_crops(frame: &Frame) -> Result<Crops, CropError> {
    let (x0, y0, w, h) = checked_bbox(frame)?;
    let m = (0.5 * w.max(h) as f64) as i64;
    let (x0, y0, w, h) = (x0 as i64, y0 as i64, w as i64, h as i64);
    let box1 = [x0 - m, y0 - m, x0 + w + m, y0 + h + m];
    let (w1, h1) = ((box1[2] - box1[0]) as u32, (box1[3] - box1[1]) as u32);
    let s = w1.max(h1);
    // Crop 1: box1 onto S x S, scale from the box width only, centre to centre.
    let a1 = Affine2::centre_to_centre(
        DVec2::new(
            (box1[0] + box1[2]) as f64 / 2.0,
            (box1[1] + box1[3]) as f64 / 2.0,
        ),
        DVec2::splat(s as f64 / 2.0),
        s as f64 / w1 as f64,
    );
    let crop1 = warp_frame(
        &rgb_of(&frame.rgb),
        &frame.mask,
        frame.depth.as_ref(),
        &frame.k,
        &a1,
        s,
        s,
    );
    // Crop 2: [0, 0, W1, H1] of crop 1 onto 480 x 360 with scale 480 / W1.
    let (w2, h2) = PAPER_LOSS_SIZE;
    let a2 = Affine2::centre_to_centre(
        DVec2::new(w1 as f64 / 2.0, h1 as f64 / 2.0),
        DVec2::new(w2 as f64 / 2.0, h2 as f64 / 2.0),
        w2 as f64 / w1 as f64,
    );
    let mut crop2 = warp_frame(&crop1.rgb, &crop1.mask, None, &crop1.k, &a2, w2, h2);
    crop2.from_frame = a2.after(&a1);
    Ok(Crops { crop1, crop2 })
}

/// Product mode: crop 1 at the image's scale (at most [`PRODUCT_MESH_SIDE`]) and crop 2 at
/// [`PRODUCT_LOSS_SIDE`], both straight from the frame (one resampling each).
pub fn product_crops(frame: &Frame) -> Result<Crops, CropError> {
    let bbox = checked_bbox(frame)?;
    let native = (1.5 * bbox.2.max(bbox.3) as f64).ceil() as u32;
    let rgb = rgb_of(&frame.rgb);
    Ok(Crops {
        crop1: square_crop(frame, &rgb, bbox, native.min(PRODUCT_MESH_SIDE)),
        crop2: square_crop(frame, &rgb, bbox, PRODUCT_LOSS_SIDE),
    })
}

/// Product mode: a square of side 1.5 * max(w, h) around the mask box centre, warped to `side` x `side`.
pub fn product_crop(frame: &Frame, side: u32) -> Result<Crop, CropError> {
    product_crop_with(frame, &rgb_of(&frame.rgb), side)
}

/// [`product_crop`] of a frame whose RGB is already at hand in floats (`rgb`), as a tracker cuts many
/// crops from one frame.
pub fn product_crop_with(frame: &Frame, rgb: &Rgb, side: u32) -> Result<Crop, CropError> {
    Ok(square_crop(frame, rgb, checked_bbox(frame)?, side))
}

/// The product crop of a frame whose RGB (`rgb`, in [0, 1]) and mask box are already at hand.
fn square_crop(frame: &Frame, rgb: &Rgb, (x0, y0, w, h): (u32, u32, u32, u32), side: u32) -> Crop {
    let box_side = 1.5 * w.max(h) as f64;
    let centre = DVec2::new(x0 as f64 + w as f64 / 2.0, y0 as f64 + h as f64 / 2.0);
    let a = Affine2::centre_to_centre(
        centre,
        DVec2::splat(side as f64 / 2.0),
        side as f64 / box_side,
    );
    warp_frame(
        rgb,
        &frame.mask,
        frame.depth.as_ref(),
        &frame.k,
        &a,
        side,
        side,
    )
}

fn warp_frame(
    rgb: &Rgb,
    mask: &Mask,
    depth: Option<&DepthMap>,
    k: &Intrinsics,
    a: &Affine2,
    width: u32,
    height: u32,
) -> Crop {
    let mask = warp_mask(mask, a, width, height);
    let context = warp_rgb(rgb, a, width, height);
    let mut rgb = context.clone();
    for (p, &m) in rgb.data.iter_mut().zip(&mask.data) {
        if !m {
            *p = [0.0; 3];
        }
    }
    Crop {
        rgb,
        context,
        depth: depth.map(|d| warp_depth(d, a, width, height)),
        mask,
        k: k.warped(a, width, height),
        from_frame: *a,
    }
}

/// The four bilinear taps of destination pixel (x, y): source coordinates and weights; taps outside
/// the source get weight 0 (black border).
fn taps(a: &Affine2, src_w: u32, src_h: u32, x: u32, y: u32) -> [((u32, u32), f32); 4] {
    let s = a.invert(DVec2::new(x as f64, y as f64));
    let (fx, fy) = (s.x.floor(), s.y.floor());
    let (ax, ay) = ((s.x - fx) as f32, (s.y - fy) as f32);
    let mut out = [((0, 0), 0.0); 4];
    for (i, (dx, dy, wgt)) in [
        (0, 0, (1.0 - ax) * (1.0 - ay)),
        (1, 0, ax * (1.0 - ay)),
        (0, 1, (1.0 - ax) * ay),
        (1, 1, ax * ay),
    ]
    .into_iter()
    .enumerate()
    {
        let (sx, sy) = (fx as i64 + dx, fy as i64 + dy);
        if sx >= 0 && sy >= 0 && sx < src_w as i64 && sy < src_h as i64 && wgt > 0.0 {
            out[i] = ((sx as u32, sy as u32), wgt);
        }
    }
    out
}

/// Bilinear warp of an RGB image (destination pixel (x, y) samples the source at a^-1(x, y)).
pub fn warp_rgb(src: &Rgb, a: &Affine2, width: u32, height: u32) -> Rgb {
    let mut out = Rgb::new(width, height);
    for y in 0..height {
        for x in 0..width {
            let mut acc = [0.0f32; 3];
            for ((sx, sy), w) in taps(a, src.width, src.height, x, y) {
                let p = src.get(sx, sy);
                for c in 0..3 {
                    acc[c] += w * p[c];
                }
            }
            out.set(x, y, acc);
        }
    }
    out
}

/// Bilinear warp of a mask, thresholded at > 0.
pub fn warp_mask(src: &Mask, a: &Affine2, width: u32, height: u32) -> Mask {
    let mut out = Mask::new(width, height);
    for y in 0..height {
        for x in 0..width {
            let v: f32 = taps(a, src.width, src.height, x, y)
                .iter()
                .filter(|((sx, sy), _)| src.get(*sx, *sy))
                .map(|(_, w)| w)
                .sum();
            out.set(x, y, v > 0.0);
        }
    }
    out
}

/// Bilinear warp of depth where every contributing tap is valid; 0 elsewhere, so object edges never get
/// depths blended with the invalid background.
pub fn warp_depth(src: &DepthMap, a: &Affine2, width: u32, height: u32) -> DepthMap {
    let mut out = DepthMap::new(width, height);
    for y in 0..height {
        for x in 0..width {
            let t = taps(a, src.width, src.height, x, y);
            let mut acc = 0.0;
            let mut total = 0.0;
            let mut all_valid = true;
            for ((sx, sy), w) in t {
                if w > 0.0 {
                    let z = src.get(sx, sy);
                    all_valid &= z > 0.0;
                    acc += w * z;
                    total += w;
                }
            }
            if all_valid && total > 0.999 {
                out.set(x, y, acc / total);
            }
        }
    }
    out
}
