//! Pictures for people: crops, renders and meshes as PNG.

use crate::crop::Rgb;
use crate::mesh::Mesh;
use image::RgbImage;

/// A channel in [0, 1] as an 8-bit value (clamped, rounded).
pub fn byte(c: f32) -> u8 {
    (c.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// An RGB plane in [0, 1] as an 8-bit image.
pub fn to_image(rgb: &Rgb) -> RgbImage {
    RgbImage::from_fn(rgb.width, rgb.height, |x, y| {
        image::Rgb(rgb.get(x, y).map(byte))
    })
}

/// Images side by side (tops aligned, black below shorter ones).
pub fn side_by_side(images: &[&RgbImage]) -> RgbImage {
    let w = images.iter().map(|i| i.width()).sum();
    let h = images.iter().map(|i| i.height()).max().unwrap_or(0);
    let mut out = RgbImage::new(w, h);
    let mut x0 = 0;
    for img in images {
        for (x, y, p) in img.enumerate_pixels() {
            out.put_pixel(x0 + x, y, *p);
        }
        x0 += img.width();
    }
    out
}

/// The mesh's triangle edges drawn in green over `background` (the crop the mesh was built from), both
/// enlarged `scale` times so single-pixel triangles stay visible.
pub fn wireframe(mesh: &Mesh, background: &Rgb, scale: u32) -> RgbImage {
    let small = to_image(background);
    let mut out = RgbImage::from_fn(small.width() * scale, small.height() * scale, |x, y| {
        *small.get_pixel(x / scale, y / scale)
    });
    let green = image::Rgb([40u8, 255, 80]);
    let centre = |i: u32| mesh.pixels[i as usize].map(|c| (c * scale + scale / 2) as f32);
    for tri in &mesh.triangles {
        for (a, b) in [(tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])] {
            let ([ua, va], [ub, vb]) = (centre(a), centre(b));
            let steps = (ub - ua).abs().max((vb - va).abs()).max(1.0) as u32;
            for s in 0..=steps {
                let t = s as f32 / steps as f32;
                let x = (ua + t * (ub - ua)).round() as u32;
                let y = (va + t * (vb - va)).round() as u32;
                if x < out.width() && y < out.height() {
                    out.put_pixel(x, y, green);
                }
            }
        }
    }
    out
}

/// Saves a PNG, naming the file on failure.
pub fn save(img: &RgbImage, path: &std::path::Path) -> Result<(), String> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    img.save(path)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}
