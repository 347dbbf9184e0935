//! Phone captures: Record3D `.r3d` and Stray Scanner exports decode to the frames the pipeline takes.
//! The bundled sample pair is written out the apps' way (depth at the phone's 256x192, K as each app
//! stores it, the camera poses from the GT) and must estimate like the same pair read from BOP; the real
//! Record3D streams in `../shared` decode to their documented size; broken captures are refused.

mod common;

use glam::{DMat3, DQuat, DVec3};
use refpose::capture::bop::{BopFrame, BopScene, DepthDir};
use refpose::capture::files::MAX_ENTRIES;
use refpose::capture::phone::PhoneCapture;
use refpose::capture::{DepthMap, Frame};
use refpose::geometry::{geodesic_deg, Intrinsics, Pose};
use refpose::mesh::MeshOptions;
use refpose::protocol::{Pair, Placement};
use refpose::solve::estimate::{estimate, Backend};
use refpose::solve::{QueryMask, SearchConfig};
use std::io::{Cursor, Write};
use std::path::PathBuf;

/// The phones' depth size (landscape; a phone held upright gives 192x256).
const PHONE_DEPTH: (u32, u32) = (256, 192);

fn zip_of(entries: &[(String, Vec<u8>)]) -> Vec<u8> {
    let mut w = zip::ZipWriter::new(Cursor::new(Vec::new()));
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for (name, data) in entries {
        w.start_file(name.as_str(), opts).expect("entry");
        w.write_all(data).expect("write");
    }
    w.finish().expect("finish").into_inner()
}

fn encoded(img: image::DynamicImage, format: image::ImageFormat) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, format).expect("encode");
    out.into_inner()
}

/// Depth brought down to the phone's size by taking the pixel nearest each depth pixel's centre (what a
/// registered low-resolution sensor sees).
fn resized_depth(d: &DepthMap, (w, h): (u32, u32)) -> DepthMap {
    let mut out = DepthMap::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let sx = ((x as f64 + 0.5) * d.width as f64 / w as f64) as u32;
            let sy = ((y as f64 + 0.5) * d.height as f64 / h as f64) as u32;
            out.set(x, y, d.get(sx.min(d.width - 1), sy.min(d.height - 1)));
        }
    }
    out
}

/// The camera-to-world pose of a frame whose object (the world) is at `gt` (model to camera).
fn camera_pose(gt: &Pose) -> Pose {
    gt.inverse()
}

fn quaternion(r: &DMat3) -> DQuat {
    DQuat::from_mat3(r).normalize()
}

fn lzfse(bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    lzfse_rust::encode_bytes(bytes, &mut out).expect("lzfse");
    out
}

/// LM-O's camera: the sample's 288x288 windows are cut from 640x480 frames with this K.
const LMO_K: Intrinsics = Intrinsics {
    fx: 572.4114,
    fy: 573.57043,
    cx: 325.2611,
    cy: 242.04899,
    width: 640,
    height: 480,
};

/// A sample window put back where it was cut from in the full frame (black, no depth, no mask
/// elsewhere), so that both frames share one K as a phone's do.
fn uncropped(mut f: BopFrame) -> BopFrame {
    let (x0, y0) = (
        (LMO_K.cx - f.frame.k.cx).round() as u32,
        (LMO_K.cy - f.frame.k.cy).round() as u32,
    );
    let (w, h) = (LMO_K.width, LMO_K.height);
    let mut rgb = image::RgbImage::new(w, h);
    image::imageops::replace(&mut rgb, &f.frame.rgb, x0.into(), y0.into());
    let mut mask = refpose::capture::Mask::new(w, h);
    let mut depth = DepthMap::new(w, h);
    let small = f.frame.depth.as_ref();
    for y in 0..f.frame.mask.height {
        for x in 0..f.frame.mask.width {
            mask.set(x + x0, y + y0, f.frame.mask.get(x, y));
            depth.set(x + x0, y + y0, small.map_or(0.0, |d| d.get(x, y)));
        }
    }
    f.frame = Frame {
        rgb,
        depth: small.map(|_| depth),
        k: LMO_K,
        mask,
        provenance: f.frame.provenance,
    };
    f
}

/// The sample's two frames (reference 1107 with depth, query 79) in LM-O's full frames, and their GT
/// poses.
fn sample_frames() -> (BopFrame, BopFrame) {
    let scene = BopScene::open(&common::sample(), 2).expect("sample");
    let r = scene
        .frame(1107, 5, Some(DepthDir::DepthRender))
        .expect("reference");
    let q = scene
        .frame(79, 5, Some(DepthDir::DepthRender))
        .expect("query");
    (uncropped(r), uncropped(q))
}

/// How a test capture stores its frames.
#[derive(Clone, Copy)]
enum Storage {
    /// Depth at the phone's 256x192, colour as JPEG: what a phone gives.
    Phone,
    /// Depth at the RGB's resolution, colour as PNG: the same information as BOP's files.
    Exact,
}

/// The two frames as a Record3D export: frames 0 and 1, depth as float32 metres, confidence 2 where
/// there is depth, poses in ARKit axes, K column-major; no dw/dh, as in old exports.
fn as_r3d(frames: &[&BopFrame], storage: Storage) -> Vec<u8> {
    let k = frames[0].frame.k;
    let flip = DMat3::from_diagonal(DVec3::new(1.0, -1.0, -1.0));
    let poses: Vec<[f64; 7]> = frames
        .iter()
        .map(|f| {
            let c = camera_pose(&f.gt);
            let q = quaternion(&(c.r * flip));
            [q.x, q.y, q.z, q.w, c.t.x, c.t.y, c.t.z]
        })
        .collect();
    let meta = serde_json::json!({
        "K": [k.fx, 0.0, 0.0, 0.0, k.fy, 0.0, k.cx, k.cy, 1.0],
        "w": k.width, "h": k.height, "fps": 30, "poses": poses,
    });
    let mut entries = vec![("metadata".to_string(), meta.to_string().into_bytes())];
    for (n, f) in frames.iter().enumerate() {
        let full = f.frame.depth.as_ref().expect("depth");
        let (d, format) = match storage {
            Storage::Phone => (resized_depth(full, PHONE_DEPTH), image::ImageFormat::Jpeg),
            Storage::Exact => (full.clone(), image::ImageFormat::Png),
        };
        let raw: Vec<u8> = d.data.iter().flat_map(|z| z.to_le_bytes()).collect();
        let conf: Vec<u8> = d
            .data
            .iter()
            .map(|&z| if z > 0.0 { 2 } else { 0 })
            .collect();
        let jpg = encoded(f.frame.rgb.clone().into(), format);
        entries.push((format!("rgbd/{n}.jpg"), jpg));
        entries.push((format!("rgbd/{n}.depth"), lzfse(&raw)));
        entries.push((format!("rgbd/{n}.conf"), lzfse(&conf)));
    }
    zip_of(&entries)
}

/// The two frames as a Stray Scanner folder: K for 1920x1440, depth in millimetres, the colour as the
/// user's exported frames (PNG, so that only the depth differs from BOP's).
fn as_stray(frames: &[&BopFrame], dir: &std::path::Path) {
    let k = frames[0].frame.k;
    let s = 1920.0 / k.width as f64;
    let (fx, fy, cx, cy) = (
        k.fx * s,
        k.fy * s,
        (k.cx + 0.5) * s - 0.5,
        (k.cy + 0.5) * s - 0.5,
    );
    for sub in ["depth", "confidence", "rgb"] {
        std::fs::create_dir_all(dir.join(sub)).expect("dir");
    }
    std::fs::write(
        dir.join("camera_matrix.csv"),
        format!("{fx},0.0,{cx}\n0.0,{fy},{cy}\n0.0,0.0,1.0\n"),
    )
    .expect("write");
    let mut odometry = String::from("timestamp, frame, x, y, z, qx, qy, qz, qw\n");
    for (n, f) in frames.iter().enumerate() {
        let c = camera_pose(&f.gt);
        let q = quaternion(&c.r);
        odometry += &format!(
            "{}, {n}, {}, {}, {}, {}, {}, {}, {}\n",
            n as f64 / 60.0,
            c.t.x,
            c.t.y,
            c.t.z,
            q.x,
            q.y,
            q.z,
            q.w
        );
        let d = resized_depth(f.frame.depth.as_ref().expect("depth"), PHONE_DEPTH);
        let mm = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(d.width, d.height, |x, y| {
            image::Luma([(d.get(x, y) * 1000.0).round() as u16])
        });
        let conf = image::GrayImage::from_fn(d.width, d.height, |x, y| {
            image::Luma([if d.get(x, y) > 0.0 { 2 } else { 0 }])
        });
        let png = image::ImageFormat::Png;
        std::fs::write(
            dir.join(format!("depth/{n:06}.png")),
            encoded(mm.into(), png),
        )
        .expect("write");
        std::fs::write(
            dir.join(format!("confidence/{n:06}.png")),
            encoded(conf.into(), png),
        )
        .expect("write");
        std::fs::write(
            dir.join(format!("rgb/{n:06}.png")),
            encoded(f.frame.rgb.clone().into(), png),
        )
        .expect("write");
    }
    std::fs::write(dir.join("odometry.csv"), odometry).expect("write");
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("refpose-phone-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// The estimate's relative rotation for a reference and a query (product protocol, fast, CPU twins).
fn relative_rotation(reference: &Frame, query: &Frame) -> DMat3 {
    let pair = Pair::prepare(
        reference,
        query,
        &MeshOptions::default(),
        Placement::Product,
    )
    .expect("prepares");
    let cfg =
        SearchConfig::fast().for_inputs(refpose::protocol::Protocol::Product, QueryMask::Given);
    let est = pollster::block_on(estimate(Backend::Cpu, &pair, &cfg)).expect("estimates");
    pair.relative_rotation(&est.rotation())
}

fn with_mask(mut f: Frame, mask: &refpose::capture::Mask) -> Frame {
    f.mask = mask.clone();
    f
}

/// The estimate's error against GT and its relative rotation for frames 0 and 1 of a capture, with the
/// GT masks.
fn estimated(c: &mut PhoneCapture, r: &BopFrame, q: &BopFrame) -> DMat3 {
    relative_rotation(
        &with_mask(c.reference(0, None).expect("frame 0"), &r.frame.mask),
        &with_mask(c.query(1, None).expect("frame 1"), &q.frame.mask),
    )
}

#[test]
fn the_sample_as_an_r3d_holding_bops_data_estimates_exactly_as_bop() {
    let (r, q) = sample_frames();
    let mut exact =
        PhoneCapture::open_zip(as_r3d(&[&r, &q], Storage::Exact), "exact.r3d").expect("opens");
    let decoded = exact.reference(0, None).expect("frame 0");
    assert_eq!(decoded.rgb, r.frame.rgb);
    assert_eq!(decoded.depth, r.frame.depth);
    assert_eq!(decoded.k, r.frame.k);
    let mut query = q.frame.clone();
    query.depth = None;
    let bop = relative_rotation(&r.frame, &query);
    let from_r3d = estimated(&mut exact, &r, &q);
    assert!(
        geodesic_deg(&bop, &from_r3d) < 1e-3,
        "the same inputs, the same estimate"
    );
}

#[test]
fn the_sample_as_phone_captures_estimates_like_bop() {
    let (r, q) = sample_frames();
    let gt = q.gt.r * r.gt.r.transpose();
    let mut r3d =
        PhoneCapture::open_zip(as_r3d(&[&r, &q], Storage::Phone), "sample.r3d").expect("opens");
    let info = r3d.info().clone();
    assert_eq!(info.frames, [0, 1]);
    assert_eq!(
        (info.rgb_size, info.depth_size, info.poses),
        ((640, 480), None, 2)
    );
    assert_eq!(r3d.depth(0).expect("depth").width, PHONE_DEPTH.0);
    let off = geodesic_deg(&r3d.relative_rotation(0, 1).expect("poses"), &gt);
    assert!(off < 1e-4, "the poses give the GT rotation: {off} deg off");

    let dir = temp_dir("stray");
    as_stray(&[&r, &q], &dir);
    let mut stray = PhoneCapture::open_path(&dir).expect("opens");
    assert!(stray.info().rgb_in_capture);
    assert_eq!(stray.info().depth_size, Some(PHONE_DEPTH));
    let off = geodesic_deg(&stray.relative_rotation(0, 1).expect("poses"), &gt);
    assert!(
        off < 1e-4,
        "the odometry gives the GT rotation: {off} deg off"
    );
    let k = stray.query(1, None).expect("frame 1").k;
    assert!((k.fx - q.frame.k.fx).abs() < 1e-6 && (k.cx - q.frame.k.cx).abs() < 1e-6);

    let mut query = q.frame.clone();
    query.depth = None;
    let e_bop = geodesic_deg(&relative_rotation(&r.frame, &query), &gt);
    let e_r3d = geodesic_deg(&estimated(&mut r3d, &r, &q), &gt);
    let e_stray = geodesic_deg(&estimated(&mut stray, &r, &q), &gt);
    println!("errors against GT: BOP {e_bop:.2}, .r3d {e_r3d:.2}, Stray {e_stray:.2} deg");
    // The phone's coarser depth moves the optimum a little; the error stays that of the full depth.
    assert!((e_r3d - e_bop).abs() < 1.0 && (e_stray - e_bop).abs() < 1.0);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_real_record3d_streams_decode_to_their_documented_size() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/record3d-sample");
    if !dir.join("metadata").is_file() {
        eprintln!("SKIP: {} is absent", dir.display());
        return;
    }
    let read = |n: &str| std::fs::read(dir.join(n)).expect("read");
    let jpg = encoded(
        image::RgbImage::new(720, 960).into(),
        image::ImageFormat::Jpeg,
    );
    let mut entries = vec![("metadata".to_string(), read("metadata"))];
    for n in 0..2 {
        entries.push((format!("rgbd/{n}.jpg"), jpg.clone()));
        for ext in ["depth", "conf"] {
            entries.push((format!("rgbd/{n}.{ext}"), read(&format!("rgbd/{n}.{ext}"))));
        }
    }
    let mut c = PhoneCapture::open_zip(zip_of(&entries), "dance.r3d").expect("opens");
    assert_eq!(c.info().frames, [0, 1]);
    assert_eq!(c.info().rgb_size, (720, 960));
    assert_eq!(c.info().poses, 626);
    c.depth_options.min_confidence = 0;
    let all = c.depth(0).expect("depth");
    assert_eq!((all.width, all.height), (192, 256));
    let valid: Vec<f32> = all.data.iter().copied().filter(|&z| z > 0.0).collect();
    assert_eq!(valid.len(), 192 * 256, "all finite");
    let (lo, hi) = valid
        .iter()
        .fold((f32::MAX, 0f32), |(a, b), &z| (a.min(z), b.max(z)));
    assert!(
        (0.79..0.81).contains(&lo) && (3.47..3.49).contains(&hi),
        "{lo}..{hi}"
    );
    c.depth_options.min_confidence = 2;
    let high = c.depth(0).expect("depth");
    assert_eq!(high.data.iter().filter(|&&z| z > 0.0).count(), 37113);
    let f = c.reference(0, None).expect("frame");
    assert_eq!(
        f.depth.as_ref().map(|d| (d.width, d.height)),
        Some((720, 960))
    );
    let turn = c.relative_rotation(0, 1).expect("poses");
    assert!(
        geodesic_deg(&DMat3::IDENTITY, &turn) < 1.0,
        "one frame apart"
    );
}

fn refused(bytes: Vec<u8>) -> String {
    match PhoneCapture::open_zip(bytes, "bad.r3d") {
        Ok(mut c) => c
            .reference(0, None)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default(),
        Err(e) => e.to_string(),
    }
}

fn r3d_entries(meta: serde_json::Value, depth_values: usize) -> Vec<(String, Vec<u8>)> {
    let jpg = encoded(image::RgbImage::new(8, 6).into(), image::ImageFormat::Jpeg);
    let raw: Vec<u8> = (0..depth_values)
        .flat_map(|_| 0.7f32.to_le_bytes())
        .collect();
    vec![
        ("metadata".into(), meta.to_string().into_bytes()),
        ("rgbd/0.jpg".into(), jpg),
        ("rgbd/0.depth".into(), lzfse(&raw)),
    ]
}

#[test]
fn broken_captures_are_refused_with_what_is_wrong() {
    let meta = serde_json::json!({"K": [8.0, 0, 0, 0, 8.0, 0, 3.5, 2.5, 1], "w": 8, "h": 6});
    let good = r3d_entries(meta.clone(), 12);
    let mut ok = PhoneCapture::open_zip(zip_of(&good), "ok.r3d").expect("opens");
    let f = ok.reference(0, None).expect("a 4x3 depth for an 8x6 RGB");
    assert_eq!(f.depth.map(|d| (d.width, d.height)), Some((8, 6)));
    let e = ok.reference(3, None).expect_err("no frame 3").to_string();
    common::refused("a capture's frame that is not there", &e, "no frame 3");

    let bytes = zip_of(&good);
    common::refused(
        "a Record3D capture cut short",
        &refused(bytes[..bytes.len() - 30].to_vec()),
        "not a readable ZIP",
    );
    common::refused(
        "a Record3D depth map whose size fits no RGB aspect",
        &refused(zip_of(&r3d_entries(meta.clone(), 13))),
        "no depth map of the RGB",
    );
    let sized = serde_json::json!({"K": [8.0, 0, 0, 0, 8.0, 0, 3.5, 2.5, 1], "w": 8, "h": 6, "dw": 2, "dh": 2});
    common::refused(
        "a Record3D depth map of another size than its metadata says",
        &refused(zip_of(&r3d_entries(sized, 12))),
        "the metadata says 2x2",
    );
    let far = serde_json::json!({"K": [8.0, 0, 0, 0, 8.0, 0, 30.5, 2.5, 1], "w": 8, "h": 6});
    common::refused(
        "a K whose principal point is outside the image",
        &refused(zip_of(&r3d_entries(far, 12))),
        "principal point",
    );
    let posed = serde_json::json!({"K": [8.0, 0, 0, 0, 8.0, 0, 3.5, 2.5, 1], "w": 8, "h": 6,
                                   "poses": [[0, 0, 0, 3, 0, 0, 0]]});
    common::refused(
        "a phone pose that is not a rotation",
        &refused(zip_of(&r3d_entries(posed, 12))),
        "not a unit quaternion",
    );
    let mut junk = good.clone();
    junk[0].1 = b"{\"K\": 3}".to_vec();
    common::refused(
        "Record3D metadata of the wrong shape",
        &refused(zip_of(&junk)),
        "not Record3D's metadata",
    );
    let mut lying = good.clone();
    lying[2].1 = b"bvx2 this is not lzfse".to_vec();
    common::refused(
        "a Record3D depth map that is not LZFSE",
        &refused(zip_of(&lying)),
        "not a valid LZFSE stream",
    );
    let mut bomb = good.clone();
    bomb.push(("rgbd/0.conf".into(), lzfse(&vec![2u8; 64 << 20])));
    common::refused(
        "an LZFSE stream that expands to 64 MB",
        &refused(zip_of(&bomb)),
        "expands to more than",
    );
    let zeros = vec![0u8; 32 << 20];
    let mut zip_bomb = good.clone();
    zip_bomb[1].1 = zeros;
    common::refused(
        "a ZIP entry compressed more than 200 times (a zip bomb)",
        &refused(zip_of(&zip_bomb)),
        "zip bomb",
    );
    common::refused(
        "a ZIP that is no phone capture",
        &refused(zip_of(&[("readme.txt".into(), b"hi".to_vec())])),
        "neither a Record3D export",
    );

    let many: Vec<(String, Vec<u8>)> = (0..=MAX_ENTRIES)
        .map(|i| (format!("f{i}"), Vec::new()))
        .collect();
    common::refused(
        "a ZIP of more than 100,000 files",
        &refused(zip_of(&many)),
        "files, more than the",
    );
}

#[test]
fn a_stray_folder_without_its_frames_asks_for_them() {
    let (r, q) = sample_frames();
    let dir = temp_dir("stray-video");
    as_stray(&[&r, &q], &dir);
    std::fs::remove_dir_all(dir.join("rgb")).expect("rm");
    let mut c = PhoneCapture::open_path(&dir).expect("opens");
    assert!(!c.info().rgb_in_capture);
    let e = c.reference(0, None).expect_err("no colour").to_string();
    assert!(e.contains("rgb.mp4") && e.contains("rgb/000000.jpg"), "{e}");
    let png = encoded(r.frame.rgb.clone().into(), image::ImageFormat::Png);
    let f = c.reference(0, Some(&png)).expect("the user's frame");
    assert_eq!(f.k.width, 640);
    std::fs::write(dir.join("odometry.csv"), "timestamp, frame, x\n0, 0, 1\n").expect("write");
    let e = PhoneCapture::open_path(&dir)
        .err()
        .expect("bad header")
        .to_string();
    assert!(e.contains("lacks one of the columns"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
