//! Tracking (live AR) natively, on the sequence `refpose sequence` renders from the sample's object's BOP
//! model (needs ../shared): the sample's reference, a full estimate on the first frame from its box, then
//! every second frame tracked over two passes (as a tab at about half the video's rate drops the
//! others). The bounds: within 15 degrees of the path on 80% of the frames that show the object
//! whole; the stretch out of the picture reported lost, and tracking found again when it returns.

mod common;

use refpose::capture::y4m::Y4m;
use std::path::PathBuf;
use std::process::Command;

fn refpose(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_refpose"))
        .args(args)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .expect("refpose runs")
}

/// `refpose track` of the sample's object from its reference image 1107 through `video`, with `more`.
fn track_sample(video: &str, more: &[&str]) -> std::process::Output {
    let sample = common::sample().display().to_string();
    let args = [
        "track", "--bop", &sample, "--obj", "5", "--ref", "1107", "--video", video,
    ];
    refpose(&[&args[..], more].concat())
}

fn tmp(name: &str) -> String {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(name)
        .display()
        .to_string()
}

#[test]
fn the_sample_object_is_tracked_along_a_rendered_path_lost_and_found_again() {
    let Some(lmo) = common::shared_lmo() else {
        return;
    };
    let (video, truth, summary) = (
        tmp("track.y4m"),
        tmp("track-truth.json"),
        tmp("track-summary.json"),
    );
    let lmo = lmo.display().to_string();
    let made = refpose(&[
        "sequence",
        "--bop",
        &lmo,
        "--obj",
        "5",
        "--ref",
        "1107",
        "--keys",
        "79,3,156,17",
        "--background",
        "79",
        "--out",
        &video,
        "--truth",
        &truth,
    ]);
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let run = track_sample(
        &video,
        &[
            "--depth-dir",
            "depth_render",
            "--ref-box",
            "108,86,72,117",
            "--truth",
            &truth,
            "--device",
            "cpu",
            "--every",
            "2",
            "--loops",
            "2",
            "--json",
            &summary,
        ],
    );
    let out = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    println!("{out}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("JSON");
    let within = s["within_15_pct"].as_f64().expect("scored");
    assert!(
        within >= 80.0,
        "only {within}% of the frames within 15 degrees: {out}"
    );
    assert_eq!(
        s["lost_away"], s["away"],
        "frames out of the picture not reported lost: {out}"
    );
    assert!(s["away"].as_u64() > Some(0));
    let recovered = s["recovered_after_s"].as_array().map_or(0, Vec::len);
    assert!(
        recovered >= 1,
        "tracking never found the object again: {out}"
    );
}

#[test]
fn an_object_turned_while_out_of_view_is_found_again_by_a_full_estimate() {
    let Some(lmo) = common::shared_lmo() else {
        return;
    };
    let (video, truth, summary) = (
        tmp("turned.y4m"),
        tmp("turned-truth.json"),
        tmp("turned-summary.json"),
    );
    let lmo = lmo.display().to_string();
    // Back at image 156's pose instead of 79's, and held there 6 s: the appearance search looks at the
    // rotations it saw, so only a full estimate finds the object again.
    let made = refpose(&[
        "sequence",
        "--bop",
        &lmo,
        "--obj",
        "5",
        "--ref",
        "1107",
        "--keys",
        "79,3,156,17",
        "--background",
        "79",
        "--back-at",
        "2",
        "--hold",
        "6",
        "--out",
        &video,
        "--truth",
        &truth,
    ]);
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let run = track_sample(
        &video,
        &[
            "--depth-dir",
            "depth_render",
            "--ref-box",
            "108,86,72,117",
            "--truth",
            &truth,
            "--device",
            "cpu",
            "--every",
            "2",
            "--json",
            &summary,
        ],
    );
    let out = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    println!("{out}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("JSON");
    let searches = s["full_searches"].as_array().expect("listed");
    assert!(
        searches.iter().any(|f| f["found"] == true),
        "no full estimate found the object: {out}"
    );
    let recovered = s["recovered_after_s"].as_array().map_or(0, Vec::len);
    assert!(
        recovered >= 1,
        "tracking never found the turned object again: {out}"
    );
}

#[test]
fn a_truncated_video_is_refused_with_the_reason() {
    let mut bytes = refpose::capture::y4m::header(4, 4, 10);
    bytes.extend(refpose::capture::y4m::encode_frame(&image::RgbImage::new(
        4, 4,
    )));
    bytes.truncate(bytes.len() - 5);
    let err = Y4m::parse(&bytes).expect_err("truncated").to_string();
    common::refused(
        "a truncated .y4m video (refpose track --video)",
        &err,
        "frame 0 is truncated",
    );
}

#[test]
fn a_video_k_that_is_not_a_camera_is_refused_with_the_reason() {
    let video = tmp("k-check.y4m");
    let mut bytes = refpose::capture::y4m::header(32, 24, 10);
    bytes.extend(refpose::capture::y4m::encode_frame(&image::RgbImage::new(
        32, 24,
    )));
    std::fs::write(&video, bytes).expect("video");
    let out = track_sample(&video, &["--video-k", "0,500,16,12"]);
    assert!(!out.status.success(), "a zero focal length is accepted");
    let err = String::from_utf8_lossy(&out.stderr);
    common::refused(
        "a zero focal length in --video-k (refpose track)",
        err.trim().trim_start_matches("error: "),
        "--video-k: focal lengths fx = 0, fy = 500 are not positive",
    );
}
