//! The reference's object from depth: back-project the valid depth of the working grid, fit the
//! supporting plane to the ring around the box (where the table shows) and drop what lies on or behind
//! it, split the rest of the box where the depth jumps, and keep the part nearest the box centre. The
//! result seeds the colour refinement as labels ([`labels`]).

use super::grabcut::Label;
use super::morph;
use super::plane::{ransac, PlaneFit};
use super::region::Region;
use super::SegmentError;
use crate::geometry::Intrinsics;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Settings of the depth segmentation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DepthOptions {
    /// RANSAC inlier distance for the supporting plane, metres.
    pub plane_threshold_m: f64,
    /// Fewest points of the ring the plane must hold, as a fraction of the ring's valid points.
    pub plane_min_fraction: f64,
    /// Points lower than this above the plane are the plane's (or behind it), metres ...
    pub clearance_m: f64,
    /// ... or than this many times the plane's robust residual, whichever is larger.
    pub clearance_sigmas: f64,
    /// Neighbours belong to one surface when their depths differ by at most this, metres ...
    pub jump_m: f64,
    /// ... or by this many grid-pixel footprints (z / f per pixel), whichever is larger.
    pub jump_footprints: f64,
    /// Components smaller than this fraction of the largest are not candidates for the object.
    pub min_component: f64,
    /// Parts joined to the seed must hold at least this fraction of the box ...
    pub min_part: f64,
    /// ... have at most this fraction of their pixels outside the box ...
    pub part_outside: f64,
    /// ... and come within this many grid pixels of the object.
    pub part_gap: u32,
    /// Grid pixels the depth mask is eroded by to give definite foreground (0: none definite).
    pub core_erosion: u32,
    /// Valid depth off the object farther than this (grid pixels) from the depth mask is definite
    /// background; nearer, probable background.
    pub band: u32,
    /// Pixels without depth farther than this (grid pixels) from the depth mask are definite background
    /// (None: probable background, so colour may grow the mask over depth holes of any size).
    pub reach: Option<u32>,
    /// Foreground prior of the depth mask's pixels in the colour refinement (0.5: none) ...
    pub prior_on: f32,
    /// ... and of valid depth off the object (pixels without depth get 0.5).
    pub prior_off: f32,
    /// Valid depth keeps its label (on the depth mask: definite foreground, off it: definite
    /// background); colour only decides the pixels without depth near the mask.
    pub trust_valid: bool,
}

impl Default for DepthOptions {
    fn default() -> Self {
        Self {
            plane_threshold_m: 0.01,
            plane_min_fraction: 0.3,
            clearance_m: 0.01,
            clearance_sigmas: 3.0,
            jump_m: 0.02,
            jump_footprints: 6.0,
            min_component: 0.2,
            min_part: 0.01,
            part_outside: 0.1,
            part_gap: 2,
            core_erosion: 1,
            band: 1,
            reach: Some(1),
            prior_on: 0.9,
            prior_off: 0.1,
            trust_valid: false,
        }
    }
}

/// The object as depth sees it, on the working grid.
#[derive(Debug, Clone)]
pub struct DepthMask {
    /// The kept component.
    pub mask: Vec<bool>,
    /// The supporting plane, where the ring around the box shows one.
    pub plane: Option<PlaneFit>,
    /// Grid pixels of the box with valid depth.
    pub valid: usize,
}

/// The depth segmentation of the grid: `z` is the grid's depth (0 invalid), `in_box` the box's pixels.
pub fn depth_mask(
    region: &Region,
    in_box: &[bool],
    z: &[f32],
    k: &Intrinsics,
    o: &DepthOptions,
) -> Result<DepthMask, SegmentError> {
    let (w, h) = (region.gw as usize, region.gh as usize);
    let points: Vec<DVec3> = (0..w * h)
        .map(|p| {
            let (u, v) = region.full_of((p % w) as u32, (p / w) as u32);
            k.back_project(u, v, z[p] as f64)
        })
        .collect();
    let valid: Vec<bool> = z.iter().map(|&d| d > 0.0).collect();
    let in_box_valid = (0..w * h).filter(|&p| in_box[p] && valid[p]).count();
    if in_box_valid == 0 {
        return Err(SegmentError::NoDepth(
            "the box holds no valid depth: check that the depth map is registered to the RGB image and \
             that the object is within the sensor's range"
                .into(),
        ));
    }

    let ring: Vec<DVec3> = (0..w * h)
        .filter(|&p| !in_box[p] && valid[p])
        .map(|p| points[p])
        .collect();
    // A support shows around most of the box: the plane must hold a good part of the whole ring, not
    // only of its valid depth (rendered depth, or other objects' surfaces, are not a table).
    let ring_pixels = in_box.iter().filter(|&&b| !b).count();
    let min_inliers = ((o.plane_min_fraction * ring_pixels as f64) as usize).max(20);
    let plane = ransac(&ring, o.plane_threshold_m, 200, min_inliers);
    // Depth off the plane, in the box and in the ring: the ring tells which surfaces go on outside the
    // box (other objects) and which end inside it (parts of the object).
    let above = |plane: &Option<PlaneFit>| -> Vec<bool> {
        (0..w * h)
            .map(|p| {
                valid[p]
                    && plane.as_ref().is_none_or(|f| {
                        f.height(points[p]) > o.clearance_m.max(o.clearance_sigmas * f.sigma)
                    })
            })
            .collect()
    };
    let in_box_count = |k: &[bool]| (0..w * h).filter(|&p| k[p] && in_box[p]).count();
    let mut kept = above(&plane);
    let mut plane = plane;
    if in_box_count(&kept) < in_box_valid / 50 + 1 {
        // Nearly all of the box lies on the "plane": it is the object's own face (a flat object filling
        // the ring), not a support.
        plane = None;
        kept = above(&None);
    }

    let f = 0.5 * (k.fx + k.fy) * region.scale;
    let (label, sizes) = morph::components(w, h, &kept, |p, q| {
        let jump = o.jump_m.max(o.jump_footprints * z[p].max(z[q]) as f64 / f);
        ((z[p] - z[q]).abs() as f64) <= jump
    });
    let n = sizes.len();
    let mut inside = vec![0usize; n];
    let mut nearest = vec![f64::INFINITY; n];
    let centre = {
        let (mut sx, mut sy, mut k) = (0.0, 0.0, 0.0);
        for p in (0..w * h).filter(|&p| in_box[p]) {
            sx += (p % w) as f64;
            sy += (p / w) as f64;
            k += 1.0;
        }
        (sx / k, sy / k)
    };
    for (p, &l) in label.iter().enumerate() {
        if l != morph::UNLABELLED && in_box[p] {
            inside[l as usize] += 1;
            let d = ((p % w) as f64 - centre.0).hypot((p / w) as f64 - centre.1);
            nearest[l as usize] = nearest[l as usize].min(d);
        }
    }
    let largest = inside.iter().copied().max().unwrap_or(0);
    // The seed: the candidate nearest the box centre (the distance of its nearest pixel in the box), the
    // larger on ties.
    let seed = (0..n)
        .filter(|&c| inside[c] > 0 && inside[c] as f64 >= o.min_component * largest as f64)
        .min_by(|&a, &b| {
            nearest[a]
                .total_cmp(&nearest[b])
                .then(inside[b].cmp(&inside[a]))
        })
        .ok_or_else(|| {
            SegmentError::NoDepth("no surface stands above the supporting plane in the box".into())
        })?;
    let chosen = parts(w, h, &label, &sizes, &inside, seed, in_box, o);
    Ok(DepthMask {
        mask: (0..w * h)
            .map(|p| in_box[p] && label[p] != morph::UNLABELLED && chosen[label[p] as usize])
            .collect(),
        plane,
        valid: in_box_valid,
    })
}

/// The components that make the object: the seed, and every component joined to it (within
/// [`DepthOptions::part_gap`] pixels, directly or through other parts) that lies mostly inside the box
/// and is not a speck: the parts of the object that a depth jump split off (a handle, a spout in front,
/// the inside of a cup). A surface that goes on outside the box is another object.
#[allow(clippy::too_many_arguments)] // the labelling and its per-component counts, each a plain slice
fn parts(
    w: usize,
    h: usize,
    label: &[u32],
    sizes: &[usize],
    inside: &[usize],
    seed: usize,
    in_box: &[bool],
    o: &DepthOptions,
) -> Vec<bool> {
    let n = sizes.len();
    let box_area = in_box.iter().filter(|&&b| b).count() as f64;
    let is_part = |c: usize| {
        inside[c] as f64 >= o.min_part * box_area
            && (sizes[c] - inside[c]) as f64 <= o.part_outside * sizes[c] as f64
    };
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    let g = o.part_gap as i64;
    for p in 0..w * h {
        let a = label[p];
        if a == morph::UNLABELLED {
            continue;
        }
        let (x, y) = ((p % w) as i64, (p / w) as i64);
        for dy in 0..=g {
            for dx in -g..=g {
                let (qx, qy) = (x + dx, y + dy);
                if (dy == 0 && dx <= 0) || qx < 0 || qx >= w as i64 || qy >= h as i64 {
                    continue;
                }
                let b = label[(qy * w as i64 + qx) as usize];
                if b != morph::UNLABELLED && b != a {
                    pairs.push((a.min(b), a.max(b)));
                }
            }
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    let mut next: Vec<Vec<usize>> = vec![Vec::new(); n];
    for &(a, b) in &pairs {
        next[a as usize].push(b as usize);
        next[b as usize].push(a as usize);
    }
    let mut chosen = vec![false; n];
    chosen[seed] = true;
    let mut stack = vec![seed];
    while let Some(c) = stack.pop() {
        for &d in &next[c] {
            if !chosen[d] && is_part(d) {
                chosen[d] = true;
                stack.push(d);
            }
        }
    }
    chosen
}

/// The depth's foreground prior per grid pixel: [`DepthOptions::prior_on`] on the depth mask,
/// [`DepthOptions::prior_off`] on other valid depth, 0.5 without depth.
pub fn prior(dm: &DepthMask, z: &[f32], o: &DepthOptions) -> Vec<f32> {
    dm.mask
        .iter()
        .zip(z)
        .map(|(&m, &d)| {
            if m {
                o.prior_on
            } else if d > 0.0 {
                o.prior_off
            } else {
                0.5
            }
        })
        .collect()
}

/// GrabCut labels from the depth mask: its core definite, the rest of it and the depth holes near it
/// probable foreground, other surfaces near it probable background and far from it definite background,
/// everything outside the box definite background.
pub fn labels(
    w: usize,
    h: usize,
    dm: &DepthMask,
    z: &[f32],
    in_box: &[bool],
    o: &DepthOptions,
) -> Vec<Label> {
    let core = if o.core_erosion > 0 {
        morph::erode(w, h, &dm.mask, o.core_erosion)
    } else {
        vec![false; w * h]
    };
    let mut filled = dm.mask.clone();
    morph::fill_holes(w, h, &mut filled, w * h);
    let near = morph::dilate(w, h, &dm.mask, o.band);
    let reach = o.reach.map(|r| morph::dilate(w, h, &dm.mask, r));
    (0..w * h)
        .map(|p| {
            if !in_box[p] {
                Label::Bg
            } else if o.trust_valid && z[p] > 0.0 {
                if dm.mask[p] {
                    Label::Fg
                } else {
                    Label::Bg
                }
            } else if core[p] {
                Label::Fg
            } else if dm.mask[p] || (filled[p] && z[p] <= 0.0) {
                Label::ProbFg
            } else if z[p] > 0.0 {
                if near[p] {
                    Label::ProbBg
                } else {
                    Label::Bg
                }
            } else if reach.as_ref().is_none_or(|r| r[p]) {
                Label::ProbBg
            } else {
                Label::Bg
            }
        })
        .collect()
}
