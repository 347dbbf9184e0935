//! GrabCut (Rother, Kolmogorov, Blake, SIGGRAPH 2004) on a grid of colours: a foreground and a background
//! Gaussian mixture, data costs -ln p(colour) on the terminal links (plus an optional foreground prior),
//! contrast-sensitive smoothness `gamma / dist * exp(-beta |z_p - z_q|^2)` on the 8-neighbour links with
//! `beta = 1 / (2 <|z_p - z_q|^2>)`, and a few rounds of: give each pixel its most likely component, re-fit
//! the mixtures, cut. Only the probable labels change; the definite ones are hard constraints.

use super::gmm::{Colour, Gmm};
use super::maxflow::Graph;
use super::SegmentError;
use serde::{Deserialize, Serialize};

/// What is known of a grid pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Label {
    /// Definitely background (outside the box, an exclude stroke).
    Bg,
    /// Probably background: the cut may change it.
    ProbBg,
    /// Probably foreground: the cut may change it.
    ProbFg,
    /// Definitely foreground (an include stroke, the core of a depth mask).
    Fg,
}

impl Label {
    /// Whether the pixel currently counts as foreground.
    pub fn is_fg(self) -> bool {
        matches!(self, Label::ProbFg | Label::Fg)
    }

    fn is_hard(self) -> bool {
        matches!(self, Label::Bg | Label::Fg)
    }
}

/// GrabCut's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GrabCutOptions {
    /// Gaussians per colour model.
    pub components: usize,
    /// Weight of the smoothness term. The paper's 50 cuts most of LM-O's small objects in clutter to
    /// nothing (the boundary's cost grows with its length, the colour evidence with the area); 10 does
    /// best there.
    pub gamma: f64,
    /// Rounds of component assignment, re-fit and cut (fewer when the cut settles).
    pub iterations: usize,
    /// Added to each covariance's diagonal (squared 8-bit levels).
    pub covariance_floor: f64,
    /// Weight of the foreground prior's -ln p terms against the colour terms.
    pub prior_weight: f64,
}

impl Default for GrabCutOptions {
    fn default() -> Self {
        Self {
            components: 5,
            gamma: 10.0,
            iterations: 5,
            covariance_floor: 1.0,
            prior_weight: 1.0,
        }
    }
}

/// The 8-neighbourhood as four forward offsets (dx, dy), each link counted once.
const FORWARD: [(i64, i64); 4] = [(1, 0), (0, 1), (1, 1), (-1, 1)];

/// The smoothness weights of every forward link of a `w` x `h` grid for gamma = 1: (p, q, weight).
fn smoothness(w: usize, h: usize, px: &[Colour]) -> Vec<(u32, u32, f64)> {
    let d2 =
        |a: &Colour, b: &Colour| -> f64 { (0..3).map(|c| ((a[c] - b[c]) as f64).powi(2)).sum() };
    let mut links = Vec::with_capacity(4 * w * h);
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            for (dx, dy) in FORWARD {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let (p, q) = ((y * w as i64 + x) as usize, (ny * w as i64 + nx) as usize);
                links.push((p as u32, q as u32, d2(&px[p], &px[q])));
            }
        }
    }
    let mean = links.iter().map(|l| l.2).sum::<f64>() / links.len().max(1) as f64;
    let beta = if mean > 0.0 { 1.0 / (2.0 * mean) } else { 0.0 };
    for l in &mut links {
        let (p, q) = (l.0 as usize, l.1 as usize);
        let dist = if p / w == q / w || p % w == q % w {
            1.0
        } else {
            std::f64::consts::SQRT_2
        };
        l.2 = (-beta * l.2).exp() / dist;
    }
    links
}

/// Fits the mixture of one side: seeded by k-means in the first round (`previous` None), re-fitted to
/// the pixels of its components after.
fn fit_side(
    px: &[Colour],
    labels: &[Label],
    fg: bool,
    previous: Option<&Gmm>,
    o: &GrabCutOptions,
) -> Option<Gmm> {
    let samples: Vec<Colour> = px
        .iter()
        .zip(labels)
        .filter(|(_, l)| l.is_fg() == fg)
        .map(|(c, _)| *c)
        .collect();
    match previous {
        None => Gmm::seeded(&samples, o.components, o.covariance_floor),
        Some(g) => {
            let comp: Vec<usize> = samples.iter().map(|c| g.most_likely(c)).collect();
            Gmm::fit(&samples, &comp, g.len(), o.covariance_floor)
        }
    }
}

/// Runs GrabCut on a `w` x `h` grid of colours, updating the probable labels in place. `prior`, where
/// given, is each pixel's foreground probability in [0, 1].
pub fn grabcut(
    w: usize,
    h: usize,
    px: &[Colour],
    labels: &mut [Label],
    prior: Option<&[f32]>,
    o: &GrabCutOptions,
) -> Result<(), SegmentError> {
    let links = smoothness(w, h, px);
    // More than any pixel's smoothness links can add up to: a hard label never flips.
    let hard = 9.0 * o.gamma + 1.0;
    let mut models: Option<(Gmm, Gmm)> = None;
    for _ in 0..o.iterations {
        let fg = fit_side(px, labels, true, models.as_ref().map(|m| &m.0), o);
        let bg = fit_side(px, labels, false, models.as_ref().map(|m| &m.1), o);
        let (Some(fg), Some(bg)) = (fg, bg) else {
            return Err(SegmentError::Empty(
                "nothing is left as object or as background to learn its colours from: draw the box \
                 around the object with some background outside it, or remove conflicting strokes"
                    .into(),
            ));
        };
        let mut g = Graph::new(w * h, links.len());
        for (i, (l, c)) in labels.iter().zip(px).enumerate() {
            let (to_fg, to_bg) = match l {
                Label::Fg => (hard, 0.0),
                Label::Bg => (0.0, hard),
                _ => {
                    // Source capacity = the cost of ending on the sink (background) side, and back.
                    let (mut cost_fg, mut cost_bg) = (fg.cost(c), bg.cost(c));
                    if let Some(p) = prior {
                        let p = p[i].clamp(1e-3, 1.0 - 1e-3) as f64;
                        cost_fg -= o.prior_weight * p.ln();
                        cost_bg -= o.prior_weight * (1.0 - p).ln();
                    }
                    (cost_bg, cost_fg)
                }
            };
            g.add_terminal(i, to_fg, to_bg);
        }
        for &(p, q, wt) in &links {
            g.add_edge(p as usize, q as usize, o.gamma * wt, o.gamma * wt);
        }
        g.maxflow();
        let mut changed = 0usize;
        for (i, l) in labels.iter_mut().enumerate() {
            if l.is_hard() {
                continue;
            }
            let new = if g.is_source(i) {
                Label::ProbFg
            } else {
                Label::ProbBg
            };
            changed += usize::from(new != *l);
            *l = new;
        }
        models = Some((fg, bg));
        // Stop when the cut is stable, or when it left one side empty (the caller says so).
        let any_fg = labels.iter().any(|l| l.is_fg());
        if changed == 0 || !any_fg || labels.iter().all(|l| l.is_fg()) {
            break;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rotation::SplitMix64;

    #[test]
    fn a_red_disc_on_a_textured_green_ground_is_cut_out() {
        let (w, h) = (40usize, 30usize);
        let mut rng = SplitMix64::new(5);
        let inside =
            |x: usize, y: usize| (x as f64 - 20.0).powi(2) + (y as f64 - 15.0).powi(2) < 64.0;
        let px: Vec<Colour> = (0..w * h)
            .map(|p| {
                let n = (rng.next_f64() as f32 - 0.5) * 30.0;
                if inside(p % w, p / w) {
                    [200.0 + n, 40.0 + n, 40.0]
                } else if (p % w / 4 + p / w / 4) % 2 == 0 {
                    [40.0 + n, 160.0, 60.0 + n]
                } else {
                    [90.0, 110.0 + n, 90.0]
                }
            })
            .collect();
        let mut labels: Vec<Label> = (0..w * h)
            .map(|p| {
                let (x, y) = (p % w, p / w);
                if (8..33).contains(&x) && (3..28).contains(&y) {
                    Label::ProbFg
                } else {
                    Label::Bg
                }
            })
            .collect();
        grabcut(w, h, &px, &mut labels, None, &GrabCutOptions::default()).expect("runs");
        let wrong = (0..w * h)
            .filter(|&p| labels[p].is_fg() != inside(p % w, p / w))
            .count();
        assert!(wrong <= 4, "{wrong} pixels wrong");
    }
}
