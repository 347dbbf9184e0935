//! Per-pair records and the report built from them: per object and overall, init-only and refined, plain
//! and symmetry-aware; as JSON (the shape `eval-merge` reads back), a table and CSV.

use super::metrics::Stats;
use super::pairs::PairSpec;
pub use crate::protocol::MaskIou;
use crate::solve::agreement::Agreement;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Errors of one stage's estimate, in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StageErrors {
    /// Plain geodesic error (what the paper reports).
    pub plain: f64,
    /// Minimum over the object's symmetries (equal to `plain` for objects without symmetries).
    pub symmetric: f64,
}

/// Seconds spent on one pair.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Seconds {
    /// Loading, crops and mesh.
    pub prepare: f64,
    /// Semantic maps.
    pub features: f64,
    /// Initial search.
    pub init: f64,
    /// Refinement.
    pub refine: f64,
    /// Everything.
    pub total: f64,
}

/// The final translation's error: where the estimate puts the mesh frame's origin against where the
/// ground truth does (zero under the paper protocol, whose translation is the GT's).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TranslationError {
    /// Millimetres.
    pub mm: f64,
    /// Percent of the true distance.
    pub percent: f64,
    /// The estimate's distance over the true distance: under 1 nearer, over 1 farther (reports
    /// written before it was recorded read as zero).
    #[serde(default)]
    pub distance_ratio: f64,
}

/// The angle between where the reference camera and the query's camera see the object from
/// ([`crate::protocol::Pair::view_change_deg`]), in degrees: a 2.5D mesh looks complete only from near
/// its own view, so an estimate whose angle is well under the truth's took a view the mesh renders
/// better for one the photo shows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ViewChange {
    /// The final estimate's.
    pub estimate_deg: f64,
    /// The ground truth's.
    pub truth_deg: f64,
}

/// Median and 10th percentile of the masks' IoU over a group of pairs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MaskIouStats {
    /// Median IoU of the references' masks.
    pub reference_median: f64,
    /// 10th percentile of the references' IoU (nine pairs in ten are better).
    pub reference_p10: f64,
    /// Median IoU of the queries' masks.
    pub query_median: f64,
    /// 10th percentile of the queries' IoU.
    pub query_p10: f64,
    /// Segmentations that found nothing and took the whole box.
    pub box_fallbacks: u32,
}

/// The outcome of one pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairRecord {
    /// Which pair.
    pub pair: PairSpec,
    /// GT rotation angle between the two views.
    pub gt_angle_deg: f64,
    /// Init-only errors.
    pub init: StageErrors,
    /// Errors after refinement (None when refinement did not run).
    pub refined: Option<StageErrors>,
    /// Final loss.
    pub loss: f32,
    /// Final translation error (reports written before it was recorded read as zero).
    #[serde(default)]
    pub translation: TranslationError,
    /// The masks' IoU against the GT, when they were made from boxes.
    #[serde(default)]
    pub mask_iou: Option<MaskIou>,
    /// Where the search's placement puts the GT rotation, against the GT translation: the translation
    /// the right rotation is scored at (None where nothing is placed: a translation given, or no
    /// placement rule).
    #[serde(default)]
    pub truth_placed: Option<TranslationError>,
    /// How far the final estimate's and the truth's cameras look at the mesh from where the reference
    /// saw it (reports written before it was recorded read as None).
    #[serde(default)]
    pub view_change: Option<ViewChange>,
    /// Timings.
    pub seconds: Seconds,
    /// The search's distinct hypotheses, best first: where the right mode ranked, and by how much it
    /// lost (reports written before they were recorded read as empty).
    #[serde(default)]
    pub top: Vec<RankedError>,
}

/// One of the search's hypotheses: its rotation error and its loss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RankedError {
    /// Plain rotation error in degrees.
    pub error_deg: f64,
    /// Loss at full resolution.
    pub loss: f32,
    /// Its render's agreement with the query, group by group (reports written before it was recorded
    /// read as None).
    #[serde(default)]
    pub agreement: Option<Agreement>,
    /// Its translation's error against the GT (reports written before it was recorded read as zero).
    #[serde(default)]
    pub translation: TranslationError,
    /// Its translation against the pair's starting one (reports written before it was recorded read
    /// as zero).
    #[serde(default)]
    pub from_start: StartOffset,
}

/// Where a hypothesis' translation lies against the pair's starting translation (under the product
/// protocol the masks' estimate, under the paper protocol the GT).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StartOffset {
    /// Its distance over the start's.
    pub distance_ratio: f64,
    /// The angle between the two rays, degrees.
    pub ray_angle_deg: f64,
}

/// Stats of a group of records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupStats {
    /// Pairs in the group.
    pub n: usize,
    /// Init-only, plain error.
    pub init: Stats,
    /// Refined, plain error.
    pub refined: Option<Stats>,
    /// Init-only, symmetry-aware error.
    pub init_symmetric: Stats,
    /// Refined, symmetry-aware error.
    pub refined_symmetric: Option<Stats>,
    /// Median final translation error.
    #[serde(default)]
    pub translation_median: TranslationError,
    /// The masks' IoU, when they were made from boxes.
    #[serde(default)]
    pub mask_iou: Option<MaskIouStats>,
}

impl GroupStats {
    fn of(records: &[&PairRecord]) -> Option<Self> {
        let errs = |f: &dyn Fn(&PairRecord) -> Option<f64>| -> Option<Stats> {
            let v: Option<Vec<f64>> = records.iter().map(|r| f(r)).collect();
            Stats::of(&v?)
        };
        Some(Self {
            n: records.len(),
            init: errs(&|r| Some(r.init.plain))?,
            refined: errs(&|r| r.refined.map(|e| e.plain)),
            init_symmetric: errs(&|r| Some(r.init.symmetric))?,
            refined_symmetric: errs(&|r| r.refined.map(|e| e.symmetric)),
            translation_median: TranslationError {
                mm: median(records.iter().map(|r| r.translation.mm)),
                percent: median(records.iter().map(|r| r.translation.percent)),
                distance_ratio: median(records.iter().map(|r| r.translation.distance_ratio)),
            },
            mask_iou: MaskIouStats::of(records),
        })
    }
}

impl MaskIouStats {
    /// None unless every record has box masks.
    fn of(records: &[&PairRecord]) -> Option<Self> {
        let ious: Vec<MaskIou> = records.iter().map(|r| r.mask_iou).collect::<Option<_>>()?;
        let at = |q: f64, f: fn(&MaskIou) -> f64| quantile(ious.iter().map(f), q);
        (!ious.is_empty()).then(|| Self {
            reference_median: at(0.5, |m| m.reference),
            reference_p10: at(0.1, |m| m.reference),
            query_median: at(0.5, |m| m.query),
            query_p10: at(0.1, |m| m.query),
            box_fallbacks: ious.iter().map(|m| m.box_fallbacks).sum(),
        })
    }
}

/// The `q` quantile of some values, linearly interpolated between order statistics (0 for none).
pub fn quantile(values: impl Iterator<Item = f64>, q: f64) -> f64 {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return 0.0;
    }
    let at = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    v[lo] + (at - lo as f64) * (v[hi] - v[lo])
}

/// The median of some values (the mean of the two middle ones for an even count; 0 for none).
pub fn median(values: impl Iterator<Item = f64>) -> f64 {
    quantile(values, 0.5)
}

/// The evaluation report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Everything needed to rerun it.
    pub config: serde_json::Value,
    /// Per object id (numeric order; JSON keys are the ids as strings).
    pub objects: BTreeMap<u32, GroupStats>,
    /// All pairs.
    pub overall: Option<GroupStats>,
    /// Mean seconds per pair by stage.
    pub seconds_per_pair: Seconds,
    /// Objects whose symmetry-aware error differs from the plain one by definition.
    pub symmetric_objects: Vec<u32>,
    /// Every pair's record (what `eval-merge` joins).
    pub pairs: Vec<PairRecord>,
}

impl Report {
    /// Builds the report of `pairs`.
    pub fn new(
        config: serde_json::Value,
        mut pairs: Vec<PairRecord>,
        symmetric_objects: Vec<u32>,
    ) -> Self {
        pairs.sort_by_key(|r| (r.pair.obj, r.pair.reference, r.pair.query));
        let mut by_obj: BTreeMap<u32, Vec<&PairRecord>> = BTreeMap::new();
        for r in &pairs {
            by_obj.entry(r.pair.obj).or_default().push(r);
        }
        let objects = by_obj
            .iter()
            .filter_map(|(o, rs)| Some((*o, GroupStats::of(rs)?)))
            .collect();
        let all: Vec<&PairRecord> = pairs.iter().collect();
        let n = pairs.len().max(1) as f64;
        let mean = |f: fn(&Seconds) -> f64| pairs.iter().map(|r| f(&r.seconds)).sum::<f64>() / n;
        let seconds_per_pair = Seconds {
            prepare: mean(|s| s.prepare),
            features: mean(|s| s.features),
            init: mean(|s| s.init),
            refine: mean(|s| s.refine),
            total: mean(|s| s.total),
        };
        Self {
            config,
            objects,
            overall: GroupStats::of(&all),
            seconds_per_pair,
            symmetric_objects,
            pairs,
        }
    }

    /// Joins shard reports of the same configuration (`shard` may differ).
    pub fn merge(reports: Vec<Report>) -> Result<Self, String> {
        let strip = |c: &serde_json::Value| {
            let mut c = c.clone();
            if let Some(m) = c.as_object_mut() {
                m.remove("shard");
            }
            c
        };
        let first = reports.first().ok_or("nothing to merge")?;
        let config = strip(&first.config);
        if let Some(bad) = reports.iter().position(|r| strip(&r.config) != config) {
            return Err(format!(
                "report {} was made with another configuration than report 1",
                bad + 1
            ));
        }
        let symmetric = first.symmetric_objects.clone();
        let pairs = reports.into_iter().flat_map(|r| r.pairs).collect();
        Ok(Self::new(config, pairs, symmetric))
    }

    /// The table printed after a run.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let row =
            |s: &mut String, name: &str, label: &str, st: &Stats, t: Option<&TranslationError>| {
                let t = t.map_or(String::new(), |t| {
                    format!(" {:>8.1} {:>7.2}", t.mm, t.percent)
                });
                let _ = writeln!(
                    s,
                    "{name:<9} {label:<17} {:>4} {:>8.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2}{t}",
                    st.n, st.mean_err, st.acc["30"], st.acc["15"], st.acc["10"], st.acc["5"]
                );
            };
        let _ = writeln!(
            s,
            "{:<9} {:<17} {:>4} {:>8} {:>7} {:>7} {:>7} {:>7} {:>8} {:>7}",
            "object", "stage", "n", "mean", "@30", "@15", "@10", "@5", "t mm", "t %"
        );
        let groups = self
            .objects
            .iter()
            .map(|(k, g)| (k.to_string(), g))
            .chain(self.overall.iter().map(|g| ("overall".to_string(), g)));
        for (name, g) in groups {
            // The translation is the final pose's: on the last row of the group's two.
            let t = &g.translation_median;
            row(
                &mut s,
                &name,
                "init",
                &g.init,
                g.refined.is_none().then_some(t),
            );
            if let Some(r) = &g.refined {
                row(&mut s, &name, "refined", r, Some(t));
            }
            let symmetric =
                name == "overall" || self.symmetric_objects.iter().any(|o| o.to_string() == name);
            if symmetric && !self.symmetric_objects.is_empty() {
                row(&mut s, &name, "init (sym-aware)", &g.init_symmetric, None);
                if let Some(r) = &g.refined_symmetric {
                    row(&mut s, &name, "refined (sym-aw.)", r, None);
                }
            }
        }
        if let Some(m) = self.overall.as_ref().and_then(|g| g.mask_iou) {
            let _ = writeln!(
                s,
                "mask IoU from boxes: reference median {:.3}, p10 {:.3}; query median {:.3}, p10 {:.3}; \
                 {} segmentations found nothing (or under the floor of the box) and took the whole box",
                m.reference_median, m.reference_p10, m.query_median, m.query_p10, m.box_fallbacks
            );
        }
        let t = &self.seconds_per_pair;
        let _ = writeln!(
            s,
            "seconds per pair: prepare {:.2}, features {:.2}, init {:.2}, refine {:.2}, total {:.2}",
            t.prepare, t.features, t.init, t.refine, t.total
        );
        s
    }

    /// One CSV row per pair.
    pub fn csv(&self) -> String {
        let mut s = String::from(
            "obj,ref,query,gt_angle_deg,init_err,init_err_sym,refined_err,refined_err_sym,loss,translation_mm,translation_pct,ref_mask_iou,query_mask_iou,seconds_total\n",
        );
        for r in &self.pairs {
            let iou = r.mask_iou.map_or((String::new(), String::new()), |m| {
                (format!("{:.4}", m.reference), format!("{:.4}", m.query))
            });
            let refined = r.refined.map_or((String::new(), String::new()), |e| {
                (format!("{:.4}", e.plain), format!("{:.4}", e.symmetric))
            });
            let _ = writeln!(
                s,
                "{},{},{},{:.4},{:.4},{:.4},{},{},{:.6},{:.2},{:.3},{},{},{:.3}",
                r.pair.obj,
                r.pair.reference,
                r.pair.query,
                r.gt_angle_deg,
                r.init.plain,
                r.init.symmetric,
                refined.0,
                refined.1,
                r.loss,
                r.translation.mm,
                r.translation.percent,
                iou.0,
                iou.1,
                r.seconds.total
            );
        }
        s
    }
}
