//! The supporting plane (a table, a floor) from 3D points, by RANSAC: planes through three random points,
//! the one with the most points within a threshold wins, then a least-squares fit to its inliers (the
//! normal is the covariance's smallest eigenvector).

use crate::geometry::rotation::SplitMix64;
use glam::DVec3;

/// A plane `normal . p + offset = 0`, its unit normal pointing towards the camera (the origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneFit {
    /// Unit normal, towards the camera.
    pub normal: DVec3,
    /// Offset: the camera's height above the plane is `offset` (> 0).
    pub offset: f64,
    /// Robust spread of the inliers' heights (1.4826 x median absolute height), metres.
    pub sigma: f64,
    /// Points within the threshold of the final plane.
    pub inliers: usize,
}

impl PlaneFit {
    /// Signed distance of `p` from the plane, positive on the camera's side.
    pub fn height(&self, p: DVec3) -> f64 {
        self.normal.dot(p) + self.offset
    }

    /// The plane through `centroid` with `normal`, oriented towards the camera.
    fn through(centroid: DVec3, normal: DVec3) -> Option<Self> {
        let n = normal.try_normalize()?;
        let offset = -n.dot(centroid);
        let (n, offset) = if offset < 0.0 {
            (-n, -offset)
        } else {
            (n, offset)
        };
        Some(Self {
            normal: n,
            offset,
            sigma: 0.0,
            inliers: 0,
        })
    }
}

/// Eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix (cyclic Jacobi rotations).
fn smallest_eigenvector(mut a: [[f64; 3]; 3]) -> DVec3 {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..32 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off < 1e-18 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-30 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for row in &mut a {
                let (akp, akq) = (row[p], row[q]);
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (row_p, row_q) = (a[p], a[q]);
            for (k, (apk, aqk)) in row_p.iter().zip(&row_q).enumerate() {
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for row in &mut v {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let k = (0..3)
        .min_by(|&i, &j| a[i][i].total_cmp(&a[j][j]))
        .unwrap_or(0);
    DVec3::new(v[0][k], v[1][k], v[2][k])
}

/// The least-squares plane of `points`.
fn least_squares(points: &[DVec3]) -> Option<PlaneFit> {
    let n = points.len() as f64;
    let c = points.iter().copied().sum::<DVec3>() / n;
    let mut m = [[0.0; 3]; 3];
    for p in points {
        let d = (*p - c).to_array();
        for r in 0..3 {
            for k in 0..3 {
                m[r][k] += d[r] * d[k];
            }
        }
    }
    PlaneFit::through(c, smallest_eigenvector(m))
}

/// The plane with most of `points` within `threshold` metres, found from `iterations` random triples and
/// refitted to its inliers; `None` with fewer than three points or no plane holding `min_inliers`.
pub fn ransac(
    points: &[DVec3],
    threshold: f64,
    iterations: usize,
    min_inliers: usize,
) -> Option<PlaneFit> {
    if points.len() < 3 {
        return None;
    }
    let mut rng = SplitMix64::new(0x0074_6162_6c65);
    let mut pick = || (rng.next_u64() % points.len() as u64) as usize;
    let count = |f: &PlaneFit| {
        points
            .iter()
            .filter(|p| f.height(**p).abs() <= threshold)
            .count()
    };
    let mut best: Option<(usize, PlaneFit)> = None;
    for _ in 0..iterations {
        let (a, b, c) = (points[pick()], points[pick()], points[pick()]);
        let Some(f) = PlaneFit::through(a, (b - a).cross(c - a)) else {
            continue;
        };
        let n = count(&f);
        if best.as_ref().is_none_or(|(m, _)| n > *m) {
            best = Some((n, f));
        }
    }
    let (_, mut fit) = best?;
    // Two rounds of least squares on the inliers.
    for _ in 0..2 {
        let inl: Vec<DVec3> = points
            .iter()
            .copied()
            .filter(|p| fit.height(*p).abs() <= threshold)
            .collect();
        if inl.len() < 3 {
            return None;
        }
        fit = least_squares(&inl)?;
    }
    let mut heights: Vec<f64> = points
        .iter()
        .map(|p| fit.height(*p).abs())
        .filter(|h| *h <= threshold)
        .collect();
    if heights.len() < min_inliers.max(3) {
        return None;
    }
    let mid = heights.len() / 2;
    let median = *heights.select_nth_unstable_by(mid, f64::total_cmp).1;
    fit.sigma = 1.4826 * median;
    fit.inliers = heights.len();
    Some(fit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tilted_table_is_found_among_clutter() {
        let mut rng = SplitMix64::new(9);
        let normal = DVec3::new(0.0, -0.8, -0.6).normalize();
        let on_plane = |u: f64, v: f64| {
            // A plane 0.9 m from the camera: points p with normal . p = -0.9.
            let e1 = DVec3::X;
            let e2 = normal.cross(e1).normalize();
            -0.9 * normal + u * e1 + v * e2
        };
        let mut pts: Vec<DVec3> = (0..400)
            .map(|_| {
                let noise = (rng.next_f64() - 0.5) * 0.004;
                on_plane(rng.next_f64() - 0.5, rng.next_f64() - 0.5) + noise * normal
            })
            .collect();
        for _ in 0..200 {
            pts.push(DVec3::new(
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
                0.5 + rng.next_f64(),
            ));
        }
        let fit = ransac(&pts, 0.01, 200, 50).expect("a plane");
        assert!(fit.normal.dot(normal) > 0.999, "{:?}", fit.normal);
        assert!((fit.offset - 0.9).abs() < 0.002, "{}", fit.offset);
        assert!(fit.inliers >= 400 && fit.sigma < 0.003, "{fit:?}");
        assert!(fit.height(DVec3::ZERO) > 0.0);
        assert!(ransac(&pts[..2], 0.01, 10, 1).is_none());
    }
}
