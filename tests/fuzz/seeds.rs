//! The seed generator: small valid inputs of every target (a 32x24 scene with a box-shaped object 0.1 m
//! in front of a plane), written to `tests/fuzz/corpus/TARGET/NAME.case` by `tests/fuzz.sh seeds`.

use super::case::Case;
use super::runner::corpus_dir;
use image::{DynamicImage, ImageEncoder, ImageFormat};
use std::io::{Cursor, Write};

const W: u32 = 32;
const H: u32 = 24;
/// fx, fy, cx, cy of the 32x24 images.
const K: [f64; 4] = [30.0, 30.0, 15.5, 11.5];
/// The object's box (x, y, w, h) in the reference; the query's is moved by [`SHIFT`].
const OBJECT: [u32; 4] = [10, 7, 12, 10];
const SHIFT: u32 = 2;

fn inside(x: u32, y: u32, shift: u32) -> bool {
    let [ox, oy, ow, oh] = OBJECT;
    (ox + shift..ox + shift + ow).contains(&x) && (oy..oy + oh).contains(&y)
}

/// A textured grey background with a reddish object (texture, so that GrabCut and the crops see edges).
fn rgb(shift: u32) -> image::RgbImage {
    image::RgbImage::from_fn(W, H, |x, y| {
        let t = ((x * 7 + y * 13) % 32) as u8;
        if inside(x, y, shift) {
            image::Rgb([200 + t / 2, 40 + t, 30])
        } else {
            image::Rgb([90 + t, 100 + t, 110 + t])
        }
    })
}

fn mask(shift: u32) -> image::GrayImage {
    image::GrayImage::from_fn(W, H, |x, y| {
        image::Luma([if inside(x, y, shift) { 255 } else { 0 }])
    })
}

/// Millimetres: the object at about 700, tilted, the plane behind it at 800, at `w` x `h` (the 32x24
/// view, or a phone's lower resolution of it).
fn depth_mm(w: u32, h: u32) -> image::ImageBuffer<image::Luma<u16>, Vec<u16>> {
    image::ImageBuffer::from_fn(w, h, |x, y| {
        let (fx, fy) = (x * W / w, y * H / h);
        image::Luma([if inside(fx, fy, 0) {
            690 + fx as u16
        } else {
            800
        }])
    })
}

fn encoded(img: DynamicImage, format: ImageFormat) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, format).expect("encode");
    out.into_inner()
}

fn png(img: impl Into<DynamicImage>) -> Vec<u8> {
    encoded(img.into(), ImageFormat::Png)
}

fn jpeg(img: impl Into<DynamicImage>) -> Vec<u8> {
    encoded(img.into(), ImageFormat::Jpeg)
}

/// A TIFF entry: tag, type (3 SHORT, 4 LONG, 5 RATIONAL as value/1), value.
type Entry = (u16, u16, u32);

/// One IFD at `at`; rationals go to `data`, which starts at `data_at`.
fn ifd(entries: &[Entry], next: u32, data_at: usize, data: &mut Vec<u8>) -> Vec<u8> {
    let mut out = (entries.len() as u16).to_le_bytes().to_vec();
    for &(tag, ty, value) in entries {
        out.extend_from_slice(&tag.to_le_bytes());
        out.extend_from_slice(&ty.to_le_bytes());
        out.extend_from_slice(&1u32.to_le_bytes());
        let field = match ty {
            5 => {
                let offset = (data_at + data.len()) as u32;
                data.extend_from_slice(&value.to_le_bytes());
                data.extend_from_slice(&1u32.to_le_bytes());
                offset
            }
            _ => value,
        };
        out.extend_from_slice(&field.to_le_bytes());
    }
    out.extend_from_slice(&next.to_le_bytes());
    out
}

/// An EXIF block (little-endian TIFF): IFD0 with `primary` and a pointer to an EXIF IFD with `exif`.
fn exif_block(primary: &[Entry], exif: &[Entry]) -> Vec<u8> {
    let ifd_len = |n: usize| 2 + 12 * n + 4;
    let exif_at = 8 + ifd_len(primary.len() + 1);
    let data_at = exif_at + ifd_len(exif.len());
    let mut data = Vec::new();
    let mut ifd0 = primary.to_vec();
    ifd0.push((0x8769, 4, exif_at as u32));
    let mut out = b"II\x2a\x00\x08\x00\x00\x00".to_vec();
    out.extend(ifd(&ifd0, 0, data_at, &mut data));
    out.extend(ifd(exif, 0, data_at, &mut data));
    out.extend(data);
    out
}

fn with_exif<E: ImageEncoder>(encoder: E, exif: Vec<u8>) {
    let mut encoder = encoder;
    encoder.set_exif_metadata(exif).expect("exif");
    let img = rgb(0);
    encoder
        .write_image(img.as_raw(), W, H, image::ExtendedColorType::Rgb8)
        .expect("encode");
}

fn jpeg_exif(exif: Vec<u8>) -> Vec<u8> {
    let mut out = Vec::new();
    with_exif(image::codecs::jpeg::JpegEncoder::new(&mut out), exif);
    out
}

fn png_exif(exif: Vec<u8>) -> Vec<u8> {
    let mut out = Vec::new();
    with_exif(image::codecs::png::PngEncoder::new(&mut out), exif);
    out
}

/// Orientation 6 (turned) in IFD0, and the 35 mm equivalent focal length 26 mm.
fn phone_exif() -> Vec<u8> {
    exif_block(&[(0x0112, 3, 6)], &[(0xa405, 3, 26)])
}

/// Focal length 4 mm, focal plane 1000 pixels per cm, the picture written at 64x48.
fn camera_exif() -> Vec<u8> {
    exif_block(
        &[],
        &[
            (0x920a, 5, 4),
            (0xa002, 4, 64),
            (0xa003, 4, 48),
            (0xa20e, 5, 1000),
            (0xa210, 3, 3),
        ],
    )
}

pub(crate) fn f64s(values: &[f64]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

pub(crate) fn u32s(values: &[u32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn zip_of(parts: &[(String, Vec<u8>)], method: zip::CompressionMethod) -> Vec<u8> {
    let mut w = zip::ZipWriter::new(Cursor::new(Vec::new()));
    let opts = zip::write::SimpleFileOptions::default().compression_method(method);
    for (name, data) in parts {
        w.start_file(name.as_str(), opts).expect("entry");
        w.write_all(data).expect("write");
    }
    w.finish().expect("finish").into_inner()
}

fn lzfse(bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    lzfse_rust::encode_bytes(bytes, &mut out).expect("lzfse");
    out
}

/// A zip built from a case's parts (the entries of a capture).
pub(crate) fn zipped(case: &Case, method: zip::CompressionMethod) -> Vec<u8> {
    zip_of(&case.parts, method)
}

/// The phone's depth size of the 32x24 view.
const PHONE_DEPTH: (u32, u32) = (8, 6);

/// Two frames as Record3D writes them (quaternion x, y, z, w then position; the second turned 10
/// degrees about y), with or without the depth size in the metadata.
fn record3d(with_size: bool) -> Case {
    let [fx, fy, cx, cy] = K;
    let (s, c) = (5f64.to_radians().sin(), 5f64.to_radians().cos());
    let mut meta = serde_json::json!({
        "K": [fx, 0.0, 0.0, 0.0, fy, 0.0, cx, cy, 1.0], "w": W, "h": H, "fps": 30,
        "poses": [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], [0.0, s, 0.0, c, 0.1, 0.0, 0.0]],
    });
    if with_size {
        meta["dw"] = PHONE_DEPTH.0.into();
        meta["dh"] = PHONE_DEPTH.1.into();
    }
    let mm = depth_mm(PHONE_DEPTH.0, PHONE_DEPTH.1);
    let metres: Vec<u8> = mm
        .as_raw()
        .iter()
        .flat_map(|&v| (f32::from(v) / 1000.0).to_le_bytes())
        .collect();
    let conf: Vec<u8> = (0..mm.len()).map(|i| if i == 0 { 1 } else { 2 }).collect();
    let mut parts = vec![("metadata".to_string(), meta.to_string().into_bytes())];
    for n in 0..2 {
        parts.push((format!("rgbd/{n}.jpg"), jpeg(rgb(n * SHIFT))));
        parts.push((format!("rgbd/{n}.depth"), lzfse(&metres)));
        parts.push((format!("rgbd/{n}.conf"), lzfse(&conf)));
    }
    Case { parts }
}

/// Two frames as a Stray Scanner export under `prefix`, K for its 1920x1440 RGB, the frames exported
/// as 32x24 pictures of the same view.
fn stray(prefix: &str) -> Case {
    let scale = 1920.0 / f64::from(W);
    let [fx, fy, cx, cy] = K;
    let (cx, cy) = ((cx + 0.5) * scale - 0.5, (cy + 0.5) * scale - 0.5);
    let camera = format!(
        "{},0.0,{cx}\n0.0,{},{cy}\n0.0,0.0,1.0\n",
        fx * scale,
        fy * scale
    );
    let odometry = "timestamp, frame, x, y, z, qx, qy, qz, qw\n\
                    0.0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0\n\
                    0.016, 1, 0.1, 0.0, 0.0, 0.0, 0.0871557, 0.0, 0.9961947\n";
    let mut parts = vec![
        (format!("{prefix}camera_matrix.csv"), camera.into_bytes()),
        (
            format!("{prefix}odometry.csv"),
            odometry.as_bytes().to_vec(),
        ),
    ];
    let (dw, dh) = PHONE_DEPTH;
    let conf = image::GrayImage::from_fn(dw, dh, |x, _| image::Luma([if x == 0 { 1 } else { 2 }]));
    for n in 0..2 {
        parts.push((format!("{prefix}depth/{n:06}.png"), png(depth_mm(dw, dh))));
        parts.push((format!("{prefix}confidence/{n:06}.png"), png(conf.clone())));
        parts.push((format!("{prefix}rgb/{n:06}.png"), png(rgb(n * SHIFT))));
    }
    Case { parts }
}

/// A BOP scene of one image with object 5 at 0.7 m.
fn bop() -> Case {
    let [fx, fy, cx, cy] = K;
    let camera = serde_json::json!({"1": {"cam_K": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0], "depth_scale": 1.0}});
    let gt = serde_json::json!({"1": [{"obj_id": 5, "cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0.0, 0.0, 700.0]}]});
    let info = serde_json::json!({"1": [{"bbox_obj": OBJECT, "bbox_visib": OBJECT, "px_count_visib": 120}]});
    Case::new(vec![
        ("scene_camera.json", camera.to_string().into_bytes()),
        ("scene_gt.json", gt.to_string().into_bytes()),
        ("scene_gt_info.json", info.to_string().into_bytes()),
        ("rgb/000001.png", png(rgb(0))),
        ("mask_visib/000001_000000.png", png(mask(0))),
        ("depth/000001.png", png(depth_mm(W, H))),
    ])
}

/// A reproduction bundle of the 32x24 pair (its result made up: reading it does not check it), as its
/// entries.
fn bundle() -> Case {
    let params = [K[0], K[1], K[2], K[3]];
    let reference = refpose::capture::upload::reference(
        &png(rgb(0)),
        &png(depth_mm(W, H)),
        0.001,
        &png(mask(0)),
        params,
    )
    .expect("the seed's reference");
    let query =
        refpose::capture::upload::query(&png(rgb(SHIFT)), &png(mask(SHIFT)), params, "query")
            .expect("the seed's query");
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let result = refpose::bundle::RecordedResult {
        relative_rotation: identity,
        pose: refpose::geometry::Pose {
            r: glam::DMat3::IDENTITY,
            t: glam::DVec3::new(0.0, 0.0, 0.7),
        },
        loss: 0.25,
        top: vec![refpose::bundle::RecordedHypothesis {
            relative_rotation: identity,
            loss: 0.25,
        }],
    };
    let zip = refpose::bundle::Bundle::new(
        &reference,
        &query,
        refpose::protocol::Placement::Product,
        refpose::mesh::MeshOptions::default(),
        &refpose::solve::SearchConfig::fast(),
        "cpu",
        None,
        result,
    )
    .to_zip()
    .expect("the seed's bundle");
    let mut archive = zip::ZipArchive::new(Cursor::new(zip)).expect("a zip");
    let parts = (0..archive.len())
        .map(|i| {
            let mut entry = archive.by_index(i).expect("an entry");
            let mut bytes = Vec::new();
            std::io::Read::read_to_end(&mut entry, &mut bytes).expect("read");
            (entry.name().expect("a name").into_owned(), bytes)
        })
        .collect();
    Case { parts }
}

/// The seeds of every target, by target name.
pub(crate) fn all() -> Vec<(&'static str, Vec<(&'static str, Case)>)> {
    let one = |part: &'static str, bytes: Vec<u8>| Case::new(vec![(part, bytes)]);
    let params = f64s(&[0.001, K[0], K[1], K[2], K[3]]);
    let (pw, ph) = PHONE_DEPTH;
    let upload = |rgb_bytes: Vec<u8>, depth: Vec<u8>| {
        Case::new(vec![
            ("rgb", rgb_bytes),
            ("depth", depth),
            ("mask", png(mask(0))),
            ("params", params.clone()),
        ])
    };
    let segment = |depth: Option<Vec<u8>>| {
        let mut parts = vec![
            ("rgb", png(rgb(0))),
            ("k", f64s(&K)),
            ("box", u32s(&[8, 5, 16, 14])),
        ];
        parts.extend(depth.map(|d| ("depth", d)));
        Case::new(parts)
    };
    let mesh = |stride: u32| {
        let mut options = u32s(&[stride]);
        options.extend(f64s(&[4.0]));
        Case::new(vec![
            ("ref_rgb", png(rgb(0))),
            ("ref_depth", png(depth_mm(W, H))),
            ("ref_mask", png(mask(0))),
            ("query_rgb", jpeg(rgb(SHIFT))),
            ("query_mask", png(mask(SHIFT))),
            ("k", f64s(&K)),
            ("mesh", options),
        ])
    };
    let pairs = br#"{"pairs": {"5": [{"ref": 1, "query": 2}, {"ref": 2, "query": 1}], "12": [{"ref": 7, "query": 9}]}}"#;
    let config = |c: refpose::solve::SearchConfig| serde_json::to_vec_pretty(&c).expect("json");
    let deflated = zip::CompressionMethod::Deflated;
    let stored = zip::CompressionMethod::Stored;
    vec![
        (
            "decode_rgb",
            vec![
                ("png", one("image", png(rgb(0)))),
                ("jpeg", one("image", jpeg(rgb(0)))),
                ("grey", one("image", png(mask(0)))),
                (
                    "rgba16",
                    one("image", png(DynamicImage::ImageRgb8(rgb(0)).to_rgba16())),
                ),
                ("png_turned", one("image", png_exif(phone_exif()))),
                ("jpeg_turned", one("image", jpeg_exif(phone_exif()))),
            ],
        ),
        (
            "decode_mask",
            vec![
                ("png", one("image", png(mask(0)))),
                ("jpeg", one("image", jpeg(mask(0)))),
            ],
        ),
        (
            "decode_depth",
            vec![
                ("full", one("depth", png(depth_mm(W, H)))),
                ("phone", one("depth", png(depth_mm(pw, ph)))),
            ],
        ),
        (
            "upload",
            vec![
                ("png", upload(png(rgb(0)), png(depth_mm(W, H)))),
                (
                    "jpeg_phone_depth",
                    upload(jpeg(rgb(0)), png(depth_mm(pw, ph))),
                ),
            ],
        ),
        ("bop", vec![("scene", bop())]),
        (
            "config",
            vec![
                (
                    "fast",
                    one("config.json", config(refpose::solve::SearchConfig::fast())),
                ),
                (
                    "paper",
                    one("config.json", config(refpose::solve::SearchConfig::paper())),
                ),
            ],
        ),
        ("pairs", vec![("pairs", one("pairs.json", pairs.to_vec()))]),
        (
            "phone",
            vec![
                ("r3d", record3d(true)),
                ("r3d_old", record3d(false)),
                ("stray", stray("")),
                ("stray_zipped_folder", stray("scan/")),
            ],
        ),
        (
            "phone_zip",
            vec![
                ("r3d", one("capture", zipped(&record3d(true), deflated))),
                (
                    "r3d_stored",
                    one("capture", zipped(&record3d(false), stored)),
                ),
                ("stray", one("capture", zipped(&stray("scan/"), stored))),
            ],
        ),
        (
            "exif",
            vec![
                ("jpeg_35mm", one("image", jpeg_exif(phone_exif()))),
                ("jpeg_focal_plane", one("image", jpeg_exif(camera_exif()))),
                ("png_exif", one("image", png_exif(camera_exif()))),
            ],
        ),
        (
            "segment",
            vec![
                ("reference", segment(Some(png(depth_mm(W, H))))),
                ("query", segment(None)),
            ],
        ),
        ("mesh", vec![("stride1", mesh(1)), ("stride2", mesh(2))]),
        ("bundle", vec![("product", bundle())]),
        (
            "video",
            vec![
                ("two_frames", one("video", y4m_video(8, 6, 2))),
                ("odd_size", one("video", y4m_video(7, 5, 1))),
            ],
        ),
        (
            "model",
            vec![
                ("ascii", one("model", PLY_ASCII.as_bytes().to_vec())),
                ("binary", one("model", ply_binary())),
            ],
        ),
        (
            "link",
            vec![
                ("sample", link(sample_link())),
                ("bundle", link(bundle_link())),
                ("files", link(files_link())),
            ],
        ),
    ]
}

/// A sample link with boxes, a full configuration and a stated result.
fn sample_link() -> refpose::link::LinkState {
    use refpose::link::{LinkDevice, LinkInputs, LinkState, SampleMasks};
    LinkState {
        device: LinkDevice::Auto,
        inputs: LinkInputs::Sample {
            config: serde_json::to_value(refpose::solve::SearchConfig::fast()).expect("json"),
            semantic: true,
            masks: SampleMasks::Boxes {
                reference: [240, 180, 90, 110],
                query: [300, 200, 80, 100],
            },
        },
        expect: Some(refpose::bundle::Expected {
            relative_rotation: [[1.0, 0.0, 0.0], [0.0, 0.6, -0.8], [0.0, 0.8, 0.6]],
            loss: 0.176_485,
            backend: "cpu on wasm32".into(),
        }),
    }
}

/// A link to a bundle on the page's own server.
fn bundle_link() -> refpose::link::LinkState {
    use refpose::link::{LinkDevice, LinkInputs, LinkState};
    LinkState {
        device: LinkDevice::Cpu,
        inputs: LinkInputs::Bundle {
            url: "http://127.0.0.1:8080/bundles/run.refpose.zip".into(),
            bytes: 331_420,
        },
        expect: None,
    }
}

/// A link to a user's files: a reference with a box, a query with a mask file and no K.
fn files_link() -> refpose::link::LinkState {
    use refpose::link::{LinkFile, LinkInputs, LinkObject, LinkQuery, LinkReference, LinkState};
    let file = |name: &str, bytes| LinkFile {
        url: format!("https://example.org/my-run/{name}"),
        bytes,
    };
    LinkState {
        inputs: LinkInputs::Files {
            config: "fast".into(),
            semantic: true,
            reference: LinkReference {
                rgb: file("reference.png", 151_020),
                depth: file("reference_depth.png", 4_870),
                unit: 0.001,
                k: [572.41, 573.57, 325.26, 242.05],
                object: LinkObject::Box {
                    rect: [108, 86, 72, 117],
                },
            },
            query: LinkQuery {
                rgb: file("query.jpg", 97_300),
                k: None,
                object: LinkObject::Mask {
                    file: file("query_mask.png", 2_100),
                },
            },
        },
        ..sample_link()
    }
}

/// A link's two parts: its hash and its state's JSON.
fn link(state: refpose::link::LinkState) -> Case {
    Case::new(vec![
        (
            "hash",
            state.encode().expect("the seed's link").into_bytes(),
        ),
        ("state.json", serde_json::to_vec(&state).expect("json")),
    ])
}

/// Rewrites the committed corpus from [`all`].
pub(crate) fn write_corpus() {
    for (target, seeds) in all() {
        let dir = corpus_dir(target);
        std::fs::remove_dir_all(&dir).ok();
        std::fs::create_dir_all(&dir).expect("corpus dir");
        for (name, case) in seeds {
            std::fs::write(dir.join(format!("{name}.case")), case.encode()).expect("write seed");
        }
    }
}

/// A YUV4MPEG2 video of `n` frames of the test picture cut to `w` x `h`.
fn y4m_video(w: u32, h: u32, n: usize) -> Vec<u8> {
    let picture = image::imageops::crop_imm(&rgb(0), 0, 0, w, h).to_image();
    let mut out = refpose::capture::y4m::header(w, h, 10);
    for _ in 0..n {
        out.extend(refpose::capture::y4m::encode_frame(&picture));
    }
    out
}

/// A coloured quad as BOP writes models (ASCII).
const PLY_ASCII: &str = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\
0 0 0 255 0 0\n100 0 0 0 255 0\n100 100 0 0 0 255\n0 100 0 10 20 30\n4 0 1 2 3\n";

/// The same quad, binary little-endian.
fn ply_binary() -> Vec<u8> {
    let header = PLY_ASCII
        .split("end_header\n")
        .next()
        .unwrap_or_default()
        .replace("ascii", "binary_little_endian");
    let mut out = format!("{header}end_header\n").into_bytes();
    for (p, c) in [
        ([0.0f32, 0.0, 0.0], [255u8, 0, 0]),
        ([100.0, 0.0, 0.0], [0, 255, 0]),
        ([100.0, 100.0, 0.0], [0, 0, 255]),
        ([0.0, 100.0, 0.0], [10, 20, 30]),
    ] {
        for v in p {
            out.extend(v.to_le_bytes());
        }
        out.extend(c);
    }
    out.push(4);
    for i in [0i32, 1, 2, 3] {
        out.extend(i.to_le_bytes());
    }
    out
}
