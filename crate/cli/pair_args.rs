//! Arguments shared by the commands that read one BOP pair.

use clap::Args;
use refpose::capture::bop::{BopScene, DepthDir};
use refpose::features::FeatureExtractor;
use refpose::mesh::MeshOptions;
use refpose::protocol::{BopPair, MaskFrom, Masks, Protocol};
use refpose::segment::semantic::SemanticPrior;
use refpose::segment::{BoxPx, PriorOptions};
use refpose::surface_filter::SurfaceFilter;
use std::path::PathBuf;

/// Where a pair comes from.
#[derive(Args, Debug, Clone)]
pub(crate) struct PairArgs {
    /// BOP dataset folder (holding test/NNNNNN) or a scene folder; without it, `estimate` reads plain
    /// files and phone captures.
    #[arg(long)]
    pub(crate) bop: Option<PathBuf>,
    /// Scene id.
    #[arg(long, default_value_t = 2)]
    pub(crate) scene: u32,
    /// Object id (with --bop).
    #[arg(long)]
    pub(crate) obj: Option<u32>,
    /// Depth folder of the reference: depth (sensor) or depth_render (rendered from the models).
    #[arg(long, default_value = "depth")]
    pub(crate) depth_dir: DepthDir,
    /// Mesh pixel stride (1 = one vertex per pixel).
    #[arg(long, default_value_t = 1)]
    pub(crate) stride: u32,
    /// Long-edge filter ratio (4; 10 for YCB-V).
    #[arg(long, default_value_t = 4.0)]
    pub(crate) edge_ratio: f64,
    /// Drop the reference's masked depth pixels that stand off the surface around them: off, on, or the
    /// filter's JSON ({"radius":6,"tolerance":0.02,"passes":2,"fill":8}).
    #[arg(long, default_value = "off", value_parser = refpose::surface_filter::parse)]
    pub(crate) surface_filter: ::std::option::Option<SurfaceFilter>,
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
    /// A query segmented from a box uses colour alone, without the foreground prior learnt from the
    /// semantic features of the reference's mask.
    #[arg(long)]
    pub(crate) no_box_prior: bool,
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

    /// How the reference's mesh is built.
    pub(crate) fn mesh_options(&self) -> MeshOptions {
        MeshOptions {
            stride: self.stride,
            edge_ratio: self.edge_ratio,
            surface_filter: self.surface_filter,
        }
    }

    /// Opens the scene and prepares the pair `reference` -> `query` under the chosen protocol.
    pub(crate) fn load(&self, reference: u32, query: u32) -> Result<BopPair, refpose::Error> {
        self.load_with(reference, query, None)
    }

    /// The semantic prior of a query segmented from a box, from `extractor` (unless --no-box-prior).
    pub(crate) fn box_prior<'a>(
        &self,
        extractor: Option<&'a FeatureExtractor>,
    ) -> Option<SemanticPrior<'a>> {
        extractor
            .filter(|_| !self.no_box_prior)
            .map(|extractor| SemanticPrior {
                extractor,
                options: PriorOptions::default(),
            })
    }

    /// [`PairArgs::load`], a query segmented from a box helped by the semantic prior where `extractor`
    /// is given.
    pub(crate) fn load_with(
        &self,
        reference: u32,
        query: u32,
        extractor: Option<&FeatureExtractor>,
    ) -> Result<BopPair, refpose::Error> {
        let need = |what: &str| refpose::Error::Config(format!("a BOP pair needs {what}"));
        let bop = self.bop.as_ref().ok_or_else(|| need("--bop DIR"))?;
        let obj = self.obj.ok_or_else(|| need("--obj ID"))?;
        let scene = BopScene::open(bop, self.scene)?;
        BopPair::load(
            &scene,
            reference,
            query,
            obj,
            self.depth_dir,
            &self.mesh_options(),
            self.protocol,
            self.mask_sources(),
            self.box_prior(extractor).as_ref(),
        )
    }
}
