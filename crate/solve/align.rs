//! Each candidate's own translation, before it is scored (the product protocol's translation is not
//! known): the candidate's silhouette is shifted and scaled in the loss image onto the query mask's,
//! and that 2D similarity is turned back into a translation (the object's centre moved along the image
//! with the shift, its distance divided by the scale).
//!
//! One translation for every candidate favours the wrong rotations whose silhouette happens to fit a
//! mis-placed guess; per candidate, every rotation is compared where it fits best. The silhouette is
//! that of the mesh's front faces (what the renderer draws), from projected triangles: no render.

use crate::capture::Mask;
use crate::geometry::{Intrinsics, Pose};
use crate::mesh::Mesh;
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// How each candidate's translation is chosen before it is scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Align {
    /// Every candidate at the pair's translation.
    #[default]
    None,
    /// The box of the candidate's front faces onto the query mask's box (centre, and the geometric
    /// mean of the two side ratios).
    Box,
    /// The front faces' area centroid onto the mask's centroid, scaled by the square root of the areas'
    /// ratio.
    Moments,
    /// `Box` for the candidates; the ones kept for full resolution are scored both where `Box` places
    /// them and at the pair's translation.
    BoxAndFixed,
    /// The candidates at the pair's translation; the ones kept for full resolution are scored both
    /// there and where `Box` places them.
    FixedThenBox,
}

impl std::str::FromStr for Align {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(Self::None),
            "box" => Ok(Self::Box),
            "moments" => Ok(Self::Moments),
            "box_and_fixed" => Ok(Self::BoxAndFixed),
            "fixed_then_box" => Ok(Self::FixedThenBox),
            _ => Err(format!(
                "unknown alignment {s:?}: use none, box, moments, box_and_fixed or fixed_then_box"
            )),
        }
    }
}

/// What is matched between a silhouette and the query mask, in loss-image pixels (pixel centres at
/// integers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Silhouette {
    /// Box corner with the smallest coordinates.
    pub min: DVec2,
    /// Box corner with the largest coordinates.
    pub max: DVec2,
    /// Area centroid.
    pub centroid: DVec2,
    /// Area in pixels.
    pub area: f64,
}

impl Silhouette {
    /// The silhouette of a mask: its pixels as unit squares.
    pub fn of_mask(mask: &Mask) -> Option<Self> {
        let (x0, y0, w, h) = mask.bbox()?;
        let min = DVec2::new(x0 as f64, y0 as f64) - 0.5;
        Some(Self {
            min,
            max: min + DVec2::new(w as f64, h as f64),
            centroid: mask.centroid()?,
            area: mask.count() as f64,
        })
    }

    /// The silhouette of the front faces of `mesh` under `pose` seen with `k` (overlapping faces count
    /// twice in the area; the box is exact). None when no front face is in front of the camera.
    pub fn of_mesh(mesh: &Mesh, k: &Intrinsics, pose: &Pose) -> Option<Self> {
        let projected: Vec<Option<DVec2>> = mesh
            .positions
            .iter()
            .map(|p| {
                let c = pose.apply(glam::Vec3::from(*p).as_dvec3());
                (c.z > 1e-6).then(|| k.project(c))
            })
            .collect();
        let (mut min, mut max) = (DVec2::splat(f64::MAX), DVec2::splat(f64::MIN));
        let (mut area, mut moment) = (0.0, DVec2::ZERO);
        for tri in &mesh.triangles {
            let [Some(a), Some(b), Some(c)] = tri.map(|i| projected[i as usize]) else {
                continue;
            };
            // Positive in y-down image coordinates is the front side, as the rasterizer decides.
            let twice = (b - a).perp_dot(c - a);
            if twice <= 0.0 {
                continue;
            }
            min = min.min(a).min(b).min(c);
            max = max.max(a).max(b).max(c);
            area += 0.5 * twice;
            moment += 0.5 * twice * (a + b + c) / 3.0;
        }
        (area > 0.0).then(|| Self {
            min,
            max,
            centroid: moment / area,
            area,
        })
    }

    fn centre(&self) -> DVec2 {
        0.5 * (self.min + self.max)
    }

    fn size(&self) -> DVec2 {
        self.max - self.min
    }
}

/// Places candidates of one pair: the mesh whose silhouette is matched (a sparse one is enough), the
/// loss camera and the query mask's silhouette in it.
#[derive(Debug, Clone)]
pub struct Aligner<'a> {
    mesh: &'a Mesh,
    k: Intrinsics,
    target: Silhouette,
    rule: Align,
}

/// Scale factors outside this range are clamped: a candidate seen edge-on has a sliver of a
/// silhouette, and must not be thrown to the camera or to infinity.
const SCALE_RANGE: (f64, f64) = (0.5, 2.0);

/// Passes of the placement: the second corrects the perspective the first one's scale changed.
const PASSES: usize = 2;

impl<'a> Aligner<'a> {
    /// An aligner for `rule`, or None for `Align::None` or an empty mask.
    pub fn new(rule: Align, mesh: &'a Mesh, k: Intrinsics, query_mask: &Mask) -> Option<Self> {
        if rule == Align::None {
            return None;
        }
        Some(Self {
            mesh,
            k,
            target: Silhouette::of_mask(query_mask)?,
            rule,
        })
    }

    /// Whether the poses kept for full resolution are also scored at the pair's translation.
    pub fn keeps_fixed(&self) -> bool {
        matches!(self.rule, Align::BoxAndFixed | Align::FixedThenBox)
    }

    /// Whether every candidate is placed before the first stage (otherwise only the ones kept for
    /// full resolution).
    pub fn places_all(&self) -> bool {
        self.rule != Align::FixedThenBox
    }

    /// `pose` with its translation moved so that its silhouette matches the query mask's.
    pub fn place(&self, pose: Pose) -> Pose {
        (0..PASSES).fold(pose, |p, _| self.step(p))
    }

    fn step(&self, pose: Pose) -> Pose {
        let Some(s) = Silhouette::of_mesh(self.mesh, &self.k, &pose) else {
            return pose;
        };
        let q = &self.target;
        let (from, to, scale) = match self.rule {
            Align::None => return pose,
            Align::Box | Align::BoxAndFixed | Align::FixedThenBox => {
                let ratio = q.size() / s.size().max(DVec2::splat(1e-9));
                (s.centre(), q.centre(), (ratio.x * ratio.y).sqrt())
            }
            Align::Moments => (s.centroid, q.centroid, (q.area / s.area).sqrt()),
        };
        let scale = scale.clamp(SCALE_RANGE.0, SCALE_RANGE.1);
        let origin = to + scale * (self.k.project(pose.t) - from);
        Pose {
            r: pose.r,
            t: self.k.back_project(origin.x, origin.y, pose.t.z / scale),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::metrics::translation_error;
    use glam::{DMat3, DVec3};

    /// A square plate facing the camera (its winding is positive in the image), 10 cm a side, centred on
    /// the origin.
    fn plate() -> Mesh {
        let h = 0.05f32;
        Mesh {
            positions: vec![[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]],
            attributes: vec![[0.0; 6]; 4],
            pixels: vec![[0, 0]; 4],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        }
    }

    fn k() -> Intrinsics {
        Intrinsics {
            fx: 400.0,
            fy: 400.0,
            cx: 207.5,
            cy: 207.5,
            width: 416,
            height: 416,
        }
    }

    fn turned_away(mesh: &Mesh) -> Mesh {
        // The opposite winding: the camera sees the plate's back.
        let mut m = mesh.clone();
        for t in &mut m.triangles {
            t.swap(1, 2);
        }
        m
    }

    #[test]
    fn a_plate_is_placed_where_the_mask_says_for_both_rules() {
        let mesh = plate();
        let truth = Pose {
            r: DMat3::IDENTITY,
            t: DVec3::new(0.02, -0.01, 0.8),
        };
        let s = Silhouette::of_mesh(&mesh, &k(), &truth).expect("front faces");
        // 50 x 50 pixels (f32 positions: to 1e-3 of a pixel).
        assert!((s.area - 0.01 * 400.0 * 400.0 / 0.64).abs() < 1e-3, "{s:?}");
        // The query mask: the plate's pixels at the true pose.
        let mut mask = Mask::new(416, 416);
        for y in 0..416 {
            for x in 0..416 {
                let p = DVec2::new(x as f64, y as f64);
                mask.set(x, y, p.cmpge(s.min).all() && p.cmple(s.max).all());
            }
        }
        for rule in [Align::Box, Align::Moments] {
            let aligner = Aligner::new(rule, &mesh, k(), &mask).expect("aligner");
            let start = Pose {
                r: DMat3::IDENTITY,
                t: DVec3::new(-0.03, 0.02, 0.7),
            };
            let placed = aligner.place(start);
            let (m, pct) = translation_error(placed.t, truth.t);
            assert!(
                m < 0.004 && pct < 0.5,
                "{rule:?}: {} vs {}",
                placed.t,
                truth.t
            );
        }
        assert!(Aligner::new(Align::None, &mesh, k(), &mask).is_none());
    }

    /// A loss that is the distance to a translation, whatever the rotation.
    struct Towards(DVec3);

    impl crate::solve::Scorer for Towards {
        async fn losses(&mut self, poses: &[Pose]) -> Result<Vec<f32>, crate::Error> {
            Ok(poses
                .iter()
                .map(|p| (p.t - self.0).length() as f32)
                .collect())
        }
    }

    #[test]
    fn box_and_fixed_scores_the_kept_candidates_at_both_translations() {
        let mesh = plate();
        let truth = DVec3::new(0.01, 0.0, 0.9);
        let s = Silhouette::of_mesh(
            &mesh,
            &k(),
            &Pose {
                r: DMat3::IDENTITY,
                t: truth,
            },
        )
        .expect("front faces");
        let mut mask = Mask::new(416, 416);
        for y in 0..416 {
            for x in 0..416 {
                let p = DVec2::new(x as f64, y as f64);
                mask.set(x, y, p.cmpge(s.min).all() && p.cmple(s.max).all());
            }
        }
        let mut cfg = crate::solve::SearchConfig::fast();
        cfg.sampler = crate::solve::config::Sampler::Uniform { count: 50 };
        cfg.local = None;
        let keep = cfg.coarse.expect("coarse").keep.min(50);
        let start = DVec3::new(0.0, 0.0, 0.8);
        let run = |rule: Align| {
            let aligner = Aligner::new(rule, &mesh, k(), &mask);
            let (mut coarse, mut fine) = (Towards(truth), Towards(truth));
            pollster::block_on(crate::solve::search(
                &cfg,
                (Some(&mut coarse), &mut fine),
                start,
                &[],
                aligner.as_ref(),
                &mut |_| {},
            ))
            .expect("search")
        };
        let full = |r: &crate::solve::SearchResult| {
            r.stages
                .iter()
                .find(|s| s.stage == "full")
                .expect("full")
                .candidates
        };
        let both = run(Align::BoxAndFixed);
        assert_eq!(full(&both), 2 * keep);
        assert_eq!(full(&run(Align::Box)), keep);
        // A placed candidate that nearly faces the camera lands far nearer the truth than `start`.
        let (placed, fixed) = (
            (both.best.translation - truth).length(),
            (start - truth).length(),
        );
        assert!(placed < 0.5 * fixed, "{placed} vs {fixed}");
        // Placing only the kept candidates: the same number scored at full resolution, and placed
        // as well.
        let later = run(Align::FixedThenBox);
        assert_eq!(full(&later), 2 * keep);
        assert!((later.best.translation - truth).length() < 0.5 * fixed);
        let align = |r: &crate::solve::SearchResult| {
            r.stages
                .iter()
                .find(|s| s.stage == "align")
                .expect("align")
                .candidates
        };
        assert_eq!((align(&both), align(&later)), (50, keep));
        assert_eq!(run(Align::None).best.translation, start);
    }

    #[test]
    fn back_faces_have_no_silhouette_and_leave_the_pose_alone() {
        let mesh = turned_away(&plate());
        let pose = Pose {
            r: DMat3::IDENTITY,
            t: DVec3::new(0.0, 0.0, 0.8),
        };
        assert!(Silhouette::of_mesh(&mesh, &k(), &pose).is_none());
        let mut mask = Mask::new(416, 416);
        mask.set(200, 200, true);
        let aligner = Aligner::new(Align::Box, &mesh, k(), &mask).expect("aligner");
        assert_eq!(aligner.place(pose), pose);
        assert_eq!("moments".parse::<Align>(), Ok(Align::Moments));
        assert_eq!("fixed_then_box".parse::<Align>(), Ok(Align::FixedThenBox));
        assert!("boxes".parse::<Align>().is_err());
    }
}
