//! `refpose track`: the live mode's tracking, offline. A BOP reference, a video (YUV4MPEG2), a full
//! estimate on the start frame inside a box, then each frame tracked from the previous pose; with a
//! `refpose sequence` truth, every frame is scored and the run summarised.

use super::estimate::SolveArgs;
use super::pair_args::PairArgs;
use super::CliResult;
use clap::Args;
use refpose::capture::bop::BopScene;
use refpose::capture::{decode, upload, y4m::Y4m, Frame, Mask};
use refpose::geometry::{geodesic_deg, rotation::rows, Intrinsics};
use refpose::protocol::{query_hints, reference_frame, segmented, Pair, Placement, Protocol};
use refpose::segment::BoxPx;
use refpose::solve::estimate::estimate;
use refpose::solve::{QueryMask, SearchConfig};
use refpose::track::sequence::SequenceTruth;
use refpose::track::{TrackOptions, TrackState, Tracker};
use serde_json::json;
use std::io::Write;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub(crate) struct TrackArgs {
    #[command(flatten)]
    pair: PairArgs,
    /// The reference image id (RGB-D, with --bop).
    #[arg(long = "ref")]
    reference: u32,
    /// The video to track in (YUV4MPEG2, 4:2:0).
    #[arg(long)]
    video: PathBuf,
    /// The video's ground truth from `refpose sequence` (scores every frame; gives K and the start box).
    #[arg(long)]
    truth: Option<PathBuf>,
    /// The video's intrinsics, fx,fy,cx,cy (default: the truth's).
    #[arg(long, value_delimiter = ',')]
    video_k: Option<Vec<f64>>,
    /// The frame the full estimate runs on.
    #[arg(long, default_value_t = 0)]
    start: usize,
    /// Track every N-th frame (as a tab that drops the frames arriving while it works).
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// Passes over the video (a fake camera loops it).
    #[arg(long, default_value_t = 1)]
    loops: usize,
    /// Seconds of video that play on while each full estimate runs, their frames never tracked (as in the
    /// tab, which drops the frames that arrive meanwhile); by default the video waits.
    #[arg(long, default_value_t = 0.0)]
    full_search_plays_s: f64,
    /// Also run a full estimate on every N-th frame the truth shows whole, inside its box, to compare.
    #[arg(long)]
    full_every: Option<usize>,
    /// Tracking settings as JSON (the fields of TrackOptions; missing ones keep their defaults).
    #[arg(long)]
    options: Option<String>,
    /// The full estimates' search, the device of them and of the tracking, and their semantic maps.
    #[command(flatten)]
    solve: SolveArgs,
    /// Write one JSON line per tracked frame here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the summary as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// The median (the upper one of an even count), None for none.
fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_unstable_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

/// Tracking options: the defaults with the fields of a JSON object replaced.
fn options_of(text: Option<&str>) -> Result<TrackOptions, String> {
    let mut v = serde_json::to_value(TrackOptions::default()).map_err(|e| e.to_string())?;
    if let Some(t) = text {
        let given: serde_json::Value =
            serde_json::from_str(t).map_err(|e| format!("--options is not JSON: {e}"))?;
        let (Some(base), Some(given)) = (v.as_object_mut(), given.as_object()) else {
            return Err("--options must be a JSON object".into());
        };
        for (key, value) in given {
            if !base.contains_key(key) {
                return Err(format!("--options: unknown field {key:?}"));
            }
            base.insert(key.clone(), value.clone());
        }
    }
    serde_json::from_value(v).map_err(|e| format!("--options: {e}"))
}

/// The start frame as a query, its mask segmented in `bbox` (helped by the reference's semantic prior).
fn query_in_box(
    a: &TrackArgs,
    rgb: image::RgbImage,
    k: Intrinsics,
    bbox: BoxPx,
    (reference, reference_fell_back): (&Frame, bool),
    extractor: Option<&refpose::features::FeatureExtractor>,
) -> Result<Frame, refpose::Error> {
    let mut q = Frame {
        rgb,
        depth: None,
        k,
        mask: Mask::new(k.width, k.height),
        provenance: format!("{}", a.video.display()),
    };
    let prior = a.pair.box_prior(extractor);
    let hints = query_hints(prior.as_ref(), reference, reference_fell_back, &q, bbox)?;
    segmented(bbox, &hints, &mut q)?;
    Ok(q)
}

pub(crate) fn run(a: TrackArgs) -> CliResult {
    // Checked before the full estimate on the start frame, which takes seconds.
    if !(a.full_search_plays_s >= 0.0 && a.full_search_plays_s.is_finite()) {
        return Err(format!(
            "--full-search-plays-s {}: give the seconds of video that play on during a full estimate, 0 or more",
            a.full_search_plays_s
        )
        .into());
    }
    let bop = a
        .pair
        .bop
        .as_ref()
        .ok_or("track needs --bop DIR for its reference")?;
    let obj = a.pair.obj.ok_or("track needs --obj ID")?;
    let options = options_of(a.options.as_deref())?;
    let truth: Option<SequenceTruth> = a
        .truth
        .as_ref()
        .map(|p| -> Result<SequenceTruth, String> {
            let text = std::fs::read_to_string(p)
                .map_err(|e| format!("cannot read {}: {e}", p.display()))?;
            serde_json::from_str(&text)
                .map_err(|e| format!("{} is not a sequence truth: {e}", p.display()))
        })
        .transpose()?;
    let bytes = decode::read_file(&a.video)?;
    let video = Y4m::parse(&bytes).map_err(|e| format!("{}: {e}", a.video.display()))?;
    let k = match (&a.video_k, &truth) {
        (Some(v), _) => {
            let k: [f64; 4] = v
                .as_slice()
                .try_into()
                .map_err(|_| "--video-k is fx,fy,cx,cy")?;
            upload::intrinsics(k, video.width, video.height)
                .map_err(|e| format!("--video-k: {e}"))?
        }
        (None, Some(t)) => t.k,
        (None, None) => return Err("give --video-k fx,fy,cx,cy or --truth".into()),
    };
    if (k.width, k.height) != (video.width, video.height) {
        return Err(format!(
            "the intrinsics are for {}x{} but the video is {}x{}",
            k.width, k.height, video.width, video.height
        )
        .into());
    }
    let truth_box = |i: usize| {
        truth
            .as_ref()
            .and_then(|t| t.frames.get(i)?.bbox)
            .map(|[x, y, w, h]| BoxPx { x, y, w, h })
    };
    let start_box =
        a.pair.query_box.or_else(|| truth_box(a.start)).ok_or(
            "give --query-box for the start frame (or a --truth that shows the object there)",
        )?;
    let scene = BopScene::open(bop, a.pair.scene)?;
    let (reference, segmentation) = reference_frame(
        &scene,
        a.reference,
        obj,
        a.pair.depth_dir,
        a.pair.mask_sources()[0],
    )?;
    let ref_fell_back = segmentation.is_some_and(|(_, fell_back)| fell_back);
    if ref_fell_back {
        eprintln!(
            "note: the reference's segmentation found nothing in its box: the box is its mask"
        );
    }
    let extractor = a.solve.extractor()?;
    let cfg =
        SearchConfig::named(&a.solve.config)?.for_inputs(Protocol::Product, QueryMask::Segmented);
    let ctx = a.solve.device.context()?;
    let backend = a.solve.device.backend(ctx.as_ref());
    let frame = |i: usize| video.frame(i % video.len()).ok_or("a frame past the end");
    let full_estimate =
        |i: usize,
         bbox: BoxPx|
         -> Result<(Pair, refpose::solve::estimate::Estimate), Box<dyn std::error::Error>> {
            let q = query_in_box(
                &a,
                frame(i)?,
                k,
                bbox,
                (&reference.frame, ref_fell_back),
                extractor.as_ref(),
            )?;
            let mut pair = Pair::prepare(
                &reference.frame,
                &q,
                &a.pair.mesh_options(),
                Placement::Product,
            )?;
            if let Some(e) = &extractor {
                pair.add_semantic(e)?;
            }
            let est = pollster::block_on(estimate(backend, &pair, &cfg))?;
            Ok((pair, est))
        };
    let t0 = refpose::clock::now_s();
    let (pair, est) = full_estimate(a.start, start_box)?;
    let estimate_s = refpose::clock::now_s() - t0;
    let error_of = |i: usize, r: &glam::DMat3| {
        truth.as_ref().and_then(|t| {
            let f = t.frames.get(i % t.frames.len())?;
            Some(geodesic_deg(
                r,
                &glam::DMat3::from_cols_array_2d(&f.relative_rotation).transpose(),
            ))
        })
    };
    println!(
        "full estimate on frame {}: {:.2} s, loss {:.4}{}",
        a.start,
        estimate_s,
        est.loss(),
        error_of(a.start, &pair.relative_rotation(&est.rotation()))
            .map_or(String::new(), |e| format!(", error {e:.2} deg"))
    );
    let mut tracker = Tracker::new(&pair, &cfg, est.pose(), options)?;
    let mut out = a
        .out
        .as_ref()
        .map(|p| std::fs::File::create(p).map(std::io::BufWriter::new))
        .transpose()?;
    let total = video.len() * a.loops;
    let mut records = Vec::new();
    let mut full_searches = Vec::new();
    let played_on = (a.full_search_plays_s * video.fps).round() as usize;
    let mut next = a.start;
    while next < total {
        let i = next;
        next += a.every.max(1);
        let at_s = i as f64 / video.fps;
        let mut step = pollster::block_on(tracker.step(backend, frame(i)?, &k, at_s))?;
        // Long lost: a full estimate in the box where the object's colours are (the tab does the same,
        // dropping the frames that arrive meanwhile: `--full-search-plays-s`).
        let mut full_search_s = None;
        if let Some([x, y, w, h]) = step.full_search {
            let t = refpose::clock::now_s();
            match full_estimate(i, BoxPx { x, y, w, h }) {
                Ok((_, e)) => {
                    let answered_s = at_s + played_on as f64 / video.fps;
                    step = pollster::block_on(tracker.restart(
                        backend,
                        frame(i)?,
                        &k,
                        e.pose(),
                        answered_s,
                    ))?;
                }
                Err(e) => eprintln!("frame {i}: the full estimate in {x},{y},{w},{h} failed: {e}"),
            }
            full_search_s = Some(refpose::clock::now_s() - t);
            next += played_on;
            full_searches.push(json!({
                "frame": i % video.len(), "pass": i / video.len(), "box": [x, y, w, h],
                "seconds": full_search_s, "found": step.state == TrackState::Tracking,
            }));
        }
        let relative = tracker.relative_rotation();
        let error = error_of(i, &relative);
        let line = json!({
            "frame": i % video.len(), "pass": i / video.len(), "time_s": at_s,
            "relative_rotation": rows(&relative), "translation": step.pose.t.to_array(),
            "loss": step.loss, "state": step.state, "inside": step.inside, "error_deg": error,
            "seconds": step.seconds, "evaluations": step.evaluations, "full_search_s": full_search_s,
        });
        if let Some(o) = out.as_mut() {
            writeln!(o, "{line}")?;
        }
        records.push((i, step, error));
    }
    if let Some(o) = out.as_mut() {
        o.flush()?;
    }
    let median_s = median(records.iter().map(|r| r.1.seconds).collect()).unwrap_or(0.0);
    let tracking = records
        .iter()
        .filter(|r| r.1.state == TrackState::Tracking)
        .count();
    let mut summary = json!({
        "frames": records.len(), "tracking": tracking, "median_step_s": median_s,
        "tracked_fps": if median_s > 0.0 { 1.0 / median_s } else { 0.0 },
        "estimate_s": estimate_s, "options": options, "device": backend.name(),
        "every": a.every, "loops": a.loops, "full_searches": full_searches,
    });
    println!(
        "{} frames tracked, {} of them tracking; median {:.3} s per frame ({:.1} frames per second); \
         {} full searches, {} of them found the object",
        records.len(),
        tracking,
        median_s,
        if median_s > 0.0 { 1.0 / median_s } else { 0.0 },
        full_searches.len(),
        full_searches.iter().filter(|f| f["found"] == true).count()
    );
    if let Some(t) = &truth {
        let whole = |i: usize| t.frames[i % t.frames.len()].inside >= 0.999;
        let gone = |i: usize| t.frames[i % t.frames.len()].inside == 0.0;
        let on_view: Vec<f64> = records
            .iter()
            .filter(|r| whole(r.0))
            .filter_map(|r| r.2)
            .collect();
        let within = on_view.iter().filter(|&&e| e <= 15.0).count();
        let median_err = median(on_view.clone()).unwrap_or(f64::NAN);
        let away: Vec<_> = records.iter().filter(|r| gone(r.0)).collect();
        let lost_away = away
            .iter()
            .filter(|r| r.1.state != TrackState::Tracking)
            .count();
        // Recovery: after each stretch away, the first frame whole on view that tracks within 15 degrees.
        let mut recoveries = Vec::new();
        let mut since: Option<usize> = None;
        for r in &records {
            if gone(r.0) {
                since.get_or_insert(r.0);
            } else if let Some(s) = since {
                if whole(r.0) && r.1.state == TrackState::Tracking && r.2.is_some_and(|e| e <= 15.0)
                {
                    recoveries.push((r.0 - s) as f64 / video.fps);
                    since = None;
                }
            }
        }
        println!(
            "frames with the object whole on view: {} of {} within 15 deg ({:.1}%), median error {:.2} deg; \
             away: {} of {} reported lost; recovered after {:?} s",
            within,
            on_view.len(),
            100.0 * within as f64 / on_view.len().max(1) as f64,
            median_err,
            lost_away,
            away.len(),
            recoveries
        );
        summary["on_view"] = json!(on_view.len());
        summary["within_15_pct"] = json!(100.0 * within as f64 / on_view.len().max(1) as f64);
        summary["median_error_deg"] = json!(median_err);
        summary["away"] = json!(away.len());
        summary["lost_away"] = json!(lost_away);
        summary["recovered_after_s"] = json!(recoveries);
        if let Some(n) = a.full_every {
            let mut pairs = Vec::new();
            for r in records.iter().filter(|r| whole(r.0)).step_by(n.max(1)) {
                let Some(b) = truth_box(r.0 % video.len()) else {
                    continue;
                };
                let (p, e) = full_estimate(r.0, b)?;
                let full = error_of(r.0, &p.relative_rotation(&e.rotation())).unwrap_or(f64::NAN);
                pairs.push((r.2.unwrap_or(f64::NAN), full));
            }
            let (tracked, full): (Vec<f64>, Vec<f64>) = pairs.iter().copied().unzip();
            let (mt, mf) = (
                median(tracked).unwrap_or(f64::NAN),
                median(full).unwrap_or(f64::NAN),
            );
            println!(
                "on {} of those frames: tracked median {:.2} deg, a full estimate per frame {:.2} deg",
                pairs.len(),
                mt,
                mf
            );
            summary["full_compared"] =
                json!({"frames": pairs.len(), "tracked_median_deg": mt, "full_median_deg": mf});
        }
    }
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&summary)?)
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
    }
    Ok(())
}
