//! `refpose capture-info`: what a phone capture holds (frames, sizes, K, depth range, poses), so a user
//! can pick the frames to estimate with.

use super::CliResult;
use clap::Args;
use refpose::capture::phone::{split_frame, PhoneCapture};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub(crate) struct CaptureInfoArgs {
    /// A Record3D .r3d, a Stray Scanner folder or zip; CAPTURE#N reports frame N's depth (default: the
    /// first frame).
    capture: String,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Also write the report as JSON here.
    #[arg(long)]
    out: Option<PathBuf>,
}

pub(crate) fn run(a: CaptureInfoArgs) -> CliResult {
    let (path, frame) = split_frame(&a.capture);
    let mut capture = PhoneCapture::open_path(std::path::Path::new(path))?;
    let info = capture.info().clone();
    let n = frame.unwrap_or(info.frames[0]);
    let depth = capture.depth(n)?;
    let mut valid: Vec<f32> = depth.data.iter().copied().filter(|&z| z > 0.0).collect();
    valid.sort_by(f32::total_cmp);
    let at = |q: f64| {
        valid
            .get(((valid.len() as f64 - 1.0) * q).round() as usize)
            .copied()
    };
    let report = serde_json::json!({
        "capture": path,
        "info": info,
        "depth_frame": n,
        "depth_size": [depth.width, depth.height],
        "depth_valid_fraction": valid.len() as f64 / depth.data.len().max(1) as f64,
        "depth_m": {"min": at(0.0), "median": at(0.5), "max": at(1.0)},
        "min_confidence": capture.depth_options.min_confidence,
    });
    if let Some(out) = &a.out {
        std::fs::write(out, serde_json::to_string_pretty(&report)?)
            .map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    let frames = &info.frames;
    println!("{}: {} capture", capture.describe(), info.app.name());
    println!(
        "  frames with depth: {} ({}..={}), {} with a camera pose",
        frames.len(),
        frames[0],
        frames[frames.len() - 1],
        info.poses
    );
    let [fx, fy, cx, cy] = info.k;
    println!(
        "  RGB {}x{}, K fx {fx:.2} fy {fy:.2} cx {cx:.2} cy {cy:.2}{}",
        info.rgb_size.0,
        info.rgb_size.1,
        if info.rgb_in_capture {
            ""
        } else {
            " (colour only in rgb.mp4: export the frames you want as rgb/NNNNNN.jpg)"
        }
    );
    let fmt = |v: Option<f32>| v.map_or("-".into(), |z| format!("{z:.3}"));
    println!(
        "  depth of frame {n}: {}x{}, {:.1}% valid at confidence >= {}, {} / {} / {} m (min / median / max)",
        depth.width,
        depth.height,
        100.0 * valid.len() as f64 / depth.data.len().max(1) as f64,
        capture.depth_options.min_confidence,
        fmt(at(0.0)),
        fmt(at(0.5)),
        fmt(at(1.0))
    );
    Ok(())
}
