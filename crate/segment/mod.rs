//! Object masks from a user's box: the reference (RGB-D) from depth (optionally refined on colour), the
//! query (RGB) by a box-initialised GrabCut. Both take optional hints: include/exclude strokes (definite labels) and
//! a foreground prior map (for example the similarity of the query's semantic features to the
//! reference's foreground).
//!
//! Everything runs on a working grid of the box plus a margin, at most [`SegmentOptions::max_side`] pixels
//! a side ([`region`]), so a phone photo costs what a BOP image does; the mask comes back at full
//! resolution.

pub mod bbox;
pub mod depth;
pub mod gmm;
pub mod grabcut;
pub mod maxflow;
pub mod morph;
pub mod plane;
pub mod region;
pub mod semantic;

pub use bbox::BoxPx;
pub use depth::DepthOptions;
pub use grabcut::GrabCutOptions;
pub use plane::PlaneFit;
pub use semantic::PriorOptions;

use crate::capture::{CaptureError, DepthMap, Mask, Plane};
use crate::geometry::Intrinsics;
use grabcut::Label;
use region::Region;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why no mask came out, and what to do.
#[derive(Debug, Error)]
pub enum SegmentError {
    /// The box is malformed or does not fit the image.
    #[error("{0}")]
    BadBox(String),
    /// Strokes or the prior map do not fit the image.
    #[error("{0}")]
    BadHints(String),
    /// The reference's depth is missing where the box is.
    #[error("{0}")]
    NoDepth(String),
    /// The segmentation found nothing.
    #[error("{0}")]
    Empty(String),
}

impl From<SegmentError> for CaptureError {
    fn from(e: SegmentError) -> Self {
        CaptureError::Invalid(e.to_string())
    }
}

impl From<SegmentError> for crate::Error {
    fn from(e: SegmentError) -> Self {
        crate::Error::Capture(e.into())
    }
}

/// What the user adds to the box, all at the image's resolution.
#[derive(Debug, Clone, Default)]
pub struct Hints {
    /// Pixels marked as object (definite foreground; the box grows to hold them).
    pub include: Option<Mask>,
    /// Pixels marked as not object (definite background; wins where both are marked).
    pub exclude: Option<Mask>,
    /// Foreground probability per pixel in [0, 1], weighed by [`GrabCutOptions::prior_weight`].
    pub prior: Option<Plane<f32>>,
}

impl Hints {
    /// No hints: the box alone.
    pub fn none() -> Self {
        Self::default()
    }

    fn check(&self, width: u32, height: u32) -> Result<(), SegmentError> {
        let sizes = [
            (
                "include strokes",
                self.include.as_ref().map(|m| (m.width, m.height)),
            ),
            (
                "exclude strokes",
                self.exclude.as_ref().map(|m| (m.width, m.height)),
            ),
            (
                "foreground prior",
                self.prior.as_ref().map(|m| (m.width, m.height)),
            ),
        ];
        for (what, size) in sizes {
            if let Some((w, h)) = size.filter(|&s| s != (width, height)) {
                return Err(SegmentError::BadHints(format!(
                    "the {what} are {w}x{h} but the image is {width}x{height}: draw them on the image itself"
                )));
            }
        }
        if let Some(p) = &self.prior {
            if let Some(v) = p.data.iter().find(|v| !(0.0..=1.0).contains(*v)) {
                return Err(SegmentError::BadHints(format!(
                    "the foreground prior holds {v}: it must be a probability in [0, 1]"
                )));
            }
        }
        Ok(())
    }
}

/// Settings of both segmentations (printed with a result, so it can be reproduced). The defaults are the
/// best measured on LM-O scene 2 (`tests/segment.rs`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SegmentOptions {
    /// Longest side of the working grid, pixels.
    pub max_side: u32,
    /// Margin around the box, as a fraction of its longer side (the background's colours come from it).
    pub margin: f64,
    /// Holes of the mask up to this fraction of its area are filled.
    pub max_hole: f64,
    /// The query's colour segmentation.
    pub query: GrabCutOptions,
    /// A query cut that keeps less than this fraction of the box is redone with half the smoothness
    /// weight, up to `retries` times (in clutter the boundary's cost can outweigh weak colour evidence).
    pub min_fill: f64,
    /// How many times a too small query cut is redone.
    pub retries: u32,
    /// The reference's depth segmentation.
    pub depth: DepthOptions,
    /// Refine the reference's depth mask on colour. Off by default: on LM-O it lowers the IoU against
    /// the visible masks (rendered depth: 0.998 -> 0.936 median; sensor depth: 0.823 -> 0.841 on 5).
    pub refine_reference: bool,
    /// The colour refinement of the reference's depth mask.
    pub reference: GrabCutOptions,
}

impl Default for SegmentOptions {
    fn default() -> Self {
        Self {
            max_side: 200,
            margin: 0.5,
            max_hole: 0.02,
            query: GrabCutOptions::default(),
            min_fill: 0.1,
            retries: 2,
            depth: DepthOptions::default(),
            refine_reference: false,
            reference: GrabCutOptions::default(),
        }
    }
}

/// A mask and how it was found.
#[derive(Debug, Clone)]
pub struct Segmentation {
    /// The object's pixels at the image's resolution.
    pub mask: Mask,
    /// The box the segmentation worked in (the user's box grown to hold the include strokes).
    pub bbox: BoxPx,
    /// The reference's supporting plane, where depth showed one.
    pub plane: Option<PlaneFit>,
    /// Pixels of the working grid the depth segmentation gave the object (0 for a query).
    pub depth_pixels: usize,
}

/// The working grid and its inputs for one image and box.
struct Prepared {
    region: Region,
    object: BoxPx,
    in_box: Vec<bool>,
    colours: Vec<gmm::Colour>,
    include: Vec<bool>,
    exclude: Vec<bool>,
    prior: Option<Vec<f32>>,
}

fn prepare(
    rgb: &image::RgbImage,
    bbox: BoxPx,
    hints: &Hints,
    o: &SegmentOptions,
) -> Result<Prepared, SegmentError> {
    let (w, h) = rgb.dimensions();
    let bbox = bbox.checked(w, h)?;
    hints.check(w, h)?;
    let object = match hints.include.as_ref().and_then(BoxPx::of_mask) {
        Some(strokes) => bbox.union(&strokes),
        None => bbox,
    };
    let region = Region::around(&object, w, h, o.margin, o.max_side);
    let none = || vec![false; region.len()];
    Ok(Prepared {
        in_box: region.inside(&object),
        colours: region.colours(rgb),
        include: hints.include.as_ref().map_or_else(none, |m| region.any(m)),
        exclude: hints.exclude.as_ref().map_or_else(none, |m| region.any(m)),
        prior: hints.prior.as_ref().map(|p| region.averaged(p)),
        region,
        object,
    })
}

impl Prepared {
    /// Strokes over the labels: exclude wins over include.
    fn strokes(&self, labels: &mut [Label]) {
        for ((l, &inc), &exc) in labels.iter_mut().zip(&self.include).zip(&self.exclude) {
            if exc {
                *l = Label::Bg;
            } else if inc {
                *l = Label::Fg;
            }
        }
    }

    /// GrabCut from `labels` (redone with half the smoothness while it keeps less than `min_fill` of
    /// the box), then one component (the one holding most of `seeds`) with its small holes filled.
    fn cut(
        &self,
        mut labels: Vec<Label>,
        seeds: Option<&[bool]>,
        extra_prior: Option<Vec<f32>>,
        (mut gc, min_fill, retries): (GrabCutOptions, f64, u32),
        o: &SegmentOptions,
    ) -> Result<Vec<bool>, SegmentError> {
        self.strokes(&mut labels);
        let prior = match (&self.prior, extra_prior) {
            (None, p) => p,
            (Some(user), None) => Some(user.clone()),
            (Some(user), Some(extra)) => {
                Some(user.iter().zip(&extra).map(|(&a, &b)| both(a, b)).collect())
            }
        };
        let (w, h) = (self.region.gw as usize, self.region.gh as usize);
        let box_area = self.in_box.iter().filter(|&&b| b).count() as f64;
        let initial = labels.clone();
        for attempt in 0..=retries {
            labels.clone_from(&initial);
            grabcut::grabcut(w, h, &self.colours, &mut labels, prior.as_deref(), &gc)?;
            let area = labels.iter().filter(|l| l.is_fg()).count() as f64;
            if area >= min_fill * box_area || attempt == retries {
                break;
            }
            gc.gamma /= 2.0;
        }
        let mut fg: Vec<bool> = labels.iter().map(|l| l.is_fg()).collect();
        self.clean(&mut fg, seeds, o);
        if !fg.iter().any(|&v| v) {
            return Err(SegmentError::Empty(format!(
                "nothing in the box {} stands out from its surroundings: draw the box tighter around the \
                 object, or mark part of it with an include stroke",
                self.object
            )));
        }
        Ok(fg)
    }

    fn clean(&self, fg: &mut [bool], seeds: Option<&[bool]>, o: &SegmentOptions) {
        let (w, h) = (self.region.gw as usize, self.region.gh as usize);
        let include_seeds;
        let seeds = match seeds {
            Some(s) => Some(s),
            None if self.include.iter().any(|&v| v) => {
                include_seeds = self.include.clone();
                Some(include_seeds.as_slice())
            }
            None => None,
        };
        morph::keep_best(w, h, fg, seeds);
        let area = fg.iter().filter(|&&v| v).count();
        morph::fill_holes(w, h, fg, (o.max_hole * area as f64) as usize);
        for (f, &e) in fg.iter_mut().zip(&self.exclude) {
            *f &= !e;
        }
    }

    fn finish(&self, fg: &[bool], size: (u32, u32)) -> Result<Mask, SegmentError> {
        let mask = self.region.to_full(fg, &self.object, size.0, size.1);
        if mask.count() == 0 {
            return Err(SegmentError::Empty(format!(
                "the object in the box {} is too thin to keep at the image's resolution",
                self.object
            )));
        }
        Ok(mask)
    }
}

/// Two independent foreground probabilities combined (their odds multiply).
fn both(a: f32, b: f32) -> f32 {
    let (a, b) = (a.clamp(1e-3, 1.0 - 1e-3), b.clamp(1e-3, 1.0 - 1e-3));
    let odds = a / (1.0 - a) * b / (1.0 - b);
    odds / (1.0 + odds)
}

/// The query's mask from its RGB image and a box: GrabCut with outside the box definite background and
/// inside probable foreground, the hints on top.
pub fn segment_query(
    rgb: &image::RgbImage,
    bbox: BoxPx,
    hints: &Hints,
    o: &SegmentOptions,
) -> Result<Segmentation, SegmentError> {
    let p = prepare(rgb, bbox, hints, o)?;
    let labels = p
        .in_box
        .iter()
        .map(|&b| if b { Label::ProbFg } else { Label::Bg })
        .collect();
    let fg = p.cut(labels, None, None, (o.query, o.min_fill, o.retries), o)?;
    Ok(Segmentation {
        mask: p.finish(&fg, rgb.dimensions())?,
        bbox: p.object,
        plane: None,
        depth_pixels: 0,
    })
}

/// The reference's mask from RGB-D and a box: the depth segmentation ([`depth`]: supporting plane removed,
/// the surface nearest the box centre with the parts a depth jump split off), cleaned, and with
/// [`SegmentOptions::refine_reference`] or any hint refined on colour by GrabCut seeded with it (the
/// strokes as definite labels, the prior in the data term).
pub fn segment_reference(
    rgb: &image::RgbImage,
    depth_map: &DepthMap,
    k: &Intrinsics,
    bbox: BoxPx,
    hints: &Hints,
    o: &SegmentOptions,
) -> Result<Segmentation, SegmentError> {
    let size = rgb.dimensions();
    if (depth_map.width, depth_map.height) != size {
        return Err(SegmentError::NoDepth(format!(
            "the depth map is {}x{} but the RGB image is {}x{}: bring the depth to the RGB resolution first",
            depth_map.width, depth_map.height, size.0, size.1
        )));
    }
    let p = prepare(rgb, bbox, hints, o)?;
    let (w, h) = (p.region.gw as usize, p.region.gh as usize);
    let z = p.region.nearest(depth_map);
    let dm = depth::depth_mask(&p.region, &p.in_box, &z, k, &o.depth)?;
    let depth_pixels = dm.mask.iter().filter(|&&v| v).count();
    // Strokes and priors are corrections: they need the colour refinement to act.
    let hinted = p.include.iter().chain(&p.exclude).any(|&v| v) || p.prior.is_some();
    let fg = if o.refine_reference || hinted {
        let labels = depth::labels(w, h, &dm, &z, &p.in_box, &o.depth);
        let prior = (o.depth.prior_on != 0.5 || o.depth.prior_off != 0.5)
            .then(|| depth::prior(&dm, &z, &o.depth));
        p.cut(labels, Some(&dm.mask), prior, (o.reference, 0.0, 0), o)?
    } else {
        let mut fg = dm.mask.clone();
        p.clean(&mut fg, Some(&dm.mask), o);
        fg
    };
    Ok(Segmentation {
        mask: p.finish(&fg, size)?,
        bbox: p.object,
        plane: dm.plane,
        depth_pixels,
    })
}

/// The mask of a frame inside a box: from depth refined as configured where the frame has depth (a
/// reference), by colour alone otherwise (a query).
pub fn segment_frame(
    frame: &crate::capture::Frame,
    bbox: BoxPx,
    hints: &Hints,
    o: &SegmentOptions,
) -> Result<Segmentation, SegmentError> {
    match &frame.depth {
        Some(d) => segment_reference(&frame.rgb, d, &frame.k, bbox, hints, o),
        None => segment_query(&frame.rgb, bbox, hints, o),
    }
}
