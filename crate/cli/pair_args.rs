//! Arguments shared by the commands that read one BOP pair.

use clap::Args;
use refpose::capture::bop::{BopScene, DepthDir};
use refpose::mesh::MeshOptions;
use refpose::protocol::PaperPair;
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
}

impl PairArgs {
    /// Opens the scene and prepares the pair `reference` -> `query` under the paper protocol.
    pub(crate) fn load(&self, reference: u32, query: u32) -> Result<PaperPair, refpose::Error> {
        let scene = BopScene::open(&self.bop, self.scene)?;
        let opts = MeshOptions {
            stride: self.stride,
            edge_ratio: self.edge_ratio,
        };
        PaperPair::load(&scene, reference, query, self.obj, self.depth_dir, &opts)
    }
}
