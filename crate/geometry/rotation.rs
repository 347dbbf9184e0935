//! Rotations and rigid poses.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// A rigid transform p' = R p + t (metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Rotation.
    pub r: DMat3,
    /// Translation in metres.
    pub t: DVec3,
}

impl Pose {
    /// The identity pose.
    pub const IDENTITY: Self = Self {
        r: DMat3::IDENTITY,
        t: DVec3::ZERO,
    };

    /// Builds a pose from a row-major 3x3 rotation (as BOP stores it) and a translation. The matrix is
    /// projected onto the nearest rotation: stored ones are rounded (BOP's have determinants up to 1.014).
    pub fn from_row_major(r: [f64; 9], t: DVec3) -> Self {
        Self {
            r: nearest_rotation(&DMat3::from_cols_array(&r).transpose()),
            t,
        }
    }

    /// Applies the pose to a point.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.r * p + self.t
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Self {
        let rt = self.r.transpose();
        Self {
            r: rt,
            t: -(rt * self.t),
        }
    }

    /// `self` after `first`: p -> self(first(p)).
    pub fn after(&self, first: &Pose) -> Self {
        Self {
            r: self.r * first.r,
            t: self.r * first.t + self.t,
        }
    }
}

/// The rotation nearest to `m` (its polar factor), by the iteration M <- (M + M^-T) / 2.
pub fn nearest_rotation(m: &DMat3) -> DMat3 {
    let mut r = *m;
    for _ in 0..20 {
        let next = (r + r.inverse().transpose()) * 0.5;
        let done = (next - r).abs().to_cols_array().iter().all(|d| *d < 1e-15);
        r = next;
        if done {
            break;
        }
    }
    r
}

/// The rows of a rotation, as BOP and the reports write it (row-major).
pub fn rows(m: &DMat3) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| m.row(i).to_array())
}

/// Geodesic angle between two rotations in degrees: acos(clamp((tr(A^T B) - 1) / 2)).
pub fn geodesic_deg(a: &DMat3, b: &DMat3) -> f64 {
    let m = a.transpose() * *b;
    let tr = m.x_axis.x + m.y_axis.y + m.z_axis.z;
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// SplitMix64: a tiny deterministic generator, so samplers and benchmarks repeat exactly for a seed.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `n` rotations drawn uniformly from SO(3) (Shoemake's unit quaternion method).
pub fn random_rotations(n: usize, seed: u64) -> Vec<DMat3> {
    let mut rng = SplitMix64::new(seed);
    (0..n)
        .map(|_| {
            let (u1, u2, u3) = (rng.next_f64(), rng.next_f64(), rng.next_f64());
            let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
            let tau = std::f64::consts::TAU;
            let q = glam::DQuat::from_xyzw(
                a * (tau * u2).sin(),
                a * (tau * u2).cos(),
                b * (tau * u3).sin(),
                b * (tau * u3).cos(),
            );
            DMat3::from_quat(q.normalize())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rotation_fixes_scaled_matrices() {
        let m = DMat3::from_rotation_x(0.3) * 1.013;
        let r = nearest_rotation(&m);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        assert!(geodesic_deg(&r, &DMat3::from_rotation_x(0.3)) < 1e-6);
    }

    #[test]
    fn row_major_and_geodesic() {
        // 90 degrees about z, row-major.
        let p = Pose::from_row_major([0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0], DVec3::ZERO);
        let x = p.apply(DVec3::X);
        assert!((x - DVec3::Y).length() < 1e-12);
        assert!((geodesic_deg(&DMat3::IDENTITY, &p.r) - 90.0).abs() < 1e-9);
        let q = p.inverse().after(&p);
        assert!(geodesic_deg(&q.r, &DMat3::IDENTITY) < 1e-6);
    }
}
