//! Which pairs to evaluate: the paper's list, the paper's generator, or a file in the same format.

use crate::capture::bop::BopScene;
use crate::capture::CaptureError;
use crate::geometry::geodesic_deg;
use crate::geometry::rotation::SplitMix64;
use glam::DMat3;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// One reference/query pair of one object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PairSpec {
    /// Object id.
    pub obj: u32,
    /// Reference image id.
    #[serde(rename = "ref")]
    pub reference: u32,
    /// Query image id.
    pub query: u32,
}

#[derive(Deserialize)]
struct PairEntry {
    #[serde(rename = "ref")]
    reference: u32,
    query: u32,
}

#[derive(Deserialize)]
struct PairsFile {
    pairs: BTreeMap<String, Vec<PairEntry>>,
}

/// Reads pairs in the format of `paper_pairs.json`: `{"pairs": {"OBJ": [{"ref": I, "query": J}, ...]}}`.
pub fn read_pairs_file(path: &Path) -> Result<Vec<PairSpec>, CaptureError> {
    let bytes = crate::capture::decode::read_file(path)?;
    let file: PairsFile = serde_json::from_slice(&bytes).map_err(|e| CaptureError::Json {
        path: path.display().to_string(),
        what: format!("expected {{\"pairs\": {{\"OBJ\": [{{\"ref\": I, \"query\": J}}]}}}}: {e}"),
    })?;
    let mut out = Vec::new();
    for (obj, list) in file.pairs {
        let obj: u32 = obj.parse().map_err(|_| CaptureError::Json {
            path: path.display().to_string(),
            what: format!("object key {obj:?} is not a number"),
        })?;
        out.extend(list.iter().map(|p| PairSpec {
            obj,
            reference: p.reference,
            query: p.query,
        }));
    }
    Ok(out)
}

/// R with its in-plane part removed: R = Rz(a) Rx(b) Rz(c) (ZXZ Euler angles) with a set to 0.
pub fn without_in_plane(r: &DMat3) -> DMat3 {
    let m = |i: usize, j: usize| r.col(j)[i];
    let b = m(2, 2).clamp(-1.0, 1.0).acos();
    let c = m(2, 0).atan2(m(2, 1));
    DMat3::from_rotation_x(b) * DMat3::from_rotation_z(c)
}

/// The largest angle (after removing in-plane rotation) of a generated pair, in degrees.
pub const GENERATOR_MAX_ANGLE_DEG: f64 = 90.0;

/// The paper's generator: all ordered pairs i != j of an object's instances whose rotations differ by less
/// than 90 degrees once the in-plane rotation is removed, shuffled with `seed`, the first `limit` per object.
pub fn generate(
    scene: &BopScene,
    objects: &[u32],
    limit: usize,
    seed: u64,
) -> Result<Vec<PairSpec>, CaptureError> {
    let mut out = Vec::new();
    for &obj in objects {
        let mut views = Vec::new();
        for imid in scene.image_ids() {
            if let Ok((_, pose)) = scene.instance(imid, obj) {
                views.push((imid, without_in_plane(&pose.r)));
            }
        }
        let mut pairs = Vec::new();
        for (i, (ri, a)) in views.iter().enumerate() {
            for (j, (rj, b)) in views.iter().enumerate() {
                if i != j && geodesic_deg(a, b) < GENERATOR_MAX_ANGLE_DEG {
                    pairs.push(PairSpec {
                        obj,
                        reference: *ri,
                        query: *rj,
                    });
                }
            }
        }
        // Fisher-Yates with the project's deterministic generator.
        let mut rng = SplitMix64::new(seed ^ u64::from(obj));
        for i in (1..pairs.len()).rev() {
            let j = (rng.next_u64() % (i as u64 + 1)) as usize;
            pairs.swap(i, j);
        }
        out.extend(pairs.into_iter().take(limit));
    }
    Ok(out)
}

/// Shard `index` of `count` (round-robin, so each shard gets every object).
pub fn shard(pairs: Vec<PairSpec>, index: usize, count: usize) -> Vec<PairSpec> {
    pairs
        .into_iter()
        .enumerate()
        .filter(|(i, _)| i % count == index)
        .map(|(_, p)| p)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_plane_rotation_is_removed() {
        let r = DMat3::from_rotation_z(0.7)
            * DMat3::from_rotation_x(0.4)
            * DMat3::from_rotation_z(-1.1);
        let want = DMat3::from_rotation_x(0.4) * DMat3::from_rotation_z(-1.1);
        assert!(geodesic_deg(&without_in_plane(&r), &want) < 1e-9);
        // A pure in-plane difference vanishes.
        let a = DMat3::from_rotation_z(1.0) * r;
        assert!(geodesic_deg(&without_in_plane(&a), &without_in_plane(&r)) < 1e-9);
    }

    #[test]
    fn shards_partition() {
        let pairs: Vec<PairSpec> = (0..10)
            .map(|i| PairSpec {
                obj: 1,
                reference: i,
                query: i + 1,
            })
            .collect();
        let mut all: Vec<PairSpec> = (0..3).flat_map(|k| shard(pairs.clone(), k, 3)).collect();
        all.sort_by_key(|p| p.reference);
        assert_eq!(all, pairs);
    }
}
