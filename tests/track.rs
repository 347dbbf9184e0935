//! Tracking (live AR) natively, on the sequence `refpose sequence` renders from the sample's object's BOP
//! model (needs ../shared): the sample's reference, a full estimate on the first frame from its box, then
//! every second frame tracked over two passes (as a tab at about half the video's rate drops the
//! others). The issue's bounds: within 15 degrees of the path on 80% of the frames that show the object
//! whole; the stretch out of the picture reported lost, and tracking found again when it returns; and,
//! where the object comes back turned, found again by the full estimate a long-lost track asks for. On
//! the bundled sample alone (no ../shared): when a lost track asks for that full estimate.

mod common;

use refpose::capture::y4m::Y4m;
use refpose::solve::estimate::Backend;
use refpose::solve::SearchConfig;
use refpose::track::{TrackOptions, TrackState, Tracker};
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

/// A one-frame 32 x 24 black video in the temporary folder (for the refusals of track's flags).
fn blank_video(name: &str) -> String {
    let video = tmp(&format!("{name}.y4m"));
    let mut bytes = refpose::capture::y4m::header(32, 24, 10);
    bytes.extend(refpose::capture::y4m::encode_frame(&image::RgbImage::new(
        32, 24,
    )));
    std::fs::write(&video, bytes).expect("video");
    video
}

/// The sample's object along the path `refpose sequence` renders through images 79, 3, 156 and 17 (with
/// `sequence` added to its arguments), tracked every second frame (with `track` added): the run's
/// summary and its printout. None without ../shared.
fn tracked(name: &str, sequence: &[&str], track: &[&str]) -> Option<(serde_json::Value, String)> {
    let lmo = common::shared_lmo()?.display().to_string();
    let (video, truth, summary) = (
        tmp(&format!("{name}.y4m")),
        tmp(&format!("{name}-truth.json")),
        tmp(&format!("{name}-summary.json")),
    );
    let args = [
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
    ];
    let made = refpose(&[&args[..], sequence].concat());
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let args = [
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
    ];
    let run = track_sample(&video, &[&args[..], track].concat());
    let out = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    println!("{out}");
    let text = std::fs::read_to_string(&summary).expect("summary");
    Some((serde_json::from_str(&text).expect("JSON"), out))
}

/// Asserts that a run reported every frame out of the picture lost, found the object again after
/// `returns` stretches away or more, and held `min_within` percent of the frames showing the object
/// whole within 15 degrees.
fn assert_held(s: &serde_json::Value, out: &str, returns: usize, min_within: f64) {
    assert!(
        s["away"].as_u64() > Some(0),
        "nothing left the picture: {out}"
    );
    assert_eq!(
        s["lost_away"], s["away"],
        "frames out of the picture not reported lost: {out}"
    );
    let recovered = s["recovered_after_s"].as_array().map_or(0, Vec::len);
    assert!(
        recovered >= returns,
        "tracking found the object again after {recovered} of {returns} stretches away: {out}"
    );
    let within = s["within_15_pct"].as_f64().expect("scored");
    assert!(
        within >= min_within,
        "only {within}% of the frames within 15 degrees: {out}"
    );
}

#[test]
fn the_sample_object_is_tracked_along_a_rendered_path_lost_and_found_again() {
    let Some((s, out)) = tracked("track", &[], &["--loops", "2"]) else {
        return;
    };
    assert_held(&s, &out, 1, 80.0);
}

#[test]
fn an_object_turned_while_out_of_view_is_found_again_by_a_full_estimate() {
    // Back at image 156's pose instead of 79's, and held there 6 s. The track's own search looks at the
    // rotations it saw, and it saw 156's on the way (with its views kept it finds the object itself,
    // 2.6 s after it left); keeping the estimated frame's view only, only a full estimate finds it.
    let Some((s, out)) = tracked(
        "turned",
        &["--back-at", "2", "--hold", "6"],
        &["--options", r#"{"views": 1}"#],
    ) else {
        return;
    };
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
fn an_object_back_while_a_full_estimate_ran_is_found_mid_turn_and_the_empty_scene_is_never_tracked()
{
    // Away 8 s, so the lost track asks for a full estimate; the camera plays on for 9 s while it runs
    // (as a slow tab's does), so the object is back and turning along its path when the track searches
    // again. Before the track kept views of the object along its path and checked a pose's colours,
    // it took up the object 19 degrees off and then tracked the empty scene behind (88 of the 117 frames
    // away reported tracking; BENCHMARKS.md, "Tracking while the camera plays on").
    let Some((s, out)) = tracked(
        "plays-on",
        &["--away", "8"],
        &["--loops", "3", "--full-search-plays-s", "9"],
    ) else {
        return;
    };
    assert_held(&s, &out, 2, 80.0);
}

#[test]
fn a_lost_track_asks_for_a_full_estimate_after_seconds_lost_however_few_frames_it_searched() {
    let pair = common::sample_pair();
    let query = &pair.frames[1];
    let options = TrackOptions::default();
    let mut tracker =
        Tracker::new(&pair, &SearchConfig::fast(), pair.gt_pose(), options).expect("tracker");
    let at = |tracker: &mut Tracker, rgb: &image::RgbImage, at_s: f64| {
        pollster::block_on(tracker.step(Backend::Cpu, rgb.clone(), &query.k, at_s)).expect("step")
    };
    // Held still on view at 10 frames a second, long enough to hold.
    for i in 0..options.anchor_frames {
        let step = at(&mut tracker, &query.rgb, 0.1 * i as f64);
        assert_eq!(step.state, TrackState::Tracking, "frame {i}: {step:?}");
    }
    let held_s = 0.1 * (options.anchor_frames - 1) as f64;
    let (w, h) = query.rgb.dimensions();
    let empty = image::RgbImage::from_pixel(w, h, image::Rgb([128, 128, 128]));
    // A fast device: many lost frames, none asking before the wait is over (30 of them at 0.15 s
    // each are 4.5 s).
    let mut t = held_s;
    let mut lost = 0;
    let asked = loop {
        t += 0.15;
        let step = at(&mut tracker, &empty, t);
        assert_ne!(
            step.state,
            TrackState::Tracking,
            "an empty picture tracked at {t} s"
        );
        lost += 1;
        if step.full_search.is_some() {
            break t;
        }
        assert!(
            t < held_s + 7.0,
            "no full estimate asked for after {lost} lost frames"
        );
    };
    let wait = options.full_search_after_s;
    assert!(
        (wait..wait + 0.2).contains(&(asked - held_s)),
        "asked {} s after the track last held ({lost} lost frames), not {wait} s",
        asked - held_s
    );
    // A slow device, after the estimate's answer (10 s later, nothing found): one frame in 2.5 s,
    // asked for again at the first frame past the wait, counted from the answer.
    let answered = asked + 10.0;
    let step = pollster::block_on(tracker.restart(
        Backend::Cpu,
        empty.clone(),
        &query.k,
        pair.gt_pose(),
        answered,
    ))
    .expect("restart");
    assert!(step.full_search.is_none(), "asked again at the answer");
    let slow: Vec<bool> = (1..=3)
        .map(|i| {
            at(&mut tracker, &empty, answered + 2.5 * i as f64)
                .full_search
                .is_some()
        })
        .collect();
    assert_eq!(
        slow,
        [false, false, true],
        "frames 2.5, 5 and 7.5 s after the answer: asked for a full estimate"
    );
}

/// Checks that a run of the CLI failed (`accepted` says what it let through otherwise) and that its
/// message says `expected`, recorded for the bad-input table as `input` ([`common::refused`]).
fn refused_run(out: &std::process::Output, accepted: &str, input: &str, expected: &str) {
    assert!(!out.status.success(), "{accepted}");
    let err = String::from_utf8_lossy(&out.stderr);
    common::refused(input, err.trim().trim_start_matches("error: "), expected);
}

#[test]
fn a_negative_time_played_on_is_refused_with_the_reason() {
    let video = blank_video("plays-check");
    let out = track_sample(
        &video,
        &["--video-k", "40,40,16,12", "--full-search-plays-s=-1"],
    );
    refused_run(
        &out,
        "a negative time is accepted",
        "a negative --full-search-plays-s (refpose track)",
        "--full-search-plays-s -1: give the seconds of video that play on during a full estimate, 0 or more",
    );
}

#[test]
fn a_back_at_key_that_is_not_there_is_refused_with_the_reason() {
    let out = refpose(&[
        "sequence",
        "--bop",
        "no-such-folder",
        "--obj",
        "5",
        "--ref",
        "1107",
        "--keys",
        "79,3",
        "--background",
        "79",
        "--back-at",
        "2",
        "--out",
        &tmp("x.y4m"),
        "--truth",
        &tmp("x.json"),
    ]);
    refused_run(
        &out,
        "a missing key is accepted",
        "a --back-at key past the --keys given (refpose sequence)",
        "--back-at 2 names no key: there are 2 (count from 0)",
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
    let video = blank_video("k-check");
    let out = track_sample(&video, &["--video-k", "0,500,16,12"]);
    refused_run(
        &out,
        "a zero focal length is accepted",
        "a zero focal length in --video-k (refpose track)",
        "--video-k: focal lengths fx = 0, fy = 500 are not positive",
    );
}
