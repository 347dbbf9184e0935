//! The paper protocol for one BOP pair: GT visible masks, the crops of DESIGN.md §1 step 2, the mesh moved
//! into the object's model frame with the reference GT pose, and the query's GT translation.

use crate::capture::bop::{BopFrame, BopScene, DepthDir};
use crate::crop::{paper_crops, PaperCrops};
use crate::features::{FeatureExtractor, SemanticMaps};
use crate::geometry::{Intrinsics, Pose};
use crate::mesh::{Mesh, MeshOptions};
use crate::Error;

/// A reference/query pair prepared for render-and-compare.
#[derive(Debug, Clone)]
pub struct PaperPair {
    /// Reference crops (crop 1 carries depth).
    pub reference: PaperCrops,
    /// Query crops.
    pub query: PaperCrops,
    /// The reference mesh in the object model frame: p_m = R_r^T (p_c - t_r).
    pub mesh: Mesh,
    /// Reference GT model-to-camera pose.
    pub reference_gt: Pose,
    /// Query GT model-to-camera pose.
    pub query_gt: Pose,
    /// How the mesh was built.
    pub mesh_options: MeshOptions,
    /// Semantic maps (reference crop 1 in the mesh, query crop 2 in the loss), when computed.
    pub semantic: Option<SemanticMaps>,
}

impl PaperPair {
    /// Loads and prepares image `reference` (with depth from `depth_dir`) and image `query` of object `obj`.
    pub fn load(
        scene: &BopScene,
        reference: u32,
        query: u32,
        obj: u32,
        depth_dir: DepthDir,
        mesh: &MeshOptions,
    ) -> Result<Self, Error> {
        let r: BopFrame = scene.frame(reference, obj, Some(depth_dir))?;
        let q: BopFrame = scene.frame(query, obj, None)?;
        let reference_crops = paper_crops(&r.frame)?;
        let query_crops = paper_crops(&q.frame)?;
        let camera_mesh = Mesh::build(&reference_crops.crop1, mesh)?;
        Ok(Self {
            mesh: camera_mesh.transformed(&r.gt.inverse()),
            reference: reference_crops,
            query: query_crops,
            reference_gt: r.gt,
            query_gt: q.gt,
            mesh_options: *mesh,
            semantic: None,
        })
    }

    /// Computes the semantic maps and puts the reference's into the mesh's spare channels.
    pub fn with_semantic(mut self, extractor: &FeatureExtractor) -> Result<Self, Error> {
        let maps = SemanticMaps::compute(extractor, &self.reference.crop1, &self.query)?;
        self.mesh.set_semantic(&maps.reference);
        self.semantic = Some(maps);
        Ok(self)
    }

    /// The reference mesh rebuilt with another pixel stride (same filter, same frame, same attributes).
    pub fn mesh_at_stride(&self, stride: u32) -> Result<Mesh, Error> {
        let opts = MeshOptions {
            stride,
            ..self.mesh_options
        };
        let mut mesh =
            Mesh::build(&self.reference.crop1, &opts)?.transformed(&self.reference_gt.inverse());
        if let Some(maps) = &self.semantic {
            mesh.set_semantic(&maps.reference);
        }
        Ok(mesh)
    }

    /// Intrinsics of the loss image (query crop 2).
    pub fn loss_k(&self) -> Intrinsics {
        self.query.crop2.k
    }

    /// Ground-truth relative rotation R_q R_r^T as a pose with the query's GT translation, for a mesh in the
    /// reference camera frame; in the model frame the same render is `query_gt`.
    pub fn gt_relative(&self) -> Pose {
        self.query_gt.after(&self.reference_gt.inverse())
    }
}
