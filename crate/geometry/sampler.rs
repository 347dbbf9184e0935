//! Candidate rotations for the initial search (DESIGN.md §1 step 7): the paper's 4200-candidate sampler,
//! and a near-uniform SO(3) grid of any size with its coverage.

use super::rotation::random_rotations;
use glam::{DMat3, DQuat, DVec3};

/// Number of sunflower rays of the paper sampler.
const PAPER_RAYS: usize = 200;
/// Number of in-plane hints of the paper sampler's second block.
const PAPER_HINTS: usize = 4000;

/// `n` points on the unit sphere as a sunflower (Fibonacci) spiral: for k in 0..n with i = k + 0.5,
/// phi = acos(1 - 2i/n), theta = pi (1 + sqrt 5) i.
pub fn fibonacci_sphere(n: usize) -> Vec<DVec3> {
    (0..n)
        .map(|k| {
            let i = k as f64 + 0.5;
            let phi = (1.0 - 2.0 * i / n as f64).acos();
            let theta = std::f64::consts::PI * (1.0 + 5f64.sqrt()) * i;
            DVec3::new(theta.cos() * phi.sin(), theta.sin() * phi.sin(), phi.cos())
        })
        .collect()
}

/// The paper's 200 sunflower rays.
pub fn sunflower_rays() -> Vec<DVec3> {
    fibonacci_sphere(PAPER_RAYS)
}

/// Rotations near `centre`: exp(angle * axis) * centre for `axes` axes on a Fibonacci sphere and the angles
/// radius/2 and radius (degrees).
pub fn neighbourhood(centre: &DMat3, axes: usize, radius_deg: f64) -> Vec<DMat3> {
    let axes = fibonacci_sphere(axes);
    [0.5, 1.0]
        .iter()
        .flat_map(|f| {
            let angle = (f * radius_deg).to_radians();
            axes.iter()
                .map(move |a| DMat3::from_axis_angle(*a, angle) * *centre)
        })
        .collect()
}

/// A rotation whose rows are [right; down; forward].
fn from_rows(right: DVec3, down: DVec3, forward: DVec3) -> DMat3 {
    DMat3::from_cols(right, down, forward).transpose()
}

/// The paper's 4200 candidates. Block A (200): forward f = -ray, right = normalize(f x z),
/// down = normalize(f x right). Block B (4000): candidate 200 + k uses f[k mod 200] and the hint
/// d_k = (cos 2 pi k / 4000, sin 2 pi k / 4000, 0): right = normalize(d_k x f), down = normalize(f x right).
pub fn paper_candidates() -> Vec<DMat3> {
    let forwards: Vec<DVec3> = sunflower_rays().into_iter().map(|r| -r).collect();
    let block_a = forwards.iter().map(|&f| {
        let right = f.cross(DVec3::Z).normalize();
        from_rows(right, f.cross(right).normalize(), f)
    });
    let block_b = (0..PAPER_HINTS).map(|k| {
        let f = forwards[k % PAPER_RAYS];
        let a = std::f64::consts::TAU * k as f64 / PAPER_HINTS as f64;
        let right = DVec3::new(a.cos(), a.sin(), 0.0).cross(f).normalize();
        from_rows(right, f.cross(right).normalize(), f)
    });
    block_a.chain(block_b).collect()
}

/// psi of the super-Fibonacci spiral: the real root of psi^4 = psi + 4.
const SUPER_FIBONACCI_PSI: f64 = 1.533_751_168_755_204_3;

/// `n` near-uniform rotations: a super-Fibonacci spiral (Alexa, CVPR 2022) of `n` unit quaternions on S^3.
/// Uniform on S^3 is uniform on SO(3) (the double cover is even), and the full sphere covers better than
/// keeping one hemisphere of 2n points.
pub fn uniform_grid(n: usize) -> Vec<DMat3> {
    let phi = std::f64::consts::SQRT_2;
    (0..n)
        .map(|i| {
            let s = i as f64 + 0.5;
            let r = (s / n as f64).sqrt();
            let big_r = (1.0 - s / n as f64).sqrt();
            let alpha = std::f64::consts::TAU * s / phi;
            let beta = std::f64::consts::TAU * s / SUPER_FIBONACCI_PSI;
            let q = DQuat::from_xyzw(
                r * alpha.sin(),
                r * alpha.cos(),
                big_r * beta.sin(),
                big_r * beta.cos(),
            );
            DMat3::from_quat(q.normalize())
        })
        .collect()
}

/// How well a set of rotations covers SO(3): angles (degrees) from random rotations to their nearest
/// candidate.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Coverage {
    /// Median nearest-candidate angle.
    pub median_deg: f64,
    /// Largest nearest-candidate angle seen.
    pub max_deg: f64,
}

/// Coverage of `candidates` measured with `probes` uniformly random rotations (fixed `seed`).
pub fn coverage(candidates: &[DMat3], probes: usize, seed: u64) -> Coverage {
    let quats: Vec<DQuat> = candidates
        .iter()
        .map(|m| DQuat::from_mat3(m).normalize())
        .collect();
    let mut nearest: Vec<f64> = random_rotations(probes, seed)
        .iter()
        .map(|m| {
            let p = DQuat::from_mat3(m).normalize();
            let best = quats.iter().map(|q| q.dot(p).abs()).fold(0.0, f64::max);
            2.0 * best.min(1.0).acos().to_degrees()
        })
        .collect();
    nearest.sort_by(f64::total_cmp);
    Coverage {
        median_deg: nearest[nearest.len() / 2],
        max_deg: nearest[nearest.len() - 1],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candidates_are_rotations() {
        for m in paper_candidates().iter().chain(uniform_grid(500).iter()) {
            assert!((m.transpose() * *m - DMat3::IDENTITY)
                .abs()
                .to_cols_array()
                .iter()
                .all(|v| *v < 1e-9));
            assert!((m.determinant() - 1.0).abs() < 1e-9);
        }
        assert_eq!(paper_candidates().len(), 4200);
        assert_eq!(uniform_grid(4200).len(), 4200);
    }
}
