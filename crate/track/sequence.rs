//! A tracking test sequence with known poses: an object's model (BOP's, with vertex colours) rendered along
//! a smooth path through a few real frames' GT poses, over a real frame whose own view of the object is
//! filled in from around it. The path holds still first (time for a full estimate), passes through each
//! key pose and back, then leaves the picture sideways and returns, so a tracker's "lost" state and its
//! recovery are exercised too.

use crate::capture::Mask;
use crate::geometry::{Intrinsics, Pose};
use crate::mesh::Mesh;
use crate::render::Culling;
use glam::{DMat3, DQuat, DVec3};
use image::RgbImage;
use serde::{Deserialize, Serialize};

/// How long each part of the path lasts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PathTiming {
    /// Frames per second.
    pub fps: u32,
    /// Seconds held still at the first key.
    pub hold_s: f64,
    /// Seconds from one key to the next.
    pub segment_s: f64,
    /// Seconds to leave the picture (and as many to come back).
    pub exit_s: f64,
    /// Seconds out of the picture.
    pub away_s: f64,
}

impl Default for PathTiming {
    fn default() -> Self {
        Self {
            fps: 10,
            hold_s: 3.0,
            segment_s: 2.0,
            exit_s: 1.0,
            away_s: 1.5,
        }
    }
}

/// One frame's ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthFrame {
    /// Model-to-camera pose (metres).
    pub pose: Pose,
    /// The relative rotation reference camera -> this frame (rows), what a tracker reports.
    pub relative_rotation: [[f64; 3]; 3],
    /// The fraction of the model's vertices that project inside the picture.
    pub inside: f64,
    /// The box of the rendered object, x, y, w, h (None when it is out of the picture).
    pub bbox: Option<[u32; 4]>,
}

/// A sequence's ground truth, written beside its video.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceTruth {
    /// Frames per second.
    pub fps: u32,
    /// Intrinsics of every frame.
    pub k: Intrinsics,
    /// Where the reference and the key poses came from (for the record).
    pub source: String,
    /// The reference's model-to-camera GT pose.
    pub reference: Pose,
    /// Each frame's truth.
    pub frames: Vec<TruthFrame>,
}

/// Smoothstep easing: starts and ends at rest.
fn ease(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// The pose a fraction `u` of the way from `a` to `b` (rotation by slerp, translation linearly).
fn between(a: &Pose, b: &Pose, u: f64) -> Pose {
    let (qa, qb) = (DQuat::from_mat3(&a.r), DQuat::from_mat3(&b.r));
    Pose {
        r: DMat3::from_quat(qa.slerp(qb, u).normalize()),
        t: a.t.lerp(b.t, u),
    }
}

/// Frames of `seconds` at `fps` (at least one).
fn frames_of(seconds: f64, fps: u32) -> usize {
    ((seconds * fps as f64).round() as usize).max(1)
}

/// The path's poses: `keys[0]` held, through every key and back to the first, then out of the picture to
/// the right (the object's centre `radius` metres plus a margin past the edge) and back. With
/// `back_at` another key than the first, the object turns while it is away and comes back at that key's
/// pose, where it is held again: what a person who turns the object out of the camera's view does.
pub fn path(
    keys: &[Pose],
    k: &Intrinsics,
    radius: f64,
    timing: &PathTiming,
    back_at: usize,
) -> Vec<Pose> {
    let Some(first) = keys.first() else {
        return Vec::new();
    };
    let held = frames_of(timing.hold_s, timing.fps);
    let mut poses = vec![*first; held];
    let mut ring: Vec<Pose> = keys.to_vec();
    ring.push(*first);
    for w in ring.windows(2) {
        let n = frames_of(timing.segment_s, timing.fps);
        poses.extend((1..=n).map(|i| between(&w[0], &w[1], ease(i as f64 / n as f64))));
    }
    // Out: the centre two radii past the right edge at the first key's distance.
    let off = |pose: &Pose| Pose {
        r: pose.r,
        t: pose.t
            + DVec3::X
                * (k.width as f64 + 2.0 * k.fx * radius / pose.t.z - k.project(pose.t).x)
                * pose.t.z
                / k.fx,
    };
    let back = keys.get(back_at).copied().unwrap_or(*first);
    let (away, away_back) = (off(first), off(&back));
    let n = frames_of(timing.exit_s, timing.fps);
    poses.extend((1..=n).map(|i| between(first, &away, ease(i as f64 / n as f64))));
    let m = frames_of(timing.away_s, timing.fps);
    poses.extend((1..=m).map(|i| between(&away, &away_back, ease(i as f64 / m as f64))));
    poses.extend((1..=n).map(|i| between(&away_back, &back, ease(i as f64 / n as f64))));
    if back != *first {
        poses.extend(std::iter::repeat_n(back, held));
    }
    poses
}

/// `rgb` with the pixels of `mask` (grown by 3 pixels, for its anti-aliased rim) filled in from around
/// them, ring by ring, each pixel the mean of its already known 4-neighbours.
pub fn without_object(rgb: &RgbImage, mask: &Mask) -> RgbImage {
    let (w, h) = rgb.dimensions();
    let (wu, hu) = (w as usize, h as usize);
    let mut unknown = crate::segment::morph::dilate(wu, hu, &mask.data, 3);
    let mut out = rgb.clone();
    loop {
        let mut filled = Vec::new();
        for y in 0..hu {
            for x in 0..wu {
                if !unknown[y * wu + x] {
                    continue;
                }
                let (mut sum, mut n) = ([0u32; 3], 0u32);
                for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    if !unknown[ny as usize * wu + nx as usize] {
                        let p = out.get_pixel(nx as u32, ny as u32);
                        for c in 0..3 {
                            sum[c] += u32::from(p[c]);
                        }
                        n += 1;
                    }
                }
                if n > 0 {
                    filled.push((x, y, sum.map(|s| (s / n) as u8)));
                }
            }
        }
        if filled.is_empty() {
            return out;
        }
        for (x, y, p) in filled {
            out.put_pixel(x as u32, y as u32, image::Rgb(p));
            unknown[y * wu + x] = false;
        }
    }
}

/// The model at `pose` drawn over `background` in its vertex colours, and its truth against the
/// reference's GT pose.
pub fn render_frame(
    model: &Mesh,
    k: &Intrinsics,
    pose: &Pose,
    reference: &Pose,
    background: &RgbImage,
) -> (RgbImage, TruthFrame) {
    // A closed model: the depth test alone decides what is seen.
    let img = crate::cpu::raster::render_at(model, k, pose, Culling::None);
    let mut out = background.clone();
    let mut covered = Mask::new(k.width, k.height);
    for (i, p) in img.rgb.iter().enumerate() {
        if p[3] > 0.5 {
            let (x, y) = (i as u32 % k.width, i as u32 / k.width);
            out.put_pixel(
                x,
                y,
                image::Rgb([p[0], p[1], p[2]].map(|c| (c * 255.0).round().clamp(0.0, 255.0) as u8)),
            );
            covered.set(x, y, true);
        }
    }
    let truth = TruthFrame {
        pose: *pose,
        relative_rotation: crate::geometry::rotation::rows(&(pose.r * reference.r.transpose())),
        inside: super::Projection::of(&model.positions, k, pose).inside,
        bbox: covered.bbox().map(|(x, y, w, h)| [x, y, w, h]),
    };
    (out, truth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_path_holds_visits_every_key_and_leaves_the_picture() {
        let k = Intrinsics {
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
            width: 640,
            height: 480,
        };
        let a = Pose {
            r: DMat3::IDENTITY,
            t: DVec3::new(0.0, 0.0, 1.0),
        };
        let b = Pose {
            r: DMat3::from_rotation_y(0.4),
            t: DVec3::new(0.1, 0.0, 1.0),
        };
        let timing = PathTiming::default();
        let p = path(&[a, b], &k, 0.05, &timing, 0);
        // hold 30, two segments of 20, out 10, away 15, back 10
        assert_eq!(p.len(), 30 + 40 + 10 + 15 + 10);
        assert_eq!(p[29], a);
        assert!(crate::geometry::geodesic_deg(&p[49].r, &b.r) < 1e-6);
        let far = p[80];
        assert!(k.project(far.t).x > 640.0 + 2.0 * 500.0 * 0.05 - 1e-6);
        assert!((p.last().expect("a path").t - a.t).length() < 1e-12);
        // Back at the second key: turned while away, then held there.
        let q = path(&[a, b], &k, 0.05, &timing, 1);
        assert_eq!(q.len(), p.len() + 30);
        assert_eq!(q[..80], p[..80]);
        assert!(k.project(q[94].t).x > 640.0 + 2.0 * 500.0 * 0.05 - 1e-6);
        assert!(crate::geometry::geodesic_deg(&q[94].r, &b.r) < 1e-6);
        assert_eq!(q[105..], [b; 30]);
    }

    #[test]
    fn a_filled_in_object_takes_its_surroundings_colour() {
        let mut img = RgbImage::from_pixel(40, 30, image::Rgb([10, 200, 30]));
        let mut mask = Mask::new(40, 30);
        for y in 10..20 {
            for x in 15..25 {
                img.put_pixel(x, y, image::Rgb([255, 0, 0]));
                mask.set(x, y, true);
            }
        }
        let out = without_object(&img, &mask);
        assert_eq!(out.get_pixel(20, 15).0, [10, 200, 30]);
    }
}
