//! PCA to 3 components (DESIGN.md §1 step 3): fitted on the reference's foreground cells, applied to both
//! images with the reference's mean; each image is then min-max normalised per channel over its own
//! foreground, background 0. The 3 components are the largest by default; a later first component
//! leaves out the largest, which on masked crops mostly says how far a cell lies inside the silhouette
//! (BENCHMARKS.md, "Semantic maps without the largest components").
//!
//! The eigenvectors come from subspace iteration with Rayleigh-Ritz on the smaller of the C x C covariance
//! and the n x n Gram matrix of the n centred foreground cells (n is a few hundred, C = 432 for the default
//! model, 384 or 1024 for DINOv2 ViT-S/L), so one fit costs a few million multiply-adds.

use super::grid::{FeatureGrid, Foreground};

/// Number of principal components: the three semantic channels.
pub const COMPONENTS: usize = 3;
/// The first of the 3 components the maps take by default: 1, the largest (the paper's choice).
pub const DEFAULT_FIRST_COMPONENT: u32 = 1;
/// The last component a map may start at.
pub const LAST_FIRST_COMPONENT: u32 = 8;
/// Vectors iterated beside the wanted ones, so that the k-th converges at the rate
/// lambda_{k+SPARE+1} / lambda_k instead of lambda_{k+1} / lambda_k.
const SPARE: usize = 4;
/// Subspace iterations at most; convergence usually takes far fewer.
const MAX_ITERATIONS: usize = 300;
/// Converged when every wanted Ritz pair has |M v - theta v| <= TOLERANCE * theta_1.
const TOLERANCE: f64 = 1e-7;

/// The lowest and the highest projection on each component over a foreground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ranges {
    /// Per component.
    pub lo: [f32; COMPONENTS],
    /// Per component.
    pub hi: [f32; COMPONENTS],
}

/// A fitted PCA.
#[derive(Debug, Clone, PartialEq)]
pub struct Pca {
    /// The reference's mean feature (C values).
    pub mean: Vec<f32>,
    /// Orthonormal principal directions, the largest variance of those fitted first; each has its
    /// largest-|entry| positive.
    pub components: [Vec<f32>; COMPONENTS],
    /// The variance along each component.
    pub variances: [f32; COMPONENTS],
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Orthonormalises `vectors` in place by modified Gram-Schmidt, two passes ("twice is enough"). A vector
/// that collapses (less than 1e-9 of its length is independent of the ones before it) is replaced by the
/// first unit basis vector that survives, so the result is orthonormal and deterministic; with more vectors
/// than dimensions the extra ones are zero.
fn orthonormalise(vectors: &mut [Vec<f64>]) {
    let dim = vectors.first().map_or(0, Vec::len);
    for j in 0..vectors.len() {
        let (done, rest) = vectors.split_at_mut(j);
        let v = &mut rest[0];
        let mut length = dot(v, v).sqrt();
        let mut basis = 0;
        loop {
            for _pass in 0..2 {
                for q in done.iter() {
                    let p = dot(q, v);
                    v.iter_mut().zip(q).for_each(|(x, qx)| *x -= p * qx);
                }
            }
            let norm = dot(v, v).sqrt();
            if norm > 1e-9 * length && norm > 0.0 {
                v.iter_mut().for_each(|x| *x /= norm);
                break;
            }
            *v = vec![0.0; dim];
            if basis == dim {
                break;
            }
            v[basis] = 1.0;
            length = 1.0;
            basis += 1;
        }
    }
}

/// Eigen-decomposition of a small symmetric matrix by cyclic Jacobi rotations: eigenvalues, and the
/// eigenvectors as the columns of the returned row-major matrix.
fn jacobi(mut a: Vec<f64>, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut v = vec![0.0; n * n];
    (0..n).for_each(|i| v[i * n + i] = 1.0);
    for _sweep in 0..50 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * n + j] * a[i * n + j])
            .sum();
        let diag: f64 = (0..n).map(|i| a[i * n + i] * a[i * n + i]).sum();
        if off <= 1e-30 * diag.max(1e-300) {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let (c, s) = (1.0 / (t * t + 1.0).sqrt(), t / (t * t + 1.0).sqrt());
                for k in 0..n {
                    let (akp, akq) = (a[k * n + p], a[k * n + q]);
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p * n + k], a[q * n + k]);
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..n).map(|i| a[i * n + i]).collect(), v)
}

/// The `k` largest eigenpairs of the symmetric positive semi-definite `dim` x `dim` matrix `m` (row-major),
/// by subspace iteration with Rayleigh-Ritz.
fn top_eigenpairs(m: &[f64], dim: usize, k: usize) -> Vec<(f64, Vec<f64>)> {
    let p = (k + SPARE).min(dim);
    let times = |v: &[f64]| -> Vec<f64> { m.chunks_exact(dim).map(|row| dot(row, v)).collect() };
    // Start from the columns with the largest diagonal entries: deterministic and inside M's range.
    let mut order: Vec<usize> = (0..dim).collect();
    order.sort_by(|&a, &b| m[b * dim + b].total_cmp(&m[a * dim + a]).then(a.cmp(&b)));
    let mut q: Vec<Vec<f64>> = order[..p]
        .iter()
        .map(|&i| m[i * dim..(i + 1) * dim].to_vec())
        .collect();
    orthonormalise(&mut q);
    let mut ritz = Vec::new();
    for _ in 0..MAX_ITERATIONS {
        let z: Vec<Vec<f64>> = q.iter().map(|v| times(v)).collect();
        let h: Vec<f64> = (0..p)
            .flat_map(|i| (0..p).map(move |j| (i, j)))
            .map(|(i, j)| dot(&q[i], &z[j]))
            .collect();
        let (theta, s) = jacobi(h, p);
        let mut idx: Vec<usize> = (0..p).collect();
        idx.sort_by(|&a, &b| theta[b].total_cmp(&theta[a]).then(a.cmp(&b)));
        let combine = |basis: &[Vec<f64>], col: usize| -> Vec<f64> {
            let mut out = vec![0.0; dim];
            for (r, b) in basis.iter().enumerate() {
                let w = s[r * p + col];
                out.iter_mut().zip(b).for_each(|(o, x)| *o += w * x);
            }
            out
        };
        let vectors: Vec<Vec<f64>> = idx.iter().map(|&c| combine(&q, c)).collect();
        let images: Vec<Vec<f64>> = idx.iter().map(|&c| combine(&z, c)).collect();
        let top = idx.first().map_or(0.0, |&i| theta[i].max(0.0));
        let converged = (0..k.min(p)).all(|i| {
            let t = theta[idx[i]];
            let r: f64 = images[i]
                .iter()
                .zip(&vectors[i])
                .map(|(mv, v)| (mv - t * v).powi(2))
                .sum();
            r.sqrt() <= TOLERANCE * top
        });
        ritz = idx.iter().map(|&c| theta[c]).zip(vectors).collect();
        if converged {
            break;
        }
        q = images;
        orthonormalise(&mut q);
    }
    ritz.truncate(k);
    ritz
}

impl Pca {
    /// Fits on the foreground cells of `grid` (the reference's) the components `first` (1: the largest)
    /// to `first + 2`; `first` within 1..=[`LAST_FIRST_COMPONENT`] (checked where the extractor's options
    /// are, [`super::ExtractorOptions`]; beyond, the last).
    pub fn fit(grid: &FeatureGrid, foreground: &Foreground, first: u32) -> Self {
        let skipped = first.clamp(1, LAST_FIRST_COMPONENT) as usize - 1;
        let c = grid.c;
        let rows: Vec<&[f32]> = foreground.indices().map(|i| grid.cell(i)).collect();
        let n = rows.len();
        let mut mean = vec![0.0f64; c];
        for r in &rows {
            mean.iter_mut().zip(*r).for_each(|(m, &v)| *m += v as f64);
        }
        mean.iter_mut().for_each(|m| *m /= n as f64);
        let centred: Vec<Vec<f64>> = rows
            .iter()
            .map(|r| r.iter().zip(&mean).map(|(&v, m)| v as f64 - m).collect())
            .collect();
        // The covariance X^T X / (n - 1) (C x C) is the Gram matrix of X's columns; when there are fewer
        // cells than channels use the Gram matrix of its rows, X X^T / (n - 1) (n x n) instead: same
        // non-zero eigenvalues, eigenvectors v = X^T u / |X^T u|.
        let use_gram = n < c;
        let vectors: Vec<Vec<f64>> = if use_gram {
            centred.clone()
        } else {
            (0..c)
                .map(|j| centred.iter().map(|x| x[j]).collect())
                .collect()
        };
        let dim = vectors.len();
        let denom = (n.max(2) - 1) as f64;
        let mut m = vec![0.0; dim * dim];
        for i in 0..dim {
            for j in i..dim {
                let v = dot(&vectors[i], &vectors[j]) / denom;
                m[i * dim + j] = v;
                m[j * dim + i] = v;
            }
        }
        let mut pairs = top_eigenpairs(&m, dim, skipped + COMPONENTS);
        pairs.drain(..skipped.min(pairs.len()));
        let mut vectors: Vec<Vec<f64>> = pairs
            .iter()
            .map(|(_, u)| {
                if use_gram {
                    let mut v = vec![0.0; c];
                    for (x, &w) in centred.iter().zip(u) {
                        v.iter_mut().zip(x).for_each(|(o, xi)| *o += w * xi);
                    }
                    v
                } else {
                    u.clone()
                }
            })
            .collect();
        // Fewer cells or channels than components leave fewer pairs; pad, then complete to an orthonormal
        // set.
        vectors.resize(COMPONENTS, vec![0.0; c]);
        orthonormalise(&mut vectors);
        for v in &mut vectors {
            let largest = v
                .iter()
                .copied()
                .fold(0.0f64, |a, x| if x.abs() > a.abs() { x } else { a });
            if largest < 0.0 {
                v.iter_mut().for_each(|x| *x = -*x);
            }
        }
        let variance = |i: usize| pairs.get(i).map_or(0.0, |p| p.0.max(0.0) as f32);
        Self {
            mean: mean.iter().map(|&m| m as f32).collect(),
            components: std::array::from_fn(|i| vectors[i].iter().map(|&x| x as f32).collect()),
            variances: std::array::from_fn(variance),
        }
    }

    /// Each foreground cell's projections on the components (after subtracting the fitted mean), and
    /// their range per channel; background cells 0.
    fn projected(&self, grid: &FeatureGrid, foreground: &Foreground) -> (Vec<f32>, Ranges) {
        let mut data = vec![0.0f32; grid.h * grid.w * COMPONENTS];
        let mut r = Ranges {
            lo: [f32::INFINITY; COMPONENTS],
            hi: [f32::NEG_INFINITY; COMPONENTS],
        };
        for i in foreground.indices() {
            let centred: Vec<f32> = grid
                .cell(i)
                .iter()
                .zip(&self.mean)
                .map(|(v, m)| v - m)
                .collect();
            for (k, comp) in self.components.iter().enumerate() {
                let y: f32 = centred.iter().zip(comp).map(|(a, b)| a * b).sum();
                data[i * COMPONENTS + k] = y;
                r.lo[k] = r.lo[k].min(y);
                r.hi[k] = r.hi[k].max(y);
            }
        }
        (data, r)
    }

    /// The range of each channel's projections over `foreground`.
    pub fn ranges(&self, grid: &FeatureGrid, foreground: &Foreground) -> Ranges {
        self.projected(grid, foreground).1
    }

    /// The 3-channel map of `grid`'s cells: projections on the components (after subtracting the fitted
    /// mean), each channel min-max normalised to [0, 1] over `foreground`, background cells 0. A channel
    /// that is constant over the foreground is 0 there.
    pub fn map_cells(&self, grid: &FeatureGrid, foreground: &Foreground) -> FeatureGrid {
        let (data, own) = self.projected(grid, foreground);
        Self::normalised(grid, foreground, data, &own)
    }

    /// [`Self::map_cells`] normalised over `ranges` (another image's) instead of `grid`'s own, each value
    /// clamped to [0, 1].
    pub fn map_cells_over(
        &self,
        grid: &FeatureGrid,
        foreground: &Foreground,
        ranges: &Ranges,
    ) -> FeatureGrid {
        Self::normalised(grid, foreground, self.projected(grid, foreground).0, ranges)
    }

    /// The foreground's projections min-max normalised over `r` and clamped (a no-op over their own
    /// range: subtraction and division round monotonically).
    fn normalised(
        grid: &FeatureGrid,
        foreground: &Foreground,
        mut data: Vec<f32>,
        r: &Ranges,
    ) -> FeatureGrid {
        for i in foreground.indices() {
            for k in 0..COMPONENTS {
                let range = r.hi[k] - r.lo[k];
                let v = &mut data[i * COMPONENTS + k];
                *v = if range > 0.0 {
                    ((*v - r.lo[k]) / range).clamp(0.0, 1.0)
                } else {
                    0.0
                };
            }
        }
        FeatureGrid {
            h: grid.h,
            w: grid.w,
            c: COMPONENTS,
            data,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_diagonalises() {
        let (values, vectors) = jacobi(vec![2.0, 1.0, 1.0, 2.0], 2);
        let mut sorted = values.clone();
        sorted.sort_by(f64::total_cmp);
        assert!((sorted[0] - 1.0).abs() < 1e-12 && (sorted[1] - 3.0).abs() < 1e-12);
        // Columns are unit eigenvectors.
        for col in 0..2 {
            let (x, y) = (vectors[col], vectors[2 + col]);
            assert!((x * x + y * y - 1.0).abs() < 1e-12);
            assert!((2.0 * x + y - values[col] * x).abs() < 1e-12);
        }
    }

    #[test]
    fn subspace_iteration_finds_the_top_eigenpairs() {
        // diag(5, 4, 3, 2, 1, 0.5, 0.25, 0.1) rotated by a fixed orthonormal basis.
        let dim = 8;
        let mut basis: Vec<Vec<f64>> = (0..dim)
            .map(|i| {
                (0..dim)
                    .map(|j| ((i * 7 + j * 3) % 11) as f64 + 0.5)
                    .collect()
            })
            .collect();
        orthonormalise(&mut basis);
        let eig = [5.0, 4.0, 3.0, 2.0, 1.0, 0.5, 0.25, 0.1];
        let mut m = vec![0.0; dim * dim];
        for (l, b) in eig.iter().zip(&basis) {
            for i in 0..dim {
                for j in 0..dim {
                    m[i * dim + j] += l * b[i] * b[j];
                }
            }
        }
        let pairs = top_eigenpairs(&m, dim, 3);
        for (k, (value, vector)) in pairs.iter().enumerate() {
            assert!((value - eig[k]).abs() < 1e-6, "{value} vs {}", eig[k]);
            assert!((dot(vector, &basis[k]).abs() - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn orthonormalise_replaces_dependent_vectors() {
        let mut v = vec![vec![1.0, 1.0, 0.0], vec![2.0, 2.0, 0.0], vec![0.0; 3]];
        orthonormalise(&mut v);
        for i in 0..3 {
            for j in 0..3 {
                let expected = if i == j { 1.0 } else { 0.0 };
                assert!((dot(&v[i], &v[j]) - expected).abs() < 1e-12);
            }
        }
    }
}
