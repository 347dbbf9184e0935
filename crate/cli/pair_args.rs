//! Arguments shared by the commands that read one BOP pair.

use clap::Args;
use refpose::capture::bop::{BopScene, DepthDir};
use refpose::mesh::MeshOptions;
use refpose::protocol::{BopPair, MaskFrom, Masks, Protocol};
use refpose::segment::BoxPx;
use std::path::PathBuf;

/// Where a pair comes from.
#[derive(Args, Debug, Clone)]
pub(crate) struct PairArgs {
    /// BOP dataset folder (holding test/NNNNNN) or a scene folder.
    #[arg(long)]
    pub(crate) bop: PathBuf,
    /// Scene id.
    #[arg(long, default_value_t = 2)]
    pub(crate) scene: u32,
    /// Object id.
    #[arg(long)]
    pub(crate) obj: u32,
    /// Depth folder of the reference: depth (sensor) or depth_render (rendered from the models).
    #[arg(long, default_value = "depth")]
    pub(crate) depth_dir: DepthDir,
    /// Mesh pixel stride (1 = one vertex per pixel).
    #[arg(long, default_value_t = 1)]
    pub(crate) stride: u32,
    /// Long-edge filter ratio (4; 10 for YCB-V).
    #[arg(long, default_value_t = 4.0)]
    pub(crate) edge_ratio: f64,
    /// paper (GT masks and translation, the mesh in the model frame) or product (masks only: the mesh in
    /// the reference camera frame, the translation estimated from the masks).
    #[arg(long, default_value = "paper")]
    pub(crate) protocol: Protocol,
    /// Masks: gt (the GT visible masks) or box (segmented inside each image's bbox_visib).
    #[arg(long, default_value = "gt")]
    pub(crate) masks: Masks,
    /// The reference's mask segmented inside this box, x,y,w,h (depth and colour), instead of --masks.
    #[arg(long)]
    pub(crate) ref_box: Option<BoxPx>,
    /// The query's mask segmented inside this box, x,y,w,h (colour), instead of --masks.
    #[arg(long)]
    pub(crate) query_box: Option<BoxPx>,
}

impl PairArgs {
    /// The reference's and the query's mask sources: a given box wins over --masks.
    pub(crate) fn mask_sources(&self) -> [MaskFrom; 2] {
        let [r, q] = self.masks.sources();
        [
            self.ref_box.map_or(r, MaskFrom::Box),
            self.query_box.map_or(q, MaskFrom::Box),
        ]
    }

    /// Opens the scene and prepares the pair `reference` -> `query` under the chosen protocol.
    pub(crate) fn load(&self, reference: u32, query: u32) -> Result<BopPair, refpose::Error> {
        let scene = BopScene::open(&self.bop, self.scene)?;
        let opts = MeshOptions {
            stride: self.stride,
            edge_ratio: self.edge_ratio,
        };
        BopPair::load(
            &scene,
            reference,
            query,
            self.obj,
            self.depth_dir,
            &opts,
            self.protocol,
            self.mask_sources(),
        )
    }
}
