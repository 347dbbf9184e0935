//! Refinement (DESIGN.md §1 step 8): gradient descent on the loss through the renderer. Adam on a unit
//! quaternion (w, x, y, z), renormalised after every step, with ReduceLROnPlateau; optionally the translation
//! too. Returns the lowest-loss pose seen, so it is never worse than its start.

use super::progress::{Progress, Report};
use crate::cpu::raster_backward::PoseGradient;
use crate::geometry::Pose;
use crate::Error;
use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// Refinement settings; the defaults are the paper's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RefineConfig {
    /// Loss evaluations (each but the last followed by a step).
    pub evaluations: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Adam beta1.
    pub beta1: f64,
    /// Adam beta2.
    pub beta2: f64,
    /// Adam epsilon.
    pub eps: f64,
    /// Plateau: multiply the learning rate by this.
    pub factor: f64,
    /// Plateau: evaluations without relative improvement before reducing.
    pub patience: usize,
    /// Plateau: evaluations to wait after a reduction.
    pub cooldown: usize,
    /// Plateau: relative improvement that counts.
    pub threshold: f64,
    /// Plateau: lower bound of the learning rate.
    pub min_lr: f64,
    /// Refine the translation as well (product mode; the paper protocol uses the GT translation).
    pub translation: bool,
    /// Adam learning rate of the translation (metres). Smaller than the rotation's: 1 cm at 1 m moves
    /// the object by about ten pixels of the loss image.
    #[serde(default = "default_translation_lr")]
    pub translation_lr: f64,
}

fn default_translation_lr() -> f64 {
    0.002
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            evaluations: 31,
            lr: 0.01,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            factor: 0.5,
            patience: 6,
            cooldown: 6,
            threshold: 1e-4,
            min_lr: 1e-3,
            translation: false,
            translation_lr: default_translation_lr(),
        }
    }
}

/// Gives the loss and its gradient with respect to R and t at a pose.
#[allow(async_fn_in_trait)] // used on one thread (the browser has only one)
pub trait GradientScorer {
    /// Loss and dL/dR (unconstrained, row-major), dL/dt.
    async fn loss_and_gradient(&mut self, pose: &Pose) -> Result<(f32, PoseGradient), Error>;
}

/// (w, x, y, z) of a rotation.
pub fn quaternion_of(r: &DMat3) -> [f64; 4] {
    let q = DQuat::from_mat3(r).normalize();
    [q.w, q.x, q.y, q.z]
}

/// The rotation of q / |q|.
pub fn rotation_of(q: [f64; 4]) -> DMat3 {
    DMat3::from_quat(DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize())
}

/// dR/dq_i of the homogeneous form R(q) (rows), at q.
fn d_rotation(q: [f64; 4]) -> [[[f64; 3]; 3]; 4] {
    let [w, x, y, z] = q;
    let m = |a: [[f64; 3]; 3]| a.map(|r| r.map(|v| 2.0 * v));
    [
        m([[w, -z, y], [z, w, -x], [-y, x, w]]),
        m([[x, y, z], [y, -x, -w], [z, w, -x]]),
        m([[-y, x, w], [x, y, z], [-w, z, -y]]),
        m([[-z, -w, x], [w, -z, y], [x, y, z]]),
    ]
}

/// dL/dq of L(R(q / |q|)) at a unit q: the chain through R, projected on the sphere's tangent (the loss
/// does not change along q).
pub fn quaternion_gradient(q: [f64; 4], d_r: &[[f64; 3]; 3]) -> [f64; 4] {
    let dr = d_rotation(q);
    let mut g = [0.0; 4];
    for i in 0..4 {
        for a in 0..3 {
            for b in 0..3 {
                g[i] += d_r[a][b] * dr[i][a][b];
            }
        }
    }
    let radial: f64 = (0..4).map(|i| g[i] * q[i]).sum();
    [0, 1, 2, 3].map(|i| g[i] - radial * q[i])
}

/// Adam state for a parameter vector.
#[derive(Debug, Clone)]
struct Adam {
    m: Vec<f64>,
    v: Vec<f64>,
    step: i32,
}

impl Adam {
    fn new(n: usize) -> Self {
        Self {
            m: vec![0.0; n],
            v: vec![0.0; n],
            step: 0,
        }
    }

    fn update(&mut self, params: &mut [f64], grad: &[f64], lr: f64, cfg: &RefineConfig) {
        self.step += 1;
        let (bc1, bc2) = (
            1.0 - cfg.beta1.powi(self.step),
            1.0 - cfg.beta2.powi(self.step),
        );
        for i in 0..params.len() {
            self.m[i] = cfg.beta1 * self.m[i] + (1.0 - cfg.beta1) * grad[i];
            self.v[i] = cfg.beta2 * self.v[i] + (1.0 - cfg.beta2) * grad[i] * grad[i];
            params[i] -= lr * (self.m[i] / bc1) / ((self.v[i] / bc2).sqrt() + cfg.eps);
        }
    }
}

/// ReduceLROnPlateau (mode min, relative threshold), as PyTorch defines it.
#[derive(Debug, Clone)]
pub struct Plateau {
    best: f64,
    bad: usize,
    cooldown_left: usize,
    /// The current learning rate.
    pub lr: f64,
}

impl Plateau {
    /// Starts at the configured learning rate.
    pub fn new(cfg: &RefineConfig) -> Self {
        Self {
            best: f64::INFINITY,
            bad: 0,
            cooldown_left: 0,
            lr: cfg.lr,
        }
    }

    /// Records a loss and reduces the learning rate after `patience` evaluations without improvement.
    pub fn step(&mut self, loss: f64, cfg: &RefineConfig) {
        if loss < self.best * (1.0 - cfg.threshold) {
            self.best = loss;
            self.bad = 0;
        } else {
            self.bad += 1;
        }
        if self.cooldown_left > 0 {
            self.cooldown_left -= 1;
            self.bad = 0;
        }
        if self.bad > cfg.patience {
            let reduced = (self.lr * cfg.factor).max(cfg.min_lr);
            if self.lr - reduced > 1e-8 {
                self.lr = reduced;
            }
            self.cooldown_left = cfg.cooldown;
            self.bad = 0;
        }
    }
}

/// One evaluation of the refinement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RefineStep {
    /// Loss at this pose.
    pub loss: f32,
    /// Learning rate used for the step after it.
    pub lr: f64,
}

/// What refinement returns.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Refined {
    /// The lowest-loss pose seen.
    pub pose: Pose,
    /// Its loss.
    pub loss: f32,
    /// Every evaluation, in order.
    pub history: Vec<RefineStep>,
}

/// Refines `start` by Adam on the loss of `scorer`; `report` hears of every evaluation.
pub async fn refine<S: GradientScorer>(
    scorer: &mut S,
    start: &Pose,
    cfg: &RefineConfig,
    report: Report<'_>,
) -> Result<Refined, Error> {
    let mut q = quaternion_of(&start.r);
    let mut t = start.t.to_array();
    let mut adam_q = Adam::new(4);
    let mut adam_t = Adam::new(3);
    let mut plateau = Plateau::new(cfg);
    let mut best: Option<(f32, Pose)> = None;
    let mut history = Vec::with_capacity(cfg.evaluations);
    for i in 0..cfg.evaluations {
        let pose = Pose {
            r: rotation_of(q),
            t: DVec3::from(t),
        };
        let (loss, grad) = scorer.loss_and_gradient(&pose).await?;
        report(Progress::Refined {
            start: 1,
            starts: 1,
            step: i + 1,
            steps: cfg.evaluations,
            loss,
        });
        if best.is_none_or(|(b, _)| loss < b) {
            best = Some((loss, pose));
        }
        history.push(RefineStep {
            loss,
            lr: plateau.lr,
        });
        if i + 1 == cfg.evaluations {
            break;
        }
        let g_q = quaternion_gradient(q, &grad.d_r);
        adam_q.update(&mut q, &g_q, plateau.lr, cfg);
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        q = q.map(|v| v / norm);
        if cfg.translation {
            let lr = plateau.lr * cfg.translation_lr / cfg.lr;
            adam_t.update(&mut t, &grad.d_t, lr, cfg);
        }
        plateau.step(loss as f64, cfg);
    }
    let (loss, pose) =
        best.ok_or_else(|| Error::Config("refinement needs at least one evaluation".into()))?;
    Ok(Refined {
        pose,
        loss,
        history,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_round_trip_and_tangent_gradient() {
        let r = DMat3::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 1.1);
        let q = quaternion_of(&r);
        assert!(crate::geometry::geodesic_deg(&rotation_of(q), &r) < 1e-6);
        let g = quaternion_gradient(q, &[[0.3, -1.0, 0.2], [0.5, 0.1, 0.0], [-0.2, 0.7, 0.4]]);
        let radial: f64 = (0..4).map(|i| g[i] * q[i]).sum();
        assert!(radial.abs() < 1e-12);
    }

    #[test]
    fn plateau_reduces_after_patience_then_cools_down() {
        let cfg = RefineConfig::default();
        let mut p = Plateau::new(&cfg);
        p.step(1.0, &cfg);
        for _ in 0..6 {
            p.step(1.0, &cfg);
        }
        assert_eq!(p.lr, 0.01);
        p.step(1.0, &cfg);
        assert_eq!(p.lr, 0.005);
        // 6 evaluations of cooldown, then 7 bad ones (more than the patience of 6).
        for _ in 0..12 {
            p.step(1.0, &cfg);
        }
        assert_eq!(p.lr, 0.005, "cooldown 6 then patience 6");
        p.step(1.0, &cfg);
        assert_eq!(p.lr, 0.0025);
    }
}
