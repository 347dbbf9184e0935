//! Configuration of the search as data: printed with every result, so a result can be reproduced from its
//! JSON alone.

use super::align::Align;
use super::refine::RefineConfig;
use crate::cpu::msssim::Variant;
use crate::render::Culling;
use serde::{Deserialize, Serialize};

/// Which candidate rotations to score first.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Sampler {
    /// The paper's 4200 candidates (200 sunflower rays, 4200 in-plane hints).
    Paper,
    /// A near-uniform SO(3) grid of `count` rotations.
    Uniform {
        /// Number of rotations.
        count: usize,
    },
}

/// A cheaper first pass: every candidate at a lower resolution with a sparser mesh.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Coarse {
    /// How many times the loss image is halved for this pass (1: 180x240 for 360x480; 5-level MS-SSIM needs
    /// at least 161 px a side, so 360x480 allows one halving).
    pub halvings: u32,
    /// Mesh pixel stride for this pass.
    pub stride: u32,
    /// How many of the best candidates go on to the full resolution.
    pub keep: usize,
}

/// Re-sampling around the best hypotheses with a finer set of rotations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Local {
    /// How many of the best hypotheses get neighbours.
    pub seeds: usize,
    /// Rotation axes per seed (a Fibonacci sphere).
    pub axes: usize,
    /// Largest perturbation angle in degrees; rings at 1/2 and 1 of it.
    pub radius_deg: f64,
}

/// The search configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SearchConfig {
    /// A name for reports ("paper", "fast").
    pub name: String,
    /// Candidate set.
    pub sampler: Sampler,
    /// Optional coarse pass.
    pub coarse: Option<Coarse>,
    /// Optional local re-sampling at full resolution.
    pub local: Option<Local>,
    /// MS-SSIM variant of the loss.
    pub variant: Variant,
    /// Weight of the RGB term: L = w_rgb (1 - MS-SSIM(rgb)) + w_sem (1 - MS-SSIM(sem)).
    pub w_rgb: f32,
    /// Weight of the semantic term (used only when semantic maps are present).
    pub w_sem: f32,
    /// How many hypotheses to report.
    pub top_k: usize,
    /// Back-face rule of the renderer.
    pub culling: Culling,
    /// Gradient refinement after the search (None: init only).
    pub refine: Option<RefineConfig>,
    /// How each candidate's translation is chosen where the translation is an estimate (the product
    /// protocol; the paper protocol's GT translation is never moved).
    #[serde(default)]
    pub align: Align,
    /// How many of the best distinct hypotheses are refined (0 and 1: the best only); the lowest refined
    /// loss wins, or with `pick_w_sem` the one that rule ranks first.
    #[serde(default)]
    pub refine_starts: usize,
    /// The semantic term's weight when the search's distinct hypotheses are ranked for refinement, their
    /// loss groups measured again on the CPU twins (None: the search's own ranking, by the loss).
    #[serde(default)]
    pub pick_w_sem: Option<f32>,
    /// Where the query's mask is given (the user's own, uploaded, or GT in an evaluation and under the
    /// paper protocol) rather than cut from a box, the `pick_w_sem` to use instead ([`Self::for_inputs`]
    /// sets it and clears this). The fast configuration set it to 0 (the colours' pick) in sessions 14-18;
    /// the loss with the photo's term ranks better (BENCHMARKS.md, "The photo under the render").
    #[serde(default)]
    pub pick_given_mask: Option<f32>,
    /// Where set, the search's distinct hypotheses are ranked for refinement (and refined starts
    /// judged) with this weight times (1 - their photo agreement) added to their score: how well each
    /// render's colours correlate with the query as photographed, over the render's own pixels, which
    /// no query mask decides ([`super::photo`]).
    #[serde(default)]
    pub pick_w_photo: Option<f32>,
    /// Where the query's mask is given, refine at least this many starts ([`Self::for_inputs`] applies
    /// it and clears this): from a cut, more starts find no better pose (BENCHMARKS.md, "The photo under
    /// the render").
    #[serde(default)]
    pub given_mask_starts: Option<usize>,
}

/// The fast configuration's `pick_w_photo`.
pub const FAST_PICK_W_PHOTO: f32 = 0.25;

/// How many hypotheses the colours' pick where the mask is given refines, keeping the one it ranks
/// first after refinement (BENCHMARKS.md, "The colours' pick where the mask is given, after
/// refinement").
pub const GIVEN_MASK_REFINE_STARTS: usize = 3;

/// Where the query's mask came from, as far as the search cares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueryMask {
    /// The user's own mask (a file, a drawn or uploaded mask) or the GT mask.
    Given,
    /// Segmented inside a box.
    Segmented,
}

impl SearchConfig {
    /// The paper: 4200 candidates scored at 360x480 with the paper's loss, no coarse stage.
    pub fn paper() -> Self {
        Self {
            name: "paper".into(),
            sampler: Sampler::Paper,
            coarse: None,
            local: None,
            variant: Variant::Paper,
            w_rgb: 1.0,
            w_sem: 1.0,
            top_k: 5,
            culling: Culling::Paper,
            refine: Some(RefineConfig::default()),
            align: Align::None,
            refine_starts: 1,
            pick_w_sem: None,
            pick_given_mask: None,
            pick_w_photo: None,
            given_mask_starts: None,
        }
    }

    /// The product default: a uniform grid of 2000 rotations (median / max 9.8 / 17 degrees from a
    /// random rotation to the nearest) at half resolution on a mesh of every fourth pixel, the best
    /// 96 re-scored at full resolution, then a finer local grid around the best 4 (rings at 3.5 and
    /// 7 degrees). Sized for the search to fit 5 s on a 2-core machine without a GPU (BENCHMARKS.md).
    /// Under the product protocol every candidate is placed on the query mask's box, and the kept ones
    /// are also scored at the masks' translation (BENCHMARKS.md, "No ground truth"). The distinct
    /// hypotheses are ranked by their loss plus [`FAST_PICK_W_PHOTO`] times their disagreement with the
    /// query as photographed; the first is refined, or with a given query mask the best
    /// [`GIVEN_MASK_REFINE_STARTS`], the one that rule ranks first after refinement winning (BENCHMARKS.md,
    /// "The photo under the render").
    pub fn fast() -> Self {
        Self {
            name: "fast".into(),
            sampler: Sampler::Uniform { count: 2000 },
            coarse: Some(Coarse {
                halvings: 1,
                stride: 4,
                keep: 96,
            }),
            local: Some(Local {
                seeds: 4,
                axes: 8,
                radius_deg: 7.0,
            }),
            align: Align::BoxAndFixed,
            given_mask_starts: Some(GIVEN_MASK_REFINE_STARTS),
            pick_w_photo: Some(FAST_PICK_W_PHOTO),
            ..Self::paper()
        }
    }

    /// The configuration as it runs on a pair of `protocol` whose query mask is `query_mask`: the product
    /// protocol refines the translation it estimated from the masks (the paper protocol keeps the GT
    /// translation), and `pick_given_mask` becomes `pick_w_sem` on a pair with a given query mask (any
    /// paper pair, and a product pair whose mask was not cut from a box), whose best
    /// [`GIVEN_MASK_REFINE_STARTS`] hypotheses are then refined, and `given_mask_starts` raises
    /// `refine_starts` there. The rules are spent either way (both fields cleared), so the configuration
    /// a result prints runs the same again on any inputs.
    pub fn for_inputs(
        mut self,
        protocol: crate::protocol::Protocol,
        query_mask: QueryMask,
    ) -> Self {
        let product = protocol == crate::protocol::Protocol::Product;
        if let Some(r) = &mut self.refine {
            r.translation = product;
        }
        let given = query_mask == QueryMask::Given;
        if let Some(w) = self.pick_given_mask.take().filter(|_| given) {
            self.pick_w_sem = Some(w);
            self.refine_starts = self.refine_starts.max(GIVEN_MASK_REFINE_STARTS);
        }
        if let Some(n) = self.given_mask_starts.take().filter(|_| given) {
            self.refine_starts = self.refine_starts.max(n);
        }
        self
    }

    /// A built-in configuration: paper or fast.
    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(Self::paper()),
            "fast" => Some(Self::fast()),
            _ => None,
        }
    }

    /// A configuration from its JSON (the `config` object that `estimate --json` and `eval --json`
    /// write); `source` names it in the error. A configuration comes from files and links that anyone
    /// can write, so its sizes are held to what a run can do.
    pub fn from_json(text: &str, source: &str) -> Result<Self, String> {
        let cfg: Self = serde_json::from_str(text).map_err(|e| {
            format!("{source} is not a search configuration (as `estimate --json` writes under \"config\"): {e}")
        })?;
        cfg.validate()
            .map_err(|e| format!("{source} cannot run: {e}"))?;
        Ok(cfg)
    }

    /// Refuses sizes no run can afford or values that make no search: what is wrong and the bound.
    pub fn validate(&self) -> Result<(), String> {
        let within = |what: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("{what} is {v}; it must be within {lo}..={hi}"))
            }
        };
        if let Sampler::Uniform { count } = self.sampler {
            within("sampler.count", count as f64, 1.0, 100_000.0)?;
        }
        if let Some(c) = &self.coarse {
            within("coarse.halvings", c.halvings.into(), 0.0, 3.0)?;
            within("coarse.stride", c.stride.into(), 1.0, 64.0)?;
            within("coarse.keep", c.keep as f64, 1.0, 10_000.0)?;
        }
        if let Some(l) = &self.local {
            within("local.seeds", l.seeds as f64, 1.0, 100.0)?;
            within("local.axes", l.axes as f64, 1.0, 1_000.0)?;
            within("local.radius_deg", l.radius_deg, 0.0, 180.0)?;
        }
        within("w_rgb", self.w_rgb.into(), 0.0, 1e3)?;
        within("w_sem", self.w_sem.into(), 0.0, 1e3)?;
        within("top_k", self.top_k as f64, 1.0, 100.0)?;
        within("refine_starts", self.refine_starts as f64, 0.0, 32.0)?;
        if let Some(n) = self.given_mask_starts {
            within("given_mask_starts", n as f64, 0.0, 32.0)?;
        }
        for (what, w) in [
            ("pick_w_sem", self.pick_w_sem),
            ("pick_given_mask", self.pick_given_mask),
            ("pick_w_photo", self.pick_w_photo),
        ] {
            if let Some(w) = w {
                within(what, w.into(), 0.0, 1e3)?;
            }
        }
        if let Some(r) = &self.refine {
            within("refine.evaluations", r.evaluations as f64, 1.0, 10_000.0)?;
            for (what, v) in [
                ("refine.lr", r.lr),
                ("refine.translation_lr", r.translation_lr),
            ] {
                within(what, v, 0.0, 10.0)?;
            }
        }
        Ok(())
    }

    /// A built-in configuration by name, or the JSON of one (what the web app passes).
    pub fn from_name_or_json(s: &str) -> Result<Self, String> {
        match Self::by_name(s) {
            Some(c) => Ok(c),
            None if s.trim_start().starts_with('{') => Self::from_json(s, "the configuration"),
            None => Err(format!(
                "unknown config {s:?}: use paper, fast or a configuration's JSON"
            )),
        }
    }

    /// A configuration by name, or read from a JSON file, so that any reported result can be rerun
    /// exactly.
    pub fn named(name: &str) -> Result<Self, String> {
        if let Some(c) = Self::by_name(name) {
            return Ok(c);
        }
        if !name.ends_with(".json") {
            return Err(format!(
                "unknown config {name:?}: use paper, fast or a JSON file (FILE.json)"
            ));
        }
        let text = std::fs::read_to_string(name)
            .map_err(|e| format!("cannot read the config file {name}: {e}"))?;
        Self::from_json(&text, name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_reads_back_from_its_json() {
        let dir = std::env::temp_dir().join(format!("refpose-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("fast.json");
        let fast = SearchConfig::fast();
        let text = serde_json::to_string(&fast).expect("serialises");
        std::fs::write(&path, text).expect("write");
        let path = path.to_string_lossy().into_owned();
        assert_eq!(SearchConfig::named(&path), Ok(fast));
        std::fs::write(&path, "{\"name\": 3}").expect("write");
        let err = SearchConfig::named(&path).expect_err("not a config");
        assert!(err.contains("not a search configuration"), "{err}");
        assert!(SearchConfig::named("quick").is_err());
        let mut huge = SearchConfig::fast();
        huge.sampler = Sampler::Uniform {
            count: 1_000_000_000_000,
        };
        let text = serde_json::to_string(&huge).expect("serialises");
        let err = SearchConfig::from_json(&text, "a link").expect_err("too big");
        assert!(err.contains("sampler.count"), "{err}");
        let mut picky = SearchConfig::fast();
        picky.pick_w_sem = Some(-1.0);
        let text = serde_json::to_string(&picky).expect("serialises");
        let err = SearchConfig::from_json(&text, "a link").expect_err("negative weight");
        assert!(
            err.contains("pick_w_sem is -1; it must be within 0..=1000"),
            "{err}"
        );
        assert!(SearchConfig::paper().validate().is_ok());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_given_query_mask_picks_by_the_colours_where_asked_and_a_cut_one_by_the_loss() {
        use crate::protocol::Protocol;
        let asked = SearchConfig {
            pick_given_mask: Some(0.0),
            refine_starts: 1,
            ..SearchConfig::fast()
        };
        let runs = |p, m| asked.clone().for_inputs(p, m);
        let given = runs(Protocol::Product, QueryMask::Given);
        for cfg in [&given, &runs(Protocol::Paper, QueryMask::Given)] {
            assert_eq!(cfg.pick_w_sem, Some(0.0));
            assert_eq!(cfg.refine_starts, GIVEN_MASK_REFINE_STARTS);
        }
        let cut = runs(Protocol::Product, QueryMask::Segmented);
        assert_eq!(cut.pick_w_sem, None);
        assert_eq!(cut.refine_starts, 1);
        // The configuration a run prints runs the same again, whatever the inputs say then.
        for cfg in [given, cut] {
            assert_eq!(cfg.pick_given_mask, None);
            for m in [QueryMask::Given, QueryMask::Segmented] {
                assert_eq!(cfg.clone().for_inputs(Protocol::Product, m), cfg);
            }
        }
        // The fast configuration picks the same way on any inputs, by the loss and the photo, and
        // refines more starts where the mask is given.
        for (m, starts) in [
            (QueryMask::Given, GIVEN_MASK_REFINE_STARTS),
            (QueryMask::Segmented, 1),
        ] {
            let cfg = SearchConfig::fast().for_inputs(Protocol::Product, m);
            assert_eq!(cfg.pick_w_sem, None);
            assert_eq!(cfg.pick_w_photo, Some(FAST_PICK_W_PHOTO));
            assert_eq!((cfg.refine_starts, cfg.given_mask_starts), (starts, None));
        }
        // An explicit pick in a user's configuration is left as it is.
        let mine = SearchConfig {
            pick_w_sem: Some(0.5),
            ..SearchConfig::fast()
        };
        assert_eq!(
            mine.for_inputs(Protocol::Product, QueryMask::Given)
                .pick_w_sem,
            Some(0.5)
        );
    }
}
