//! Tracking for live AR: after a full estimate on one frame, each new frame is probed from the previous
//! pose at a reduced resolution, translation included. The crop is cut around the previous pose's
//! projection (and held there while the object stays near it); its mask is that projection's box grown by
//! a margin (room for the object to have moved).
//!
//! A frame whose loss jumps above the level the first tracked frames scored at, or whose mesh leaves the
//! picture, is *lost*. The frames after it are searched for the object: where its appearance (as last seen
//! with confidence, and in the views the track kept of it, one per turn of [`VIEW_SPACING_DEG`]) matches
//! the picture, the best matches scored at the rotation and distance they were seen at and the best
//! probed, until one scores like a tracked frame again (an object back from out of view mid-turn is near
//! one of the rotations it was tracked through).
//! A track lost for long (seconds, not frames: the object may have turned while out of view, where no
//! seen rotation fits) asks its caller for a full estimate in the box where its colours are most, and
//! takes that estimate's pose only if it scores like a tracked frame ([`Tracker::restart`]).

pub mod detect;
pub mod sequence;

use crate::capture::{Frame, Mask};
use crate::clock::now_s;
use crate::crop::{product_crop_with, rgb_of, Crop, Rgb};
use crate::geometry::rotation::nearest_rotation;
use crate::geometry::{Intrinsics, Pose};
use crate::mesh::Mesh;
use crate::protocol::Pair;
use crate::solve::estimate::{refine_in, scorer, Backend};
use crate::solve::refine::{RefineConfig, Refined};
use crate::solve::score::ScoreSetup;
use crate::solve::target::LossTarget;
use crate::solve::Scorer;
use crate::solve::SearchConfig;
use crate::Error;
use detect::{Appearance, Colours};
use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// Most image positions a recovery scores at each of its distances.
const MAX_RECOVERY_POSITIONS: usize = 48;

/// The distances a recovery searches at, as factors of the last good pose's.
const RECOVERY_DEPTHS: [f64; 3] = [0.85, 1.0, 1.18];

/// A recovery's first probe round is this many times a tracked frame's (its start is coarse); each
/// halving adds a round.
const RECOVERY_SCALE: f64 = 2.0;

/// How many matches a recovery takes of each view of the object.
const RECOVERY_MATCHES: usize = 3;

/// How many matches, the best of all views', a recovery scores.
const RECOVERY_CANDIDATES: usize = 9;

/// A confident frame is kept as a view of the object when its rotation is this far from every kept
/// view's (a recovery's probing closes half of it).
const VIEW_SPACING_DEG: f64 = 10.0;

/// How many kept views beside the estimated frame's a lost frame is matched with, the next ones in turn
/// on the next frame (a lost frame costs the same however many views are kept).
const VIEWS_PER_FRAME: usize = 4;

/// Longest side of the picture a silhouette is rendered at: it only shapes the crop's mask.
const SILHOUETTE_SIDE: f64 = 160.0;

/// The shape of the mask a crop keeps of the frame (the rest is black, as the render's background).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// The box of the mesh's projection grown by the margin.
    Box,
    /// The mesh's rendered silhouette grown by the margin.
    Silhouette,
}

/// How frames are tracked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackOptions {
    /// Side of the square crop the loss is computed in (a full estimate uses 416).
    pub side: u32,
    /// Loss evaluations per frame (each but the last followed by a step).
    pub evaluations: usize,
    /// Adam learning rate of the rotation (quaternion units).
    pub lr: f64,
    /// Adam learning rate of the translation (metres).
    pub translation_lr: f64,
    /// Mesh pixel stride (1 = one vertex per reference pixel).
    pub stride: u32,
    /// The silhouette's growth into the mask, as a fraction of its box's longer side.
    pub margin: f64,
    /// Lost when a frame's loss exceeds the level of the first tracked frames (their median) by this factor.
    pub lost_ratio: f32,
    /// A lost track is found again when the search's best, refined, is within this factor of that level
    /// (stricter than `lost_ratio`: other things in the picture score nearly as well).
    pub found_ratio: f32,
    /// Lost when less than this fraction of the mesh's vertices projects inside the picture.
    pub min_inside: f64,
    /// Lost (and not found again) where the mean log ratio of the object's colours to the scene's, as
    /// the first tracked frame saw them, is below this at the mesh's projected vertices (0: where the
    /// scene's colours are more; -3 or lower: never).
    pub min_colours: f32,
    /// How many of the first tracked frames set the level (a slowly drifting track must not move it).
    pub anchor_frames: usize,
    /// Start each frame from the last frame-to-frame change applied once more (constant motion) as well
    /// as from the last pose, whichever scores lower.
    pub predict: bool,
    /// The mask of a tracked frame's crop (a lost track's search always scores in boxes, where the
    /// target cannot take the shape of the pose being scored).
    pub shape: Shape,
    /// Rounds of probing before the gradient steps: each pose coordinate moved both ways, a parabola
    /// through the three losses (the loss values see the silhouette, which the gradient does not).
    pub probes: usize,
    /// The first round's image-plane probe, as a fraction of the distance (later rounds halve it).
    pub probe_shift: f64,
    /// The first round's depth probe, as a fraction of the distance.
    pub probe_depth: f64,
    /// The first round's rotation probe, degrees about each camera axis through the object's centre.
    pub probe_deg: f64,
    /// Seconds (of the frames' own times) a track may stay lost, since it last held for
    /// `anchor_frames` frames in a row or took up a full estimate's answer, before a step asks for a
    /// full estimate (a search over all rotations) in the box where the object's colours are most
    /// (0: never). Seconds, not frames: a slow device searches fewer frames in the same wait.
    pub full_search_after_s: f64,
    /// Most views of the object a track keeps for a lost track's search: the first tracked frame's
    /// and the latest of those [`VIEW_SPACING_DEG`] apart (1: the first only).
    pub views: usize,
}

impl Default for TrackOptions {
    fn default() -> Self {
        Self {
            side: 208,
            evaluations: 0,
            lr: 0.01,
            translation_lr: 0.004,
            stride: 2,
            margin: 0.15,
            lost_ratio: 1.4,
            found_ratio: 1.25,
            min_inside: 0.6,
            min_colours: 0.0,
            anchor_frames: 8,
            predict: true,
            shape: Shape::Box,
            probes: 4,
            probe_shift: 0.01,
            probe_depth: 0.03,
            probe_deg: 2.0,
            full_search_after_s: 6.0,
            views: 12,
        }
    }
}

/// Why a frame is lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Lost {
    /// The loss jumped above the first tracked frames' level.
    LossJump,
    /// The object's silhouette left the picture.
    LeftPicture,
    /// A lost track's search found nothing that scores like a tracked frame.
    NotFound,
    /// The pose shows more of the scene's colours than of the object's (as the estimated frame saw
    /// them): it slid off the object, onto something the loss cannot tell from it.
    Colours,
}

/// A frame's outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "state", content = "why", rename_all = "snake_case")]
pub enum TrackState {
    /// The pose follows the object.
    Tracking,
    /// The pose is the last good one; the next frames search for the object.
    Lost(Lost),
}

/// One tracked frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrackStep {
    /// The mesh pose after this frame (the last good one when lost).
    pub pose: Pose,
    /// The frame's loss at its best pose (None when nothing could be scored).
    pub loss: Option<f32>,
    /// Tracking or lost, and why.
    pub state: TrackState,
    /// The fraction of the mesh's vertices that project inside the picture at `pose`.
    pub inside: f64,
    /// The first tracked frames' median loss (None before the first).
    pub reference_loss: Option<f32>,
    /// Loss evaluations this frame took.
    pub evaluations: usize,
    /// Seconds this frame took.
    pub seconds: f64,
    /// The box (x, y, w, h) of this frame where a full estimate should search for the object: the track
    /// has been lost for [`TrackOptions::full_search_after_s`] seconds. Its pose goes to
    /// [`Tracker::restart`] with this frame.
    pub full_search: Option<[u32; 4]>,
    /// Seconds until a lost track asks for a full estimate (None while tracking, or when none will be
    /// asked for): what a user waits, shown in the tab.
    pub full_search_in_s: Option<f64>,
}

/// Follows one object from frame to frame.
#[derive(Debug, Clone)]
pub struct Tracker {
    mesh: Mesh,
    config: SearchConfig,
    options: TrackOptions,
    pose: Pose,
    anchor: Vec<f32>,
    appearance: Option<Seen>,
    /// The object as the first tracked frame (the estimated one) saw it, then as confident frames
    /// [`VIEW_SPACING_DEG`] apart saw it.
    views: Vec<Seen>,
    /// The last frame-to-frame change (rotation applied on the left, translation added), while tracking.
    motion: Option<Pose>,
    /// The pose the last tracked frame's crop was cut around.
    crop_pose: Option<Pose>,
    lost: bool,
    /// Lost frames since the track last held for `anchor_frames` frames in a row or asked for a full
    /// estimate (a track that finds something for a frame and slips again is still lost).
    lost_streak: usize,
    /// The time of the frame at which the track last held for `anchor_frames` frames in a row or took
    /// up a full estimate's answer (None before the first frame).
    held_at: Option<f64>,
    /// Tracked frames in a row.
    held: usize,
    radius: f64,
    mesh_frame: Pose,
}

/// Where a mesh projects at a pose: the box of its vertices in front of the camera and the fraction of
/// all its vertices that land inside the picture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// The box's top-left corner (pixels; +inf with no vertex in front).
    pub lo: DVec2,
    /// The box's bottom-right corner (pixels; -inf with no vertex in front).
    pub hi: DVec2,
    /// The fraction of the vertices in front of the camera and inside the picture.
    pub inside: f64,
}

impl Projection {
    /// Of `positions` (mesh frame, metres) at `pose` seen with `k`.
    pub fn of(positions: &[[f32; 3]], k: &Intrinsics, pose: &Pose) -> Self {
        let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        let mut inside = 0usize;
        for p in positions {
            let c = pose.apply(DVec3::from(p.map(f64::from)));
            if c.z <= 0.0 {
                continue;
            }
            let uv = k.project(c);
            lo = lo.min(uv);
            hi = hi.max(uv);
            inside += usize::from(
                (0.0..k.width as f64).contains(&uv.x) && (0.0..k.height as f64).contains(&uv.y),
            );
        }
        Self {
            lo,
            hi,
            inside: inside as f64 / positions.len().max(1) as f64,
        }
    }

    /// The box (x, y, w, h) when it lies whole in the picture.
    fn tight(&self, k: &Intrinsics) -> Option<(u32, u32, u32, u32)> {
        let (lo, hi) = (self.lo, self.hi);
        let in_picture =
            lo.x >= 0.0 && lo.y >= 0.0 && hi.x < k.width as f64 && hi.y < k.height as f64;
        (in_picture && hi.x > lo.x && hi.y > lo.y).then(|| {
            let size = (hi - lo).ceil();
            (lo.x as u32, lo.y as u32, size.x as u32, size.y as u32)
        })
    }

    /// The box grown by `margin` times its longer side and cut to the picture (None when nothing of it
    /// is left).
    fn grown(&self, k: &Intrinsics, margin: f64) -> Option<(DVec2, DVec2)> {
        let grow = DVec2::splat(margin * (self.hi - self.lo).max_element());
        let (lo, hi) = (
            (self.lo - grow).max(DVec2::ZERO),
            (self.hi + grow).min(DVec2::new(k.width as f64, k.height as f64)),
        );
        (lo.x < hi.x && lo.y < hi.y).then_some((lo, hi))
    }
}

/// The object as the last frame that tracked it whole saw it.
#[derive(Debug, Clone)]
struct Seen {
    appearance: Appearance,
    /// The object's colours against the rest of that frame's.
    colours: Option<Colours>,
    /// The longer side of the object's box (frame pixels).
    side: f64,
    /// The mesh origin's projection from the template box's centre (frame pixels).
    offset: DVec2,
    /// The pose it was seen at.
    pose: Pose,
}

/// A frame being tracked: as a capture frame (its mask replaced for each crop) and its RGB in floats.
struct TrackFrame {
    frame: Frame,
    rgb_f: Rgb,
}

/// The median of a short list.
fn median(values: &[f32]) -> Option<f32> {
    let mut v = values.to_vec();
    v.sort_unstable_by(f32::total_cmp);
    v.get(v.len() / 2).copied()
}

impl Tracker {
    /// Starts at `start` (a full estimate's pose) with the pair's mesh and loss settings.
    pub fn new(
        pair: &Pair,
        config: &SearchConfig,
        start: Pose,
        options: TrackOptions,
    ) -> Result<Self, Error> {
        if options.evaluations + options.probes == 0
            || options.side < 64
            || options.stride == 0
            || options.views == 0
        {
            return Err(Error::Config(
                "tracking needs a probe round or an evaluation, a crop of 64 pixels or more, a mesh stride of 1 or more and one view or more"
                    .into(),
            ));
        }
        let mesh = pair.mesh_at_stride(options.stride)?;
        let radius = mesh.radius();
        Ok(Self {
            mesh,
            config: config.clone(),
            options,
            pose: start,
            anchor: Vec::new(),
            appearance: None,
            views: Vec::new(),
            motion: None,
            crop_pose: None,
            lost: false,
            lost_streak: 0,
            held_at: None,
            held: 0,
            radius,
            mesh_frame: pair.mesh_frame,
        })
    }

    /// The current pose.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// The relative rotation (reference camera -> query camera) of the current pose.
    pub fn relative_rotation(&self) -> glam::DMat3 {
        self.pose.r * self.mesh_frame.r
    }

    /// The tracked mesh.
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// The largest distance of a vertex from the mesh frame's origin (metres).
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Tracks one frame (`rgb` with intrinsics `k`) shown at `at_s` seconds (any origin; the times
    /// of a track's frames do not decrease).
    pub async fn step(
        &mut self,
        backend: Backend<'_>,
        rgb: image::RgbImage,
        k: &Intrinsics,
        at_s: f64,
    ) -> Result<TrackStep, Error> {
        self.step_from(backend, rgb, k, at_s, None).await
    }

    /// The frame a step asked a full estimate for, searched from that estimate's `pose` instead of the
    /// track's own candidates: found again only if it scores like a tracked frame (a full estimate
    /// always returns some pose, wherever the object is). `at_s` is when the estimate's answer came
    /// (the frames shown while it ran are not the track's): the wait for the next full estimate
    /// counts from there.
    pub async fn restart(
        &mut self,
        backend: Backend<'_>,
        rgb: image::RgbImage,
        k: &Intrinsics,
        pose: Pose,
        at_s: f64,
    ) -> Result<TrackStep, Error> {
        self.lost = true;
        self.held_at = Some(at_s);
        self.step_from(backend, rgb, k, at_s, Some(pose)).await
    }

    /// A step; a lost track searches from `given` when there is one.
    async fn step_from(
        &mut self,
        backend: Backend<'_>,
        rgb: image::RgbImage,
        k: &Intrinsics,
        at_s: f64,
        given: Option<Pose>,
    ) -> Result<TrackStep, Error> {
        let t0 = now_s();
        if rgb.dimensions() != (k.width, k.height) {
            return Err(Error::Config(format!(
                "the frame is {}x{} but its intrinsics are for {}x{}",
                rgb.width(),
                rgb.height(),
                k.width,
                k.height
            )));
        }
        let mut frame = TrackFrame {
            rgb_f: rgb_of(&rgb),
            frame: Frame {
                rgb,
                depth: None,
                k: *k,
                mask: Mask::new(k.width, k.height),
                provenance: "the tracked frame".into(),
            },
        };
        let reference_loss = median(&self.anchor);
        let was_lost = self.lost;
        let (found, evaluations) = if was_lost {
            self.search(backend, &mut frame, given).await?
        } else {
            // Constant motion: the last frame-to-frame change applied once more, scored against
            // staying put.
            let mut starts = vec![self.pose];
            if let Some(m) = self.motion.as_ref().filter(|_| self.options.predict) {
                starts.insert(
                    0,
                    Pose {
                        r: m.r * self.pose.r,
                        t: self.pose.t + m.t,
                    },
                );
            }
            // The crop stays where it was while the object stays near it: a crop that followed every
            // small change of the pose would move the target with it and let a still object's pose
            // wander.
            let crop_at = self
                .crop_pose
                .filter(|c| self.near(&frame.frame.k, c, &starts[0]))
                .unwrap_or(starts[0]);
            let fitted = self
                .fit(backend, &mut frame, &starts, &crop_at, 1.0)
                .await?;
            self.crop_pose = Some(crop_at);
            fitted
        };
        // A lost track stays lost, whatever the search saw, until a frame passes both checks.
        let ratio = if was_lost {
            self.options.found_ratio
        } else {
            self.options.lost_ratio
        };
        let lost = |why: Lost| TrackState::Lost(if was_lost { Lost::NotFound } else { why });
        let (loss, state, inside) = match found {
            None => (
                None,
                lost(Lost::LeftPicture),
                self.projection(k, &self.pose).inside,
            ),
            Some((refined, inside)) => {
                let state = if inside < self.options.min_inside {
                    lost(Lost::LeftPicture)
                } else if reference_loss.is_some_and(|r| refined.loss > r * ratio) {
                    lost(Lost::LossJump)
                } else if self
                    .colours_at(&frame, &refined.pose)
                    .is_some_and(|c| c < self.options.min_colours)
                {
                    lost(Lost::Colours)
                } else {
                    TrackState::Tracking
                };
                // Products of rotations drift off orthonormal, and the motion compounds it from
                // frame to frame: both are kept exact rotations.
                self.motion = (state == TrackState::Tracking && !was_lost).then(|| Pose {
                    r: nearest_rotation(&(refined.pose.r * self.pose.r.transpose())),
                    t: refined.pose.t - self.pose.t,
                });
                if state == TrackState::Tracking {
                    self.pose = Pose {
                        r: nearest_rotation(&refined.pose.r),
                        t: refined.pose.t,
                    };
                    if self.anchor.len() < self.options.anchor_frames {
                        self.anchor.push(refined.loss);
                    }
                    // Only a confident frame teaches the search what the object looks like.
                    if reference_loss.is_none_or(|r| refined.loss <= r * self.options.found_ratio) {
                        self.remember(&frame, &refined.pose);
                    }
                }
                (Some(refined.loss), state, inside)
            }
        };
        self.lost = state != TrackState::Tracking;
        if self.lost {
            self.crop_pose = None;
            (self.lost_streak, self.held) = (self.lost_streak + 1, 0);
        } else {
            self.held += 1;
            if self.held >= self.options.anchor_frames {
                self.lost_streak = 0;
                self.held_at = Some(at_s);
            }
        }
        let held_at = *self.held_at.get_or_insert(at_s);
        let after = self.options.full_search_after_s;
        let full_search = (given.is_none() && self.lost && after > 0.0 && at_s - held_at >= after)
            .then(|| self.where_colours_are(&frame))
            .flatten();
        if full_search.is_some() {
            self.lost_streak = 0;
            self.held_at = Some(at_s);
        }
        let full_search_in_s = (self.lost && after > 0.0)
            .then(|| (after - (at_s - self.held_at.unwrap_or(at_s))).max(0.0));
        Ok(TrackStep {
            pose: self.pose,
            loss,
            state,
            inside,
            reference_loss,
            evaluations,
            seconds: now_s() - t0,
            full_search,
            full_search_in_s,
        })
    }

    /// Keeps the object's appearance in a frame it tracked whole in.
    fn remember(&mut self, frame: &TrackFrame, pose: &Pose) {
        let k = &frame.frame.k;
        let projection = self.projection(k, pose);
        let Some(b) = projection.tight(k) else {
            return;
        };
        if let Some(appearance) = Appearance::of(&frame.rgb_f, b) {
            let centre = DVec2::new(b.0 as f64 + b.2 as f64 / 2.0, b.1 as f64 + b.3 as f64 / 2.0);
            let object: Vec<(u32, u32)> = self.pixels(k, pose).collect();
            let around = projection.grown(k, self.options.margin).map(|(lo, hi)| {
                (
                    lo.x as u32,
                    lo.y as u32,
                    hi.x.ceil() as u32,
                    hi.y.ceil() as u32,
                )
            });
            let seen = Seen {
                appearance,
                colours: around.and_then(|a| Colours::of(&frame.rgb_f, &object, a)),
                side: f64::from(b.2.max(b.3)),
                offset: k.project(pose.t) - centre,
                pose: *pose,
            };
            let new_view = self
                .views
                .iter()
                .all(|v| crate::geometry::geodesic_deg(&v.pose.r, &pose.r) >= VIEW_SPACING_DEG);
            let cap = self.options.views;
            if new_view && (self.views.len() < cap || cap > 1) {
                if self.views.len() == cap {
                    // The first tracked frame's view is the pose least drifted: the oldest other goes.
                    self.views.remove(1);
                }
                self.views.push(seen.clone());
            }
            self.appearance = Some(seen);
        }
    }

    /// The box (x, y, w, h) of `frame` where the object's colours (as last seen with confidence) are
    /// most, grown by the margin: where a full estimate searches for a long-lost object.
    fn where_colours_are(&self, frame: &TrackFrame) -> Option<[u32; 4]> {
        let seen = self.appearance.as_ref()?;
        let scales = RECOVERY_DEPTHS.map(|d| 1.0 / d);
        let (x, y, w, _) = seen
            .colours
            .as_ref()?
            .find(&frame.rgb_f, seen.side, &scales)?;
        let k = &frame.frame.k;
        let grow = (self.options.margin * w as f64).round() as u32;
        let (x0, y0) = (x.saturating_sub(grow), y.saturating_sub(grow));
        let (x1, y1) = ((x + w + grow).min(k.width), (y + w + grow).min(k.height));
        Some([x0, y0, x1 - x0, y1 - y0])
    }

    /// The mean log ratio of the object's colours to the scene's, as the first tracked frame (the
    /// estimated one, least drifted) saw them, at the mesh's vertices projected at `pose` into `frame`;
    /// None before a frame has tracked or with no vertex in the picture.
    fn colours_at(&self, frame: &TrackFrame, pose: &Pose) -> Option<f32> {
        let colours = self.views.first()?.colours.as_ref()?;
        colours.mean_at(&frame.rgb_f, self.pixels(&frame.frame.k, pose))
    }

    /// The pixels (x, y) the mesh's vertices in front of the camera project to at `pose`, those left or
    /// above the picture left out (the callers leave out those right of or below it).
    fn pixels<'a>(
        &'a self,
        k: &'a Intrinsics,
        pose: &'a Pose,
    ) -> impl Iterator<Item = (u32, u32)> + 'a {
        self.mesh.positions.iter().filter_map(|p| {
            let c = pose.apply(DVec3::from(p.map(f64::from)));
            let uv = k.project(c);
            (c.z > 0.0 && uv.x >= 0.0 && uv.y >= 0.0).then_some((uv.x as u32, uv.y as u32))
        })
    }

    /// Where the tracked mesh at `pose` projects in a picture with intrinsics `k`.
    fn projection(&self, k: &Intrinsics, pose: &Pose) -> Projection {
        Projection::of(&self.mesh.positions, k, pose)
    }

    /// The loss crop of `frame` around the mesh's projection at `pose`, its mask of `shape` (a box, not
    /// the silhouette, by default, so that the target never takes the shape of the pose being scored),
    /// with the projection's inside fraction; None when the projection misses the picture.
    fn crop(&self, frame: &mut TrackFrame, pose: &Pose, shape: Shape) -> Option<(Crop, f64)> {
        let k = frame.frame.k;
        let projection = self.projection(&k, pose);
        let (lo, hi) = projection.grown(&k, self.options.margin)?;
        frame.frame.mask = match shape {
            Shape::Box => {
                let mut mask = Mask::new(k.width, k.height);
                for y in lo.y as u32..(hi.y.ceil() as u32).min(k.height) {
                    for x in lo.x as u32..(hi.x.ceil() as u32).min(k.width) {
                        mask.set(x, y, true);
                    }
                }
                mask
            }
            Shape::Silhouette => self.silhouette(&k, pose),
        };
        product_crop_with(&frame.frame, &frame.rgb_f, self.options.side)
            .ok()
            .map(|c| (c, projection.inside))
    }

    /// The mesh's silhouette at `pose` (rendered at most [`SILHOUETTE_SIDE`] pixels a side), grown by
    /// the margin, at the picture's size.
    fn silhouette(&self, k: &Intrinsics, pose: &Pose) -> Mask {
        let factor = (SILHOUETTE_SIDE / k.width.max(k.height) as f64).min(1.0);
        let small =
            crate::cpu::raster::render_at(&self.mesh, &k.scaled(factor), pose, self.config.culling);
        let (sw, sh) = (small.width as usize, small.height as usize);
        let covered = Mask {
            width: small.width,
            height: small.height,
            data: small.rgb.iter().map(|p| p[3] > 0.5).collect(),
        };
        let mut mask = Mask::new(k.width, k.height);
        let Some((_, _, bw, bh)) = covered.bbox() else {
            return mask;
        };
        let grow = (self.options.margin * bw.max(bh) as f64).ceil() as u32;
        let grown = crate::segment::morph::dilate(sw, sh, &covered.data, grow);
        for y in 0..k.height {
            let sy = (((y as f64 + 0.5) * factor) as usize).min(sh - 1);
            for x in 0..k.width {
                let sx = (((x as f64 + 0.5) * factor) as usize).min(sw - 1);
                mask.set(x, y, grown[sy * sw + sx]);
            }
        }
        mask
    }

    /// The scoring of the mesh against a crop's `target` (RGB only: a frame's semantic map would cost
    /// more than the whole step).
    fn setup<'a>(&'a self, crop: &Crop, target: &'a LossTarget) -> ScoreSetup<'a> {
        ScoreSetup {
            mesh: &self.mesh,
            k: crop.k,
            target,
            config: &self.config,
        }
    }

    /// How refinement runs for a frame.
    fn refine_config(&self) -> RefineConfig {
        RefineConfig {
            evaluations: self.options.evaluations,
            lr: self.options.lr,
            translation: true,
            translation_lr: self.options.translation_lr,
            ..self.config.refine.unwrap_or_default()
        }
    }

    /// The best of `starts`, probed (and refined where configured) on `frame` in the crop cut around
    /// `crop_at`; with the projection's inside fraction and the loss evaluations it took.
    async fn fit(
        &self,
        backend: Backend<'_>,
        frame: &mut TrackFrame,
        starts: &[Pose],
        crop_at: &Pose,
        first_scale: f64,
    ) -> Result<(Option<(Refined, f64)>, usize), Error> {
        let Some((crop, inside)) = self.crop(frame, crop_at, self.options.shape) else {
            return Ok((None, 0));
        };
        let target = LossTarget::new(&crop.rgb, None);
        let setup = self.setup(&crop, &target);
        let mut probing = scorer(backend, setup.clone()).await?;
        let losses = probing.losses(starts).await?;
        let Some((mut pose, mut loss)) = starts
            .iter()
            .zip(losses)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(p, l)| (*p, l))
        else {
            return Ok((None, 0));
        };
        let rounds = self.options.probes + (first_scale.log2().round().max(0.0) as usize);
        for round in 0..rounds {
            let scale = first_scale * 0.5f64.powi(round as i32);
            (pose, loss) = self.probe(&mut probing, &pose, loss, scale).await?;
        }
        let refined = if self.options.evaluations > 0 {
            refine_in(backend, setup, &pose, &self.refine_config(), &mut |_| {}).await?
        } else {
            Refined {
                pose,
                loss,
                history: Vec::new(),
            }
        };
        // Each probe round scores its twelve moves and their combination.
        let evaluations = starts.len() + 13 * rounds + refined.history.len();
        Ok((Some((refined, inside)), evaluations))
    }

    /// `pose` moved by `d` probe steps (of `scale` times the first round's) along image x, y, depth and
    /// rotations about the camera's x, y, z axes through the object's centre.
    fn moved(&self, pose: &Pose, d: [f64; 6], scale: f64) -> Pose {
        let o = &self.options;
        let z = pose.t.z;
        let shift = DVec3::new(
            d[0] * o.probe_shift,
            d[1] * o.probe_shift,
            d[2] * o.probe_depth,
        );
        let turn = glam::DMat3::from_rotation_z((d[5] * o.probe_deg * scale).to_radians())
            * glam::DMat3::from_rotation_y((d[4] * o.probe_deg * scale).to_radians())
            * glam::DMat3::from_rotation_x((d[3] * o.probe_deg * scale).to_radians());
        Pose {
            r: turn * pose.r,
            t: pose.t + shift * z * scale,
        }
    }

    /// One round of probing: the twelve moves' losses, a parabola per coordinate, the combined move
    /// scored too; the lowest-loss pose of all (never worse than `pose`) and its loss.
    async fn probe(
        &self,
        scorer: &mut impl Scorer,
        pose: &Pose,
        centre: f32,
        scale: f64,
    ) -> Result<(Pose, f32), Error> {
        let mut poses = Vec::with_capacity(13);
        for axis in 0..6 {
            for sign in [-1.0, 1.0] {
                let mut d = [0.0; 6];
                d[axis] = sign;
                poses.push(self.moved(pose, d, scale));
            }
        }
        let losses = scorer.losses(&poses).await?;
        let mut d = [0.0; 6];
        for (axis, step) in d.iter_mut().enumerate() {
            let (minus, plus) = (losses[2 * axis] as f64, losses[2 * axis + 1] as f64);
            let curvature = minus - 2.0 * centre as f64 + plus;
            *step = if curvature > 1e-9 {
                (0.5 * (minus - plus) / curvature).clamp(-1.5, 1.5)
            } else if minus.min(plus) < centre as f64 {
                if minus < plus {
                    -1.0
                } else {
                    1.0
                }
            } else {
                0.0
            };
        }
        let combined = self.moved(pose, d, scale);
        let combined_loss = scorer.losses(std::slice::from_ref(&combined)).await?[0];
        let mut best = (*pose, centre);
        for (p, l) in poses
            .iter()
            .zip(&losses)
            .chain([(&combined, &combined_loss)])
        {
            if *l < best.1 {
                best = (*p, *l);
            }
        }
        Ok(best)
    }

    /// Whether a crop cut around `a` still serves `b`: the projected centre within a tenth of the
    /// object's projected size, the distance within 5% and the rotation within 10 degrees.
    fn near(&self, k: &Intrinsics, a: &Pose, b: &Pose) -> bool {
        let size = 2.0 * k.fx * self.radius / a.t.z.max(1e-6);
        k.project(a.t).distance(k.project(b.t)) < 0.1 * size
            && (a.t.z - b.t.z).abs() < 0.05 * a.t.z
            && crate::geometry::geodesic_deg(&a.r, &b.r) < 10.0
    }

    /// The poses where an appearance of the object matches `frame` best, with the match's score: the
    /// rotation it was seen at, its distance then scaled by the match's size.
    fn matched_poses(&self, seen: &Seen, frame: &TrackFrame) -> Vec<(f32, Pose)> {
        let k = &frame.frame.k;
        seen.appearance
            .find(
                &frame.rgb_f,
                &RECOVERY_DEPTHS.map(|d| 1.0 / d),
                RECOVERY_MATCHES,
            )
            .iter()
            .map(|m| {
                let uv = m.centre + seen.offset * m.scale;
                let pose = Pose {
                    r: seen.pose.r,
                    t: k.back_project(uv.x, uv.y, seen.pose.t.z / m.scale),
                };
                (m.score, pose)
            })
            .collect()
    }

    /// The poses a lost track is searched at before any frame has tracked (no appearance to match): the
    /// last good rotation at each of [`RECOVERY_DEPTHS`] times its distance, on a grid over the picture
    /// half the object's projected size apart (wider where that would be more than
    /// [`MAX_RECOVERY_POSITIONS`]).
    fn search_poses(&self, k: &Intrinsics) -> Vec<Pose> {
        let (w, h) = (k.width as f64, k.height as f64);
        let mut poses = Vec::new();
        for factor in RECOVERY_DEPTHS {
            let z = factor * self.pose.t.z.max(1e-3);
            let diameter = 2.0 * k.fx.max(k.fy) * self.radius / z;
            let mut step = (0.5 * diameter).max(8.0);
            while ((w / step).ceil() * (h / step).ceil()) as usize > MAX_RECOVERY_POSITIONS {
                step *= 1.25;
            }
            let (nx, ny) = ((w / step).ceil() as usize, (h / step).ceil() as usize);
            for j in 0..ny {
                for i in 0..nx {
                    let uv = DVec2::new(
                        (i as f64 + 0.5) * w / nx as f64,
                        (j as f64 + 0.5) * h / ny as f64,
                    );
                    poses.push(Pose {
                        r: self.pose.r,
                        t: k.back_project(uv.x, uv.y, z),
                    });
                }
            }
        }
        poses
    }

    /// A lost track's search: every candidate (`given`, else the appearance matches, or the grid before
    /// any) scored once in its own crop, the best probed; with the loss evaluations it took.
    async fn search(
        &self,
        backend: Backend<'_>,
        frame: &mut TrackFrame,
        given: Option<Pose>,
    ) -> Result<(Option<(Refined, f64)>, usize), Error> {
        let mut best: Option<(f32, Pose)> = None;
        // Matched as it was last seen with confidence, as the estimate saw it (the pose least drifted)
        // and in the kept views' turn, each at the rotation and distance it was seen at; the best
        // matches of all are scored.
        let others = self.views.get(1..).unwrap_or_default();
        let turn = (self.lost_streak * VIEWS_PER_FRAME) % others.len().max(1);
        let seen: Vec<&Seen> = self
            .appearance
            .iter()
            .chain(self.views.first())
            .chain(
                others
                    .iter()
                    .cycle()
                    .skip(turn)
                    .take(VIEWS_PER_FRAME.min(others.len())),
            )
            .collect();
        let candidates = match given {
            Some(pose) => vec![pose],
            None if seen.is_empty() => self.search_poses(&frame.frame.k),
            None => {
                let mut matched: Vec<(f32, Pose)> = seen
                    .iter()
                    .flat_map(|s| self.matched_poses(s, frame))
                    .collect();
                matched.sort_by(|a, b| b.0.total_cmp(&a.0));
                matched
                    .into_iter()
                    .take(RECOVERY_CANDIDATES)
                    .map(|(_, pose)| pose)
                    .collect()
            }
        };
        let mut evaluations = 0;
        for pose in &candidates {
            let Some((crop, inside)) = self.crop(frame, pose, Shape::Box) else {
                continue;
            };
            if inside < self.options.min_inside {
                continue;
            }
            let target = LossTarget::new(&crop.rgb, None);
            let loss = scorer(backend, self.setup(&crop, &target))
                .await?
                .losses(std::slice::from_ref(pose))
                .await?[0];
            evaluations += 1;
            if best.is_none_or(|(b, _)| loss < b) {
                best = Some((loss, *pose));
            }
        }
        let Some((_, start)) = best else {
            return Ok((None, evaluations));
        };
        let (found, fitted) = self
            .fit(backend, frame, &[start], &start, RECOVERY_SCALE)
            .await?;
        Ok((found, evaluations + fitted))
    }
}
