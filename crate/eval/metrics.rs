//! Rotation error and the accuracy summary (DESIGN.md §2): geodesic angle, mean, Acc@30/15/10/5 with a
//! strict `<`, and the symmetry-aware error (minimum over the object's discrete symmetries).

use crate::capture::CaptureError;
use crate::geometry::geodesic_deg;
use crate::geometry::rotation::nearest_rotation;
use glam::DMat3;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Accuracy thresholds in degrees.
pub const THRESHOLDS: [u32; 4] = [30, 15, 10, 5];

/// Mean error and accuracies (percent) of a set of errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Number of pairs.
    pub n: usize,
    /// Mean error in degrees.
    pub mean_err: f64,
    /// Percent of pairs with error < threshold, keyed by the threshold ("30", "15", "10", "5").
    pub acc: BTreeMap<String, f64>,
}

impl Stats {
    /// Summary of `errors` (degrees); None for an empty set.
    pub fn of(errors: &[f64]) -> Option<Self> {
        if errors.is_empty() {
            return None;
        }
        let n = errors.len();
        let acc = THRESHOLDS
            .iter()
            .map(|&t| {
                let hits = errors.iter().filter(|&&e| e < t as f64).count();
                (t.to_string(), 100.0 * hits as f64 / n as f64)
            })
            .collect();
        Some(Self {
            n,
            mean_err: errors.iter().sum::<f64>() / n as f64,
            acc,
        })
    }
}

/// A translation's error against the truth: metres and percent of the true distance.
pub fn translation_error(estimate: glam::DVec3, truth: glam::DVec3) -> (f64, f64) {
    let e = (estimate - truth).length();
    (e, 100.0 * e / truth.length().max(1e-12))
}

/// Discrete symmetries of each object (rotations of the model frame), from BOP's `models_info.json`.
#[derive(Debug, Clone, Default)]
pub struct Symmetries(BTreeMap<u32, Vec<DMat3>>);

impl Symmetries {
    /// Reads `symmetries_discrete` (row-major 4x4, translation ignored) of every object in the file.
    pub fn read(path: &Path) -> Result<Self, CaptureError> {
        let err = |what: String| CaptureError::Json {
            path: path.display().to_string(),
            what,
        };
        let bytes = crate::capture::decode::read_file(path)?;
        let v: serde_json::Value =
            serde_json::from_slice(&bytes).map_err(|e| err(e.to_string()))?;
        let objects = v
            .as_object()
            .ok_or_else(|| err("expected an object keyed by object id".into()))?;
        let mut out = BTreeMap::new();
        for (id, info) in objects {
            let id: u32 = id
                .parse()
                .map_err(|_| err(format!("object key {id:?} is not a number")))?;
            let Some(list) = info.get("symmetries_discrete").and_then(|s| s.as_array()) else {
                continue;
            };
            let mut rots = Vec::new();
            for (i, m) in list.iter().enumerate() {
                let nums: Vec<f64> = m
                    .as_array()
                    .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
                    .unwrap_or_default();
                if nums.len() != 16 {
                    return Err(err(format!(
                        "{id}.symmetries_discrete[{i}] must hold 16 numbers"
                    )));
                }
                let r = DMat3::from_cols_array(&[
                    nums[0], nums[4], nums[8], nums[1], nums[5], nums[9], nums[2], nums[6],
                    nums[10],
                ]);
                rots.push(nearest_rotation(&r));
            }
            out.insert(id, rots);
        }
        Ok(Self(out))
    }

    /// Whether the object has discrete symmetries.
    pub fn has(&self, obj: u32) -> bool {
        self.0.get(&obj).is_some_and(|s| !s.is_empty())
    }

    /// Minimum error of `estimate` against every pose equivalent to `gt` (gt * S for S in {I} u symmetries).
    pub fn error_deg(&self, obj: u32, estimate: &DMat3, gt: &DMat3) -> f64 {
        let plain = geodesic_deg(estimate, gt);
        self.0
            .get(&obj)
            .into_iter()
            .flatten()
            .map(|s| geodesic_deg(estimate, &(*gt * *s)))
            .fold(plain, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accuracy_is_strict() {
        let s = Stats::of(&[5.0, 4.9, 29.0, 40.0]).expect("stats");
        assert_eq!(s.acc["5"], 25.0);
        assert_eq!(s.acc["30"], 75.0);
        assert!((s.mean_err - 19.725).abs() < 1e-12);
        assert!(Stats::of(&[]).is_none());
    }

    #[test]
    fn symmetric_error_takes_the_closest_equivalent() {
        let flip = DMat3::from_rotation_z(std::f64::consts::PI);
        let sym = Symmetries([(10, vec![flip])].into_iter().collect());
        let gt = DMat3::from_rotation_x(0.5);
        let est = gt * flip;
        assert!(sym.error_deg(10, &est, &gt) < 1e-9);
        assert!((sym.error_deg(1, &est, &gt) - 180.0).abs() < 1e-6);
    }
}
