//! Gaussian mixture colour models with full covariances, as GrabCut fits them: k-means seeds the
//! components, then each pixel is given to its most likely component and each component is re-fitted to
//! its pixels.

use crate::geometry::rotation::SplitMix64;

/// A colour (any three channels; GrabCut uses RGB in 0..255).
pub type Colour = [f32; 3];

/// One weighted Gaussian: `weight * N(x; mean, cov)`, kept as the mean, the inverse of the covariance's
/// Cholesky factor and a constant.
#[derive(Debug, Clone)]
struct Component<const D: usize> {
    mean: [f64; D],
    /// L^-1 where cov = L L^T (lower triangular).
    inv_l: [[f64; D]; D],
    /// ln(weight) - ln((2 pi)^(D/2) sqrt(det cov)).
    log_scale: f64,
}

impl<const D: usize> Component<D> {
    /// ln(weight * N(x)).
    fn log_density(&self, x: &[f32; D]) -> f64 {
        let mut d = [0.0; D];
        for i in 0..D {
            d[i] = x[i] as f64 - self.mean[i];
        }
        // |L^-1 d|^2 = d^T cov^-1 d.
        let mut q = 0.0;
        for (i, row) in self.inv_l.iter().enumerate() {
            let y: f64 = (0..=i).map(|j| row[j] * d[j]).sum();
            q += y * y;
        }
        self.log_scale - 0.5 * q
    }
}

/// A mixture of up to `k` Gaussians in `D` dimensions (colours, or colours and position) fitted to one
/// set of samples.
#[derive(Debug, Clone)]
pub struct Gmm<const D: usize = 3> {
    components: Vec<Component<D>>,
}

/// Sums of one component's samples: count, sum, sum of outer products.
#[derive(Debug, Clone, Copy)]
struct Moments<const D: usize> {
    n: f64,
    s: [f64; D],
    ss: [[f64; D]; D],
}

impl<const D: usize> Moments<D> {
    fn new() -> Self {
        Self {
            n: 0.0,
            s: [0.0; D],
            ss: [[0.0; D]; D],
        }
    }

    fn add(&mut self, x: &[f32; D]) {
        self.n += 1.0;
        for (r, &xr) in x.iter().enumerate() {
            self.s[r] += xr as f64;
            for (c, &xc) in x.iter().enumerate().take(r + 1) {
                self.ss[r][c] += xr as f64 * xc as f64;
            }
        }
    }
}

/// The Cholesky factor L of a symmetric positive definite matrix (lower triangle read), or `None`.
fn cholesky<const D: usize>(m: &[[f64; D]; D]) -> Option<[[f64; D]; D]> {
    let mut l = [[0.0; D]; D];
    for i in 0..D {
        for j in 0..=i {
            let s: f64 = m[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if s <= 0.0 {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    Some(l)
}

/// The inverse of a lower triangular matrix with a positive diagonal.
#[allow(clippy::needless_range_loop)] // matrix indices, as the formula reads
fn invert_lower<const D: usize>(l: &[[f64; D]; D]) -> [[f64; D]; D] {
    let mut inv = [[0.0; D]; D];
    for i in 0..D {
        inv[i][i] = 1.0 / l[i][i];
        for j in 0..i {
            let s: f64 = (j..i).map(|k| l[i][k] * inv[k][j]).sum();
            inv[i][j] = -s / l[i][i];
        }
    }
    inv
}

impl<const D: usize> Gmm<D> {
    /// Fits one component per distinct label in `labels` (values `0..k`) to `samples`; `floor` is added to
    /// each covariance's diagonal (units squared), so a flat patch does not give a singular model.
    /// Returns `None` when there are no samples.
    pub fn fit(samples: &[[f32; D]], labels: &[usize], k: usize, floor: f64) -> Option<Self> {
        let mut m = vec![Moments::<D>::new(); k];
        for (x, &l) in samples.iter().zip(labels) {
            m[l].add(x);
        }
        let total = samples.len() as f64;
        let mut components = Vec::with_capacity(k);
        for c in m.iter().filter(|c| c.n > 0.0) {
            let mean = c.s.map(|v| v / c.n);
            let mut cov = [[0.0; D]; D];
            for r in 0..D {
                for col in 0..=r {
                    cov[r][col] = c.ss[r][col] / c.n - mean[r] * mean[col];
                }
                cov[r][r] += floor.max(1e-6);
            }
            let Some(l) = cholesky(&cov) else {
                continue;
            };
            let log_det: f64 = (0..D).map(|i| 2.0 * l[i][i].ln()).sum();
            components.push(Component {
                mean,
                inv_l: invert_lower(&l),
                log_scale: (c.n / total).ln()
                    - 0.5 * D as f64 * (2.0 * std::f64::consts::PI).ln()
                    - 0.5 * log_det,
            });
        }
        (!components.is_empty()).then_some(Self { components })
    }

    /// Fits a mixture of `k` components seeded by k-means (k-means++ seeds from a fixed seed, then a few
    /// Lloyd steps), or `None` when there are no samples.
    pub fn seeded(samples: &[[f32; D]], k: usize, floor: f64) -> Option<Self> {
        let labels = kmeans(samples, k, 8);
        Self::fit(samples, &labels, k, floor)
    }

    /// The index of the component most likely to have drawn `x`.
    pub fn most_likely(&self, x: &[f32; D]) -> usize {
        let mut best = (0, f64::NEG_INFINITY);
        for (i, c) in self.components.iter().enumerate() {
            let l = c.log_density(x);
            if l > best.1 {
                best = (i, l);
            }
        }
        best.0
    }

    /// Number of components.
    pub fn len(&self) -> usize {
        self.components.len()
    }

    /// Whether the mixture has no components (never true for a fitted one).
    pub fn is_empty(&self) -> bool {
        self.components.is_empty()
    }

    /// -ln p(x), the data cost of giving `x` to this model.
    pub fn cost(&self, x: &[f32; D]) -> f64 {
        let best = self
            .components
            .iter()
            .map(|c| c.log_density(x))
            .fold(f64::NEG_INFINITY, f64::max);
        let sum: f64 = self
            .components
            .iter()
            .map(|c| (c.log_density(x) - best).exp())
            .sum();
        -(best + sum.ln())
    }
}

fn dist2<const D: usize>(a: &[f32; D], b: &[f64; D]) -> f64 {
    (0..D).map(|i| (a[i] as f64 - b[i]).powi(2)).sum()
}

/// k-means labels of `samples` in `0..k` (fewer distinct labels when there are fewer distinct colours).
pub fn kmeans<const D: usize>(samples: &[[f32; D]], k: usize, steps: usize) -> Vec<usize> {
    let n = samples.len();
    if n == 0 || k <= 1 {
        return vec![0; n];
    }
    let to64 = |x: &[f32; D]| x.map(|v| v as f64);
    // k-means++ seeds on at most 2000 evenly spaced samples.
    let stride = n.div_ceil(2000);
    let pool: Vec<&[f32; D]> = samples.iter().step_by(stride).collect();
    let mut rng = SplitMix64::new(0x6772_6162);
    let mut centres = vec![to64(pool[(rng.next_u64() % pool.len() as u64) as usize])];
    let mut d2: Vec<f64> = pool.iter().map(|x| dist2(x, &centres[0])).collect();
    while centres.len() < k {
        let total: f64 = d2.iter().sum();
        if total <= 0.0 {
            break;
        }
        let mut r = rng.next_f64() * total;
        let mut pick = pool.len() - 1;
        for (i, d) in d2.iter().enumerate() {
            r -= d;
            if r <= 0.0 {
                pick = i;
                break;
            }
        }
        let c = to64(pool[pick]);
        for (d, x) in d2.iter_mut().zip(&pool) {
            *d = d.min(dist2(x, &c));
        }
        centres.push(c);
    }
    let mut labels = vec![0usize; n];
    for _ in 0..steps {
        for (l, x) in labels.iter_mut().zip(samples) {
            let mut best = (0, f64::INFINITY);
            for (i, c) in centres.iter().enumerate() {
                let d = dist2(x, c);
                if d < best.1 {
                    best = (i, d);
                }
            }
            *l = best.0;
        }
        let mut sums = vec![([0.0f64; D], 0usize); centres.len()];
        for (x, &l) in samples.iter().zip(&labels) {
            for (s, &v) in sums[l].0.iter_mut().zip(x) {
                *s += v as f64;
            }
            sums[l].1 += 1;
        }
        for (c, (s, m)) in centres.iter_mut().zip(&sums) {
            if *m > 0 {
                *c = s.map(|v| v / *m as f64);
            }
        }
    }
    labels
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_colour_clusters_are_told_apart() {
        let mut rng = SplitMix64::new(3);
        let mut noisy = |c: [f32; 3]| c.map(|v| v + (rng.next_f64() as f32 - 0.5) * 20.0);
        let red: Vec<Colour> = (0..300).map(|_| noisy([200.0, 30.0, 30.0])).collect();
        let blue: Vec<Colour> = (0..300).map(|_| noisy([30.0, 30.0, 200.0])).collect();
        let all: Vec<Colour> = red.iter().chain(&blue).copied().collect();
        let labels = kmeans(&all, 2, 8);
        assert!(labels[..300].iter().all(|&l| l == labels[0]));
        assert!(labels[300..].iter().all(|&l| l != labels[0]));
        let fg = Gmm::seeded(&red, 5, 1.0).expect("samples");
        let bg = Gmm::seeded(&blue, 5, 1.0).expect("samples");
        assert!(fg.len() <= 5 && !fg.is_empty());
        for x in &red {
            assert!(fg.cost(x) < bg.cost(x));
        }
        // A single component's cost is the Gaussian's negative log density.
        let one: Gmm = Gmm::fit(&red, &vec![0; red.len()], 1, 0.0).expect("samples");
        let c = &one.components[0];
        assert!((one.cost(&red[0]) + c.log_density(&red[0])).abs() < 1e-9);
        assert_eq!(one.most_likely(&red[0]), 0);
    }

    #[test]
    fn one_component_is_the_gaussian_of_its_samples() {
        // Six points at +-1 along each axis: mean 0, covariance I / 3.
        let mut pts: Vec<Colour> = Vec::new();
        for i in 0..3 {
            for s in [-1.0f32, 1.0] {
                let mut p = [0.0; 3];
                p[i] = s;
                pts.push(p);
            }
        }
        let g: Gmm = Gmm::fit(&pts, &[0; 6], 1, 0.0).expect("samples");
        let at_mean = 1.5 * (2.0 * std::f64::consts::PI).ln() + 0.5 * (1.0f64 / 27.0).ln();
        assert!((g.cost(&[0.0, 0.0, 0.0]) - at_mean).abs() < 1e-4);
        // One unit along an axis is sqrt(3) standard deviations: 1.5 more.
        assert!((g.cost(&[0.0, 1.0, 0.0]) - at_mean - 1.5).abs() < 1e-4);
    }

    #[test]
    fn a_flat_patch_gets_a_finite_model() {
        let flat = vec![[7.0f32, 7.0, 7.0]; 50];
        let g: Gmm = Gmm::seeded(&flat, 5, 1.0).expect("samples");
        assert_eq!(g.len(), 1);
        assert!(g.cost(&[7.0, 7.0, 7.0]).is_finite());
        assert!(Gmm::<3>::seeded(&[], 5, 1.0).is_none());
    }
}
