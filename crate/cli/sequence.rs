//! `refpose sequence`: a tracking test video with known poses (see `refpose::track::sequence`): a BOP
//! object's model along a path through some images' GT poses, over another image of the scene.

use super::CliResult;
use clap::Args;
use refpose::capture::bop::BopScene;
use refpose::capture::{decode, ply, y4m};
use refpose::track::sequence::{path, render_frame, without_object, PathTiming, SequenceTruth};
use std::io::Write;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub(crate) struct SequenceArgs {
    /// BOP dataset folder (holding test/NNNNNN and models/).
    #[arg(long)]
    bop: PathBuf,
    /// Scene id.
    #[arg(long, default_value_t = 2)]
    scene: u32,
    /// Object id.
    #[arg(long)]
    obj: u32,
    /// The reference image: the truth's relative rotations are to its GT pose.
    #[arg(long = "ref")]
    reference: u32,
    /// The image the path's poses come from, in order (comma-separated ids); the first is also where
    /// the path starts, holds and leaves from.
    #[arg(long, value_delimiter = ',', required = true)]
    keys: Vec<u32>,
    /// The image drawn behind the object (its own view of the object filled in from around it).
    #[arg(long)]
    background: u32,
    /// The object's model (default: BOP/models/obj_OBJ.ply).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Frames per second.
    #[arg(long, default_value_t = 10)]
    fps: u32,
    /// Seconds held still at the first key (time for a full estimate).
    #[arg(long, default_value_t = 3.0)]
    hold: f64,
    /// Seconds from one key to the next.
    #[arg(long, default_value_t = 2.0)]
    segment: f64,
    /// Seconds out of the picture.
    #[arg(long, default_value_t = 1.5)]
    away: f64,
    /// The key (its place in --keys, from 0) the object comes back at after leaving the picture: it
    /// turns while away, and is held there at the end (0: back as it left).
    #[arg(long, default_value_t = 0)]
    back_at: usize,
    /// The video (YUV4MPEG2).
    #[arg(long)]
    out: PathBuf,
    /// Write each frame's number into its bottom 8 rows (16 blocks, black or white, lowest bit left) so
    /// that a test can tell which frame a camera delivered.
    #[arg(long)]
    barcode: bool,
    /// Its ground truth (JSON: K, the reference's GT pose, per frame the pose, the relative rotation, the
    /// fraction inside the picture and the box).
    #[arg(long)]
    truth: PathBuf,
}

pub(crate) fn run(a: SequenceArgs) -> CliResult {
    if a.back_at >= a.keys.len() {
        return Err(format!(
            "--back-at {} names no key: there are {} (count from 0)",
            a.back_at,
            a.keys.len()
        )
        .into());
    }
    let scene = BopScene::open(&a.bop, a.scene)?;
    let model_path = a
        .model
        .clone()
        .unwrap_or_else(|| a.bop.join(format!("models/obj_{:06}.ply", a.obj)));
    let model = ply::read_model(&decode::read_file(&model_path)?)
        .map_err(|e| format!("{}: {e}", model_path.display()))?;
    let background = scene.frame(a.background, a.obj, None)?;
    let k = background.frame.k;
    let behind = without_object(&background.frame.rgb, &background.frame.mask);
    let (_, reference) = scene.instance(a.reference, a.obj)?;
    let keys = a
        .keys
        .iter()
        .map(|&id| scene.instance(id, a.obj).map(|(_, pose)| pose))
        .collect::<Result<Vec<_>, _>>()?;
    let radius = model
        .positions
        .iter()
        .map(|p| glam::DVec3::from(p.map(f64::from)).length())
        .fold(0.0, f64::max);
    let timing = PathTiming {
        fps: a.fps,
        hold_s: a.hold,
        segment_s: a.segment,
        away_s: a.away,
        ..PathTiming::default()
    };
    let poses = path(&keys, &k, radius, &timing, a.back_at);
    let file = std::fs::File::create(&a.out)
        .map_err(|e| format!("cannot write {}: {e}", a.out.display()))?;
    let mut video = std::io::BufWriter::new(file);
    video.write_all(&y4m::header(k.width, k.height, a.fps))?;
    let mut frames = Vec::with_capacity(poses.len());
    for pose in &poses {
        let (mut img, truth) = render_frame(&model, &k, pose, &reference, &behind);
        if a.barcode {
            barcode(&mut img, frames.len());
        }
        video.write_all(&y4m::encode_frame(&img))?;
        frames.push(truth);
    }
    video.flush()?;
    let truth = SequenceTruth {
        fps: a.fps,
        k,
        source: format!(
            "{} scene {} object {}: reference {}, keys {:?}, back at key {}, background {}",
            a.bop.display(),
            a.scene,
            a.obj,
            a.reference,
            a.keys,
            a.back_at,
            a.background
        ),
        reference,
        frames,
    };
    std::fs::write(&a.truth, serde_json::to_string(&truth)?)
        .map_err(|e| format!("cannot write {}: {e}", a.truth.display()))?;
    println!(
        "{} frames of {}x{} at {} fps: {} and {}",
        poses.len(),
        k.width,
        k.height,
        a.fps,
        a.out.display(),
        a.truth.display()
    );
    Ok(())
}

/// Frame number `n` as 16 blocks across the bottom 8 rows: white for a set bit, lowest bit left.
fn barcode(img: &mut image::RgbImage, n: usize) {
    let (w, h) = img.dimensions();
    let block = w / 16;
    for bit in 0..16 {
        let on = (n >> bit) & 1 == 1;
        for y in h.saturating_sub(8)..h {
            for x in bit * block..(bit + 1) * block {
                img.put_pixel(x, y, image::Rgb([if on { 255 } else { 0 }; 3]));
            }
        }
    }
}
