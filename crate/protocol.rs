//! One BOP pair prepared under a protocol.
//!
//! - *paper* (to reproduce the paper's numbers): GT visible masks, the paper's crops, the mesh moved into
//!   the object's model frame with the reference GT pose, and the query's GT translation.
//! - *product* (only what a user has: both masks, the reference's depth, both K): square crops, the mesh in
//!   the reference camera frame with the object's estimated centre at the origin (so the identity is the reference view and a
//!   candidate rotation is the relative rotation itself), and the translation estimated from the masks.
//!
//! Both keep the GT poses, for scoring only: the estimate sees the mesh, the crops and `translation`.

use crate::capture::bop::{BopFrame, BopScene, DepthDir};
use crate::capture::Frame;
use crate::crop::{paper_crops, product_crops, CropError, Crops};
use crate::features::{FeatureExtractor, SemanticMaps};
use crate::geometry::{Intrinsics, Pose};
use crate::mesh::{Mesh, MeshOptions};
use crate::segment::semantic::SemanticPrior;
use crate::segment::{segment_frame, BoxPx, Hints, SegmentError, SegmentOptions};
use crate::Error;
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// How a pair is prepared and how much ground truth the estimate may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Protocol {
    /// GT masks and GT query translation; the mesh in the object's model frame.
    #[default]
    Paper,
    /// Masks only; the mesh in the reference camera frame; the translation from the masks.
    Product,
}

impl std::str::FromStr for Protocol {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "paper" => Ok(Self::Paper),
            "product" => Ok(Self::Product),
            _ => Err(format!("unknown protocol {s:?}: use paper or product")),
        }
    }
}

/// Where a BOP pair's masks come from, as `eval --masks` names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Masks {
    /// The GT visible masks.
    #[default]
    Gt,
    /// Segmented inside each image's visible box (`bbox_visib`), as a user's box would be: the
    /// reference from its depth and colour, the query from colour. The GT masks only score them.
    Box,
}

impl std::str::FromStr for Masks {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "gt" => Ok(Self::Gt),
            "box" => Ok(Self::Box),
            _ => Err(format!("unknown mask source {s:?}: use gt or box")),
        }
    }
}

/// Where one BOP frame's mask comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MaskFrom {
    /// The GT visible mask.
    Gt,
    /// Segmented inside the GT visible box (`bbox_visib`).
    VisibleBox,
    /// Segmented inside this box.
    Box(BoxPx),
}

impl MaskFrom {
    /// As the search sees a query mask from this source: given (GT) or segmented (a box).
    pub fn as_query_mask(self) -> crate::solve::QueryMask {
        match self {
            MaskFrom::Gt => crate::solve::QueryMask::Given,
            MaskFrom::VisibleBox | MaskFrom::Box(_) => crate::solve::QueryMask::Segmented,
        }
    }
}

impl Masks {
    /// The reference's and the query's sources.
    pub fn sources(self) -> [MaskFrom; 2] {
        match self {
            Masks::Gt => [MaskFrom::Gt; 2],
            Masks::Box => [MaskFrom::VisibleBox; 2],
        }
    }
}

/// Where the mesh and the query translation come from.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Placement {
    /// The paper protocol's oracle: the reference GT pose moves the mesh into the model frame, and the
    /// query's GT translation is used as is.
    Paper {
        /// Reference model-to-camera pose.
        reference_gt: Pose,
        /// Query translation (metres).
        query_translation: DVec3,
    },
    /// Product mode: no ground truth.
    Product,
}

impl Protocol {
    /// A frame's two crop levels under this protocol.
    pub fn crops(self, frame: &Frame) -> Result<Crops, CropError> {
        match self {
            Protocol::Paper => paper_crops(frame),
            Protocol::Product => product_crops(frame),
        }
    }
}

impl Placement {
    /// How a BOP pair with these GT poses is placed under `protocol`.
    pub fn of(protocol: Protocol, reference_gt: &Pose, query_gt: &Pose) -> Self {
        match protocol {
            Protocol::Paper => Placement::Paper {
                reference_gt: *reference_gt,
                query_translation: query_gt.t,
            },
            Protocol::Product => Placement::Product,
        }
    }

    /// The protocol this placement belongs to.
    pub fn protocol(&self) -> Protocol {
        match self {
            Placement::Paper { .. } => Protocol::Paper,
            Placement::Product => Protocol::Product,
        }
    }
}

/// A reference/query pair prepared for render-and-compare: all that an estimate sees.
#[derive(Debug, Clone)]
pub struct Pair {
    /// The protocol it was prepared under.
    pub protocol: Protocol,
    /// Reference crops (crop 1 carries depth).
    pub reference: Crops,
    /// Query crops.
    pub query: Crops,
    /// The reference mesh in the frame the search rotates.
    pub mesh: Mesh,
    /// Reference camera frame -> mesh frame (paper: the inverse reference GT pose; product: minus the
    /// object's estimated centre).
    pub mesh_frame: Pose,
    /// The query translation renders start from: GT (paper) or estimated from the masks (product).
    pub translation: DVec3,
    /// Whether `translation` is the query's GT (the paper protocol; a product-protocol evaluation's
    /// diagnosis, [`BopPair::with_gt_translation`]): the search and the refinement then hold it.
    pub translation_given: bool,
    /// How the mesh was built.
    pub mesh_options: MeshOptions,
    /// Semantic maps (reference crop 1 in the mesh, query crop 2 in the loss), when computed.
    pub semantic: Option<SemanticMaps>,
}

impl Pair {
    /// Crops both frames, builds the reference mesh and places it.
    pub fn prepare(
        reference: &Frame,
        query: &Frame,
        mesh: &MeshOptions,
        placement: Placement,
    ) -> Result<Self, Error> {
        let protocol = placement.protocol();
        let (reference_crops, query_crops) = (protocol.crops(reference)?, protocol.crops(query)?);
        let camera_mesh = Mesh::build(&reference_crops.crop1, mesh)?;
        let (mesh_frame, translation) = match placement {
            Placement::Paper {
                reference_gt,
                query_translation,
            } => (reference_gt.inverse(), query_translation),
            Placement::Product => {
                let centre = crate::translation::object_centre(&camera_mesh);
                let t = crate::translation::from_masks(reference, centre, query)?;
                let frame = Pose {
                    r: DMat3::IDENTITY,
                    t: -centre,
                };
                (frame, t)
            }
        };
        Ok(Self {
            protocol,
            mesh: camera_mesh.transformed(&mesh_frame),
            mesh_frame,
            translation,
            translation_given: protocol == Protocol::Paper,
            reference: reference_crops,
            query: query_crops,
            mesh_options: *mesh,
            semantic: None,
        })
    }

    /// Computes the semantic maps and puts the reference's into the mesh's spare channels.
    pub fn with_semantic(mut self, extractor: &FeatureExtractor) -> Result<Self, Error> {
        self.add_semantic(extractor)?;
        Ok(self)
    }

    /// [`Pair::with_semantic`] in place.
    pub fn add_semantic(&mut self, extractor: &FeatureExtractor) -> Result<(), Error> {
        let maps = SemanticMaps::compute(extractor, &self.reference.crop1, &self.query)?;
        self.mesh.set_semantic(&maps.reference);
        self.semantic = Some(maps);
        Ok(())
    }

    /// The reference mesh rebuilt with another pixel stride (same filter, same frame, same attributes).
    pub fn mesh_at_stride(&self, stride: u32) -> Result<Mesh, Error> {
        let opts = MeshOptions {
            stride,
            ..self.mesh_options
        };
        let mut mesh = Mesh::build(&self.reference.crop1, &opts)?.transformed(&self.mesh_frame);
        if let Some(maps) = &self.semantic {
            mesh.set_semantic(&maps.reference);
        }
        Ok(mesh)
    }

    /// Intrinsics of the loss image (query crop 2).
    pub fn loss_k(&self) -> Intrinsics {
        self.query.crop2.k
    }

    /// How far the camera of `pose` (mesh frame to camera) looks at the mesh from where the reference
    /// camera did, in degrees: the angle at the point the search turns the mesh about (the mesh frame's
    /// origin: the object's estimated centre, or the model's origin) between the two cameras' centres.
    /// A roll about the line of sight changes nothing; 90 sees the reference's surface edge-on.
    pub fn view_change_deg(&self, pose: &Pose) -> f64 {
        // Each camera's centre in the mesh frame is its camera-to-mesh pose's translation.
        let camera = pose.inverse().t;
        camera.angle_between(self.mesh_frame.t).to_degrees()
    }

    /// The relative rotation (reference camera -> query camera) of an estimated mesh rotation `r`.
    pub fn relative_rotation(&self, r: &DMat3) -> DMat3 {
        *r * self.mesh_frame.r
    }
}

/// How well the masks made from boxes match the GT visible masks (intersection over union).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MaskIou {
    /// The reference's mask.
    pub reference: f64,
    /// The query's mask.
    pub query: f64,
    /// How many of the two segmentations found nothing and fell back to the whole box.
    #[serde(default)]
    pub box_fallbacks: u32,
}

/// The box a frame's mask is segmented in, or `None` where its GT mask is kept.
fn mask_box(scene: &BopScene, imid: u32, obj: u32, from: MaskFrom) -> Result<Option<BoxPx>, Error> {
    Ok(match from {
        MaskFrom::Gt => None,
        MaskFrom::Box(b) => Some(b),
        MaskFrom::VisibleBox => {
            let [x, y, w, h] = scene.visible_box(imid, obj)?.map(|v| v.max(0.0) as u32);
            Some(BoxPx { x, y, w, h })
        }
    })
}

/// Replaces a frame's mask (GT, or empty) by the segmentation inside `bbox` (from depth where the frame has
/// depth) with `hints`, and returns the segmentation's IoU against the mask it replaced and whether it fell back
/// to the whole box. An evaluation must score every pair: where the segmentation finds nothing, or less
/// than its own floor of the box (a user would be asked to mark the object), the box itself is the mask.
pub fn segmented(bbox: BoxPx, hints: &Hints, frame: &mut Frame) -> Result<(f64, bool), Error> {
    let opts = SegmentOptions::default();
    let seg = segment_frame(frame, bbox, hints, &opts);
    let box_area = f64::from(bbox.w) * f64::from(bbox.h);
    let (mask, fallback) = match seg {
        // Less than the segmenter's own floor of the box is not a plausible object in a box drawn
        // around it (and can be too small a crop for the features): like nothing found.
        Ok(s) if s.mask.count() as f64 >= opts.min_fill * box_area => (s.mask, false),
        Ok(_) | Err(SegmentError::Empty(_)) => {
            let b = bbox.checked(frame.mask.width, frame.mask.height)?;
            let mut m = crate::capture::Mask::new(frame.mask.width, frame.mask.height);
            for y in b.y..b.y1() {
                for x in b.x..b.x1() {
                    m.set(x, y, true);
                }
            }
            (m, true)
        }
        Err(e) => {
            return Err(Error::Capture(crate::capture::CaptureError::Invalid(
                format!("{}: {e}", frame.provenance),
            )))
        }
    };
    let iou = mask.iou(&frame.mask);
    frame.mask = mask;
    Ok((iou, fallback))
}

/// BOP image `imid`'s frame of object `obj` with depth from `depth_dir` (a reference), its mask from
/// `from`; where segmented in a box, also the IoU against the GT mask and whether it fell back to the box.
pub fn reference_frame(
    scene: &BopScene,
    imid: u32,
    obj: u32,
    depth_dir: DepthDir,
    from: MaskFrom,
) -> Result<(BopFrame, Option<(f64, bool)>), Error> {
    let mut r = scene.frame(imid, obj, Some(depth_dir))?;
    let segmentation = mask_box(scene, imid, obj, from)?
        .map(|b| segmented(b, &Hints::none(), &mut r.frame))
        .transpose()?;
    Ok((r, segmentation))
}

/// The query's hints for its box: the semantic prior learnt from the reference's mask as it now is
/// (segmented or GT), unless the reference fell back to its whole box or its object is too small to
/// learn from.
pub fn query_hints(
    prior: Option<&SemanticPrior<'_>>,
    reference: &Frame,
    reference_fell_back: bool,
    query: &Frame,
    bbox: BoxPx,
) -> Result<Hints, Error> {
    let Some(sp) = prior.filter(|_| !reference_fell_back) else {
        return Ok(Hints::none());
    };
    Ok(Hints {
        prior: sp.for_query(&reference.rgb, &reference.mask, &query.rgb, &bbox)?,
        ..Hints::none()
    })
}

/// A BOP pair: the prepared pair and the ground truth that scores it.
#[derive(Debug, Clone)]
pub struct BopPair {
    /// What the estimate sees.
    pub pair: Pair,
    /// Reference GT model-to-camera pose (scoring; the paper protocol also places the mesh with it).
    pub reference_gt: Pose,
    /// Query GT model-to-camera pose (scoring; the paper protocol also takes its translation).
    pub query_gt: Pose,
    /// How well the masks made from boxes match the GT visible masks (None with GT masks).
    pub mask_iou: Option<MaskIou>,
    /// The reference and the query as the pair was prepared from them (for a reproduction bundle).
    pub frames: [Frame; 2],
}

impl std::ops::Deref for BopPair {
    type Target = Pair;
    fn deref(&self) -> &Pair {
        &self.pair
    }
}

impl BopPair {
    /// Loads and prepares image `reference` (with depth from `depth_dir`) and image `query` of object `obj`,
    /// with their masks from `masks` (reference, query); a query segmented from a box is helped by
    /// `prior` where given (learnt from the reference's mask, segmented first), else uses colour alone.
    #[allow(clippy::too_many_arguments)] // a pair's identity and how it is prepared, each a plain value
    pub fn load(
        scene: &BopScene,
        reference: u32,
        query: u32,
        obj: u32,
        depth_dir: DepthDir,
        mesh: &MeshOptions,
        protocol: Protocol,
        masks: [MaskFrom; 2],
        prior: Option<&SemanticPrior<'_>>,
    ) -> Result<Self, Error> {
        let (r, reference_segmented) = reference_frame(scene, reference, obj, depth_dir, masks[0])?;
        let mut q: BopFrame = scene.frame(query, obj, None)?;
        let query_box = mask_box(scene, query, obj, masks[1])?;
        let mask_iou = (reference_segmented.is_some() || query_box.is_some())
            .then(|| -> Result<MaskIou, Error> {
                let (reference, fr) = reference_segmented.unwrap_or((1.0, false));
                let (query, fq) = match query_box {
                    Some(b) => {
                        let hints = query_hints(prior, &r.frame, fr, &q.frame, b)?;
                        segmented(b, &hints, &mut q.frame)?
                    }
                    None => (1.0, false),
                };
                Ok(MaskIou {
                    reference,
                    query,
                    box_fallbacks: u32::from(fr) + u32::from(fq),
                })
            })
            .transpose()?;
        let placement = Placement::of(protocol, &r.gt, &q.gt);
        Ok(Self {
            pair: Pair::prepare(&r.frame, &q.frame, mesh, placement)?,
            reference_gt: r.gt,
            query_gt: q.gt,
            mask_iou,
            frames: [r.frame, q.frame],
        })
    }

    /// How the pair was placed.
    pub fn placement(&self) -> Placement {
        Placement::of(self.protocol, &self.reference_gt, &self.query_gt)
    }

    /// Computes the semantic maps (see [`Pair::with_semantic`]).
    pub fn with_semantic(self, extractor: &FeatureExtractor) -> Result<Self, Error> {
        Ok(Self {
            pair: self.pair.with_semantic(extractor)?,
            ..self
        })
    }

    /// The pair with the query's GT translation given and held (a diagnosis of what the estimated
    /// translation costs: under the product protocol, the object's centre where the GT pose puts it;
    /// the paper protocol's pair already has it).
    pub fn with_gt_translation(mut self) -> Self {
        self.pair.translation = self.gt_pose().t;
        self.pair.translation_given = true;
        self
    }

    /// The pose of the mesh that reproduces the query exactly: R_q R_r^T applied in the reference camera
    /// frame, brought into the mesh frame (paper protocol: `query_gt` itself).
    pub fn gt_pose(&self) -> Pose {
        self.query_gt
            .after(&self.reference_gt.inverse())
            .after(&self.mesh_frame.inverse())
    }

    /// The query's model-to-camera rotation implied by an estimated mesh rotation `r` (for scoring against
    /// `query_gt`: its geodesic error equals the relative rotation's).
    pub fn query_rotation(&self, r: &DMat3) -> DMat3 {
        self.relative_rotation(r) * self.reference_gt.r
    }
}
