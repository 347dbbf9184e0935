//! The fuzz targets: each takes a case's parts as the files a user would give and calls the public API
//! on them the way the CLI and the web app do, going on after a call fails where later calls read other
//! code.

use super::case::Case;
use super::runner::{Outcome, Target};
use super::seeds;
use refpose::capture::phone::PhoneCapture;
use refpose::capture::{bop::BopScene, bop::DepthDir, decode, exif, ply, upload, y4m};
use refpose::mesh::MeshOptions;
use refpose::protocol::{Pair, Placement};
use refpose::segment::{segment_frame, BoxPx, Hints, SegmentOptions};
use std::path::PathBuf;

/// A call's result as an [`Outcome`].
fn done<T, E: Into<Box<dyn std::error::Error>>>(r: Result<T, E>) -> Outcome {
    r.map(drop).map_err(Into::into)
}

/// The first error of calls that all ran.
fn all(results: Vec<Outcome>) -> Outcome {
    results.into_iter().collect()
}

/// `N` little-endian values of a binary part, 0 where the part is too short.
fn numbers<const N: usize, const B: usize, T: Default + Copy>(
    bytes: &[u8],
    from: fn([u8; B]) -> T,
) -> [T; N] {
    let mut out = [T::default(); N];
    for (o, chunk) in out.iter_mut().zip(bytes.chunks_exact(B)) {
        *o = from(chunk.try_into().expect("B bytes"));
    }
    out
}

fn f64s<const N: usize>(bytes: &[u8]) -> [f64; N] {
    numbers(bytes, f64::from_le_bytes)
}

fn u32s<const N: usize>(bytes: &[u8]) -> [u32; N] {
    numbers(bytes, u32::from_le_bytes)
}

/// A fresh folder holding the case's parts as files (part names are relative paths).
fn folder(target: &str, case: &Case) -> std::io::Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("refpose-fuzz-{}-{target}", std::process::id()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir)?;
    }
    std::fs::create_dir_all(&dir)?;
    for (name, bytes) in &case.parts {
        if name.contains("..") {
            return Err(std::io::Error::other("a part name leaves the folder"));
        }
        let path = dir.join(name);
        std::fs::create_dir_all(path.parent().unwrap_or(&dir))?;
        std::fs::write(path, bytes)?;
    }
    Ok(dir)
}

fn decode_rgb(case: &Case) -> Outcome {
    done(decode::rgb(case.bytes("image"), "fuzz"))
}

fn decode_mask(case: &Case) -> Outcome {
    done(decode::mask(case.bytes("image"), "fuzz"))
}

fn decode_depth(case: &Case) -> Outcome {
    done(decode::depth_u16(case.bytes("depth"), "fuzz", 0.001))
}

/// The four ways the web app and the CLI take a user's files; `params` is the depth unit then K.
fn upload(case: &Case) -> Outcome {
    let (rgb, depth, mask) = (case.bytes("rgb"), case.bytes("depth"), case.bytes("mask"));
    let [unit, fx, fy, cx, cy] = f64s(case.bytes("params"));
    let k = [fx, fy, cx, cy];
    all(vec![
        done(upload::reference(rgb, depth, unit, mask, k)),
        done(upload::query(rgb, mask, k, "query")),
        done(upload::reference_image(rgb, depth, unit, k)),
        done(upload::query_image(rgb, k, "query")),
    ])
}

/// A scene folder of the case's files, its images and boxes read as `refpose estimate --bop` and the
/// pair generator do.
fn bop(case: &Case) -> Outcome {
    let dir = folder("bop", case)?;
    let scene = BopScene::open(&dir, 2)?;
    let mut results = vec![done(refpose::eval::pairs::generate(&scene, &[5], 4, 1))];
    for imid in scene.image_ids().into_iter().take(3) {
        results.push(done(scene.camera(imid, 32, 24)));
        results.push(done(scene.frame(imid, 5, Some(DepthDir::Depth))));
        results.push(done(scene.frame(imid, 5, None)));
        results.push(done(scene.visible_box(imid, 5)));
    }
    all(results)
}

fn config(case: &Case) -> Outcome {
    let text = String::from_utf8_lossy(case.bytes("config.json"));
    all(vec![
        done(refpose::solve::SearchConfig::from_json(&text, "fuzz")),
        done(refpose::solve::SearchConfig::from_name_or_json(&text)),
    ])
}

fn pairs(case: &Case) -> Outcome {
    let dir = folder("pairs", case)?;
    done(refpose::eval::pairs::read_pairs_file(
        &dir.join("pairs.json"),
    ))
}

/// What `refpose capture-info` and `estimate --ref CAPTURE#N` read: the summary, the first frames' depth,
/// reference and query, a frame that is not there, and the phone's rotation between frames.
fn capture(mut capture: PhoneCapture) -> Outcome {
    let frames = capture.info().frames.clone();
    // A frame that is not there is refused whatever the capture; only its message is exercised.
    let _ = capture.depth(u32::MAX);
    let mut results = Vec::new();
    for &n in frames.iter().take(2) {
        results.push(done(capture.depth(n)));
        results.push(done(capture.reference(n, None)));
        results.push(done(capture.query(n, None)));
    }
    let (first, last) = (frames[0], frames[frames.len() - 1]);
    results.push(
        capture
            .relative_rotation(first, last)
            .map(drop)
            .ok_or_else(|| "no poses".into()),
    );
    all(results)
}

/// A capture whose entries are the case's parts.
fn phone(case: &Case) -> Outcome {
    let bytes = seeds::zipped(case, zip::CompressionMethod::Stored);
    capture(PhoneCapture::open_zip(bytes, "fuzz.r3d")?)
}

/// A capture archive mutated as a whole (its ZIP headers too).
fn phone_zip(case: &Case) -> Outcome {
    capture(PhoneCapture::open_zip(
        case.bytes("capture").to_vec(),
        "fuzz.zip",
    )?)
}

/// The EXIF K at the picture's size, at a phone's and at degenerate sizes.
fn exif(case: &Case) -> Outcome {
    let sizes = [
        (32, 24),
        (4032, 3024),
        (0, 0),
        (1, u32::MAX),
        (u32::MAX, u32::MAX),
    ];
    let found = sizes
        .iter()
        .filter(|(w, h)| exif::approximate_k(case.bytes("image"), *w, *h).is_some())
        .count();
    if found == 0 {
        return Err("no EXIF K".into());
    }
    Ok(())
}

/// A video (`refpose track --video`), every frame decoded.
fn video(case: &Case) -> Outcome {
    let v = y4m::Y4m::parse(case.bytes("video"))?;
    for i in 0..v.len() {
        v.frame(i).ok_or("a parsed frame that does not decode")?;
    }
    Ok(())
}

/// An object model (`refpose sequence --model`).
fn model(case: &Case) -> Outcome {
    ply::read_model(case.bytes("model"))?;
    Ok(())
}

/// A mask from a box: the reference's from depth where the case has depth, the query's by GrabCut.
fn segment(case: &Case) -> Outcome {
    let k = f64s(case.bytes("k"));
    let frame = match case.get("depth") {
        Some(depth) => upload::reference_image(case.bytes("rgb"), depth, 0.001, k)?,
        None => upload::query_image(case.bytes("rgb"), k, "query")?,
    };
    let [x, y, w, h] = u32s(case.bytes("box"));
    let bbox = BoxPx { x, y, w, h };
    done(segment_frame(
        &frame,
        bbox,
        &Hints::none(),
        &SegmentOptions::default(),
    ))
}

/// The product protocol's pair (crops, mesh, translation from the masks); `mesh` is the stride then
/// the edge ratio.
fn mesh(case: &Case) -> Outcome {
    let k = f64s(case.bytes("k"));
    let reference = upload::reference(
        case.bytes("ref_rgb"),
        case.bytes("ref_depth"),
        0.001,
        case.bytes("ref_mask"),
        k,
    )?;
    let query = upload::query(
        case.bytes("query_rgb"),
        case.bytes("query_mask"),
        k,
        "query",
    )?;
    let options = case.bytes("mesh");
    let [stride] = u32s(options);
    let [edge_ratio] = f64s(options.get(4..).unwrap_or_default());
    let mesh = MeshOptions {
        stride,
        edge_ratio,
        surface_filter: None,
    };
    done(Pair::prepare(&reference, &query, &mesh, Placement::Product))
}

/// A reproduction bundle whose entries are the case's parts, read and its pair prepared as `refpose
/// reproduce` does.
fn bundle(case: &Case) -> Outcome {
    let bytes = seeds::zipped(case, zip::CompressionMethod::Stored);
    done(refpose::bundle::Bundle::from_zip(bytes, "fuzz.zip")?.pair())
}

/// A link's hash (`hash`) and a state's JSON (`state.json`) read as the page reads them; a state that
/// reads must write a link that reads back to it.
fn link(case: &Case) -> Outcome {
    use refpose::link::LinkState;
    const ORIGIN: &str = "http://127.0.0.1:8080";
    let hash = String::from_utf8_lossy(case.bytes("hash"));
    let from_hash = LinkState::decode(&hash, ORIGIN);
    let from_json = LinkState::from_json(case.bytes("state.json"), ORIGIN);
    for state in [&from_hash, &from_json].into_iter().flatten() {
        let again = LinkState::decode(&state.encode()?, ORIGIN)?;
        assert_eq!(&again, state, "a link state does not survive its own link");
    }
    all(vec![done(from_hash), done(from_json)])
}

pub(crate) const ALL: [Target; 16] = [
    Target {
        name: "decode_rgb",
        run: decode_rgb,
    },
    Target {
        name: "decode_mask",
        run: decode_mask,
    },
    Target {
        name: "decode_depth",
        run: decode_depth,
    },
    Target {
        name: "upload",
        run: upload,
    },
    Target {
        name: "bop",
        run: bop,
    },
    Target {
        name: "config",
        run: config,
    },
    Target {
        name: "pairs",
        run: pairs,
    },
    Target {
        name: "phone",
        run: phone,
    },
    Target {
        name: "phone_zip",
        run: phone_zip,
    },
    Target {
        name: "exif",
        run: exif,
    },
    Target {
        name: "segment",
        run: segment,
    },
    Target {
        name: "mesh",
        run: mesh,
    },
    Target {
        name: "bundle",
        run: bundle,
    },
    Target {
        name: "video",
        run: video,
    },
    Target {
        name: "model",
        run: model,
    },
    Target {
        name: "link",
        run: link,
    },
];
