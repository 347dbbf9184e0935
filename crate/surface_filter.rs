//! Depth as the mesh takes it from a real sensor: a masked pixel whose depth disagrees with the surface
//! around it is dropped. Sensor depth is registered to the colour image only approximately, so a
//! mask's border carries a band of the background's depth (on LM-O's Kinect frames 9% of an object's
//! pixels lie 3-7 cm behind it) and occluders' edges bleed in front; a mesh built on them grows fins
//! that no view of the object has. Rendered depth passes unchanged.

use crate::capture::{DepthMap, Mask};
use serde::{Deserialize, Serialize};

/// How far a pixel may lie from the median depth of the masked pixels around it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SurfaceFilter {
    /// Half-size of the square window, in pixels of the crop the mesh is built from.
    pub radius: u32,
    /// Largest distance from the window's median, as a fraction of the median depth of the mask.
    pub tolerance: f64,
    /// How many times the filter is applied (a band wider than the window is peeled from its inside).
    pub passes: u32,
    /// Masked pixels without depth (sensor holes, the pixels dropped here) within this many pixels of
    /// valid ones take the median of their valid neighbours, so the mesh keeps their colour (0: none).
    #[serde(default)]
    pub fill: u32,
    /// Last, each masked pixel takes the median depth of the masked pixels within this radius (sensor
    /// noise, which a turned view shows as jagged surfaces; 0: none).
    #[serde(default)]
    pub smooth: u32,
}

impl Default for SurfaceFilter {
    fn default() -> Self {
        Self {
            radius: 6,
            tolerance: 0.02,
            passes: 2,
            fill: 0,
            smooth: 0,
        }
    }
}

/// The command line's form: `off`, `on` (the defaults) or the filter's JSON.
pub fn parse(s: &str) -> Result<Option<SurfaceFilter>, String> {
    match s {
        "off" => Ok(None),
        "on" => Ok(Some(SurfaceFilter::default())),
        _ => serde_json::from_str(s).map(Some).map_err(|e| {
            format!(
                "{s:?} is not off, on or a surface filter's JSON ({e}): e.g. \
                 {{\"radius\":6,\"tolerance\":0.02,\"passes\":2,\"fill\":8}}"
            )
        }),
    }
}

fn median(values: &mut [f32]) -> f32 {
    let mid = values.len() / 2;
    *values.select_nth_unstable_by(mid, f32::total_cmp).1
}

/// `depth` with the masked pixels that stand off the surface around them set to 0 (invalid).
pub fn filtered(depth: &DepthMap, mask: &Mask, f: &SurfaceFilter) -> DepthMap {
    let valid = |d: &DepthMap, x: u32, y: u32| mask.get(x, y) && d.get(x, y) > 0.0;
    let mut all: Vec<f32> = (0..depth.height)
        .flat_map(|y| (0..depth.width).map(move |x| (x, y)))
        .filter(|&(x, y)| valid(depth, x, y))
        .map(|(x, y)| depth.get(x, y))
        .collect();
    if all.is_empty() {
        return depth.clone();
    }
    let tolerance = f.tolerance as f32 * median(&mut all);
    let mut current = depth.clone();
    let mut window = Vec::with_capacity(((2 * f.radius + 1) * (2 * f.radius + 1)) as usize);
    for _ in 0..f.passes {
        let mut next = current.clone();
        for y in 0..depth.height {
            for x in 0..depth.width {
                if !valid(&current, x, y) {
                    continue;
                }
                let m = window_median(&current, mask, x, y, f.radius, &mut window);
                if (current.get(x, y) - m).abs() > tolerance {
                    next.set(x, y, 0.0);
                }
            }
        }
        current = next;
    }
    for _ in 0..f.fill {
        current = grown(&current, mask);
    }
    if f.smooth > 0 {
        let mut smoothed = current.clone();
        for y in 0..depth.height {
            for x in 0..depth.width {
                if valid(&current, x, y) {
                    let m = window_median(&current, mask, x, y, f.smooth, &mut window);
                    smoothed.set(x, y, m);
                }
            }
        }
        current = smoothed;
    }
    current
}

/// The median depth of the masked valid pixels within `radius` of (x, y) (which is one of them).
fn window_median(
    depth: &DepthMap,
    mask: &Mask,
    x: u32,
    y: u32,
    radius: u32,
    window: &mut Vec<f32>,
) -> f32 {
    window.clear();
    let (y0, y1) = (y.saturating_sub(radius), (y + radius).min(depth.height - 1));
    let (x0, x1) = (x.saturating_sub(radius), (x + radius).min(depth.width - 1));
    for wy in y0..=y1 {
        for wx in x0..=x1 {
            if mask.get(wx, wy) && depth.get(wx, wy) > 0.0 {
                window.push(depth.get(wx, wy));
            }
        }
    }
    median(window)
}

/// One ring of fill: each masked pixel without depth that has valid 8-neighbours takes their median.
fn grown(depth: &DepthMap, mask: &Mask) -> DepthMap {
    let mut next = depth.clone();
    let mut around = Vec::with_capacity(8);
    for y in 0..depth.height {
        for x in 0..depth.width {
            if !mask.get(x, y) || depth.get(x, y) > 0.0 {
                continue;
            }
            around.clear();
            for (dx, dy) in [
                (-1, -1),
                (0, -1),
                (1, -1),
                (-1, 0),
                (1, 0),
                (-1, 1),
                (0, 1),
                (1, 1),
            ] {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                if nx < 0 || ny < 0 || nx >= depth.width as i64 || ny >= depth.height as i64 {
                    continue;
                }
                let z = depth.get(nx as u32, ny as u32);
                if mask.get(nx as u32, ny as u32) && z > 0.0 {
                    around.push(z);
                }
            }
            if !around.is_empty() {
                next.set(x, y, median(&mut around));
            }
        }
    }
    next
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_band_of_background_depth_is_peeled_and_a_slanted_surface_kept() {
        // A 20x20 mask over a plane slanting 1 mm per pixel around 1 m, its top 3 rows at the depth of a
        // wall 5 cm behind.
        let (w, h) = (20, 20);
        let mut d = DepthMap::new(w, h);
        let mut m = Mask::new(w, h);
        for y in 0..h {
            for x in 0..w {
                m.set(x, y, true);
                let z = if y < 3 { 1.05 } else { 1.0 + 0.001 * x as f32 };
                d.set(x, y, z);
            }
        }
        let out = filtered(&d, &m, &SurfaceFilter::default());
        let dropped = |y0: u32, y1: u32| {
            (y0..y1)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .filter(|&(x, y)| out.get(x, y) == 0.0)
                .count()
        };
        assert_eq!(dropped(0, 3), 60, "the whole band");
        assert_eq!(dropped(3, h), 0, "none of the plane");
        // Filled, the band continues the plane.
        let filled = filtered(
            &d,
            &m,
            &SurfaceFilter {
                fill: 3,
                ..SurfaceFilter::default()
            },
        );
        for x in 0..w {
            let z = filled.get(x, 0);
            assert!(
                (z - (1.0 + 0.001 * x as f32)).abs() < 0.002,
                "({x}, 0): {z}"
            );
        }
    }
}
