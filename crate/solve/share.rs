//! Scoring on several workers (the tab's helper workers, each its own wasm instance): a stage's scoring
//! setup as bytes that a helper rebuilds bit for bit, each worker's share of the poses a stage scores, and
//! in the refinement the semantic group's part of each evaluation on a helper. The results do not depend
//! on how many workers there are: every pose and group is computed on its own, by the same code on the
//! same data, and put back in order.

use super::config::SearchConfig;
use super::progress::REPORT_EVERY;
use super::refine::GradientScorer;
use super::score::{cpu_losses, CpuLoss, CpuScorer, GroupGradient, ScoreSetup};
use super::search::Scorer;
use super::target::LossTarget;
use crate::cpu::raster_backward::PoseGradient;
use crate::geometry::{Intrinsics, Pose};
use crate::mesh::{Mesh, ATTRIBUTES};
use crate::Error;
use glam::{DMat3, DVec3};
use std::future::Future;
use std::ops::Range;
use std::pin::Pin;

/// Losses a helper sends back.
pub type Losses<'a> = Pin<Box<dyn Future<Output = Result<Vec<f32>, Error>> + 'a>>;

/// Workers besides this one that score shares of a stage.
pub trait Helpers: std::fmt::Debug {
    /// How many there are.
    fn count(&self) -> usize;
    /// Gives every helper a setup (bytes of [`encode`]); the handle names it in [`Helpers::score`].
    fn open(&self, setup: &[u8]) -> Result<u32, Error>;
    /// Helper `helper`'s losses of `poses` ([`pose_numbers`]) under the setup `handle`. The work starts
    /// when this is called; the future only waits for it.
    fn score(&self, handle: u32, helper: usize, poses: Vec<f64>) -> Losses<'_>;
    /// Helper `helper`'s part of a refinement evaluation at one pose ([`pose_numbers`]) under the setup
    /// `handle`: the semantic group's gradient, then its MS-SSIM ([`HelperScorer::semantic_gradient`]).
    /// The work starts when this is called.
    fn semantic_gradient(&self, handle: u32, helper: usize, pose: Vec<f64>) -> Losses<'_>;
    /// The setup `handle` is no longer needed.
    fn close(&self, handle: u32);
}

/// Numbers per pose in [`pose_numbers`]: the rotation's rows, then the translation.
pub const POSE_NUMBERS: usize = 12;

/// Poses as numbers: per pose the rotation's rows, then the translation.
pub fn pose_numbers(poses: &[Pose]) -> Vec<f64> {
    poses
        .iter()
        .flat_map(|p| {
            let (r, t) = (p.r.transpose().to_cols_array(), p.t.to_array());
            r.into_iter().chain(t)
        })
        .collect()
}

/// The poses of [`pose_numbers`].
pub fn poses_of(numbers: &[f64]) -> Result<Vec<Pose>, Error> {
    if !numbers.len().is_multiple_of(POSE_NUMBERS) {
        return Err(Error::Config(format!(
            "{} numbers are not whole poses of {POSE_NUMBERS}",
            numbers.len()
        )));
    }
    Ok(numbers
        .chunks_exact(POSE_NUMBERS)
        .map(|n| Pose {
            r: DMat3::from_cols_slice(&n[..9]).transpose(),
            t: DVec3::from_slice(&n[9..]),
        })
        .collect())
}

/// Splits `n` items into `workers` runs in order, as equal as can be (the first ones one longer).
pub fn shares(n: usize, workers: usize) -> Vec<Range<usize>> {
    let workers = workers.max(1);
    let (each, extra) = (n / workers, n % workers);
    let mut start = 0;
    (0..workers)
        .map(|i| {
            let len = each + usize::from(i < extra);
            start += len;
            start - len..start
        })
        .collect()
}

/// A scoring setup that owns its data: what a helper rebuilds from [`encode`]'s bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedSetup {
    /// The mesh to render.
    pub mesh: Mesh,
    /// Intrinsics at the target's size.
    pub k: Intrinsics,
    /// The query images.
    pub target: LossTarget,
    /// Loss variant and weights, culling rule.
    pub config: SearchConfig,
}

impl OwnedSetup {
    /// The setup it holds.
    pub fn setup(&self) -> ScoreSetup<'_> {
        ScoreSetup {
            mesh: &self.mesh,
            k: self.k,
            target: &self.target,
            config: &self.config,
        }
    }
}

/// The first bytes of an encoded setup, with its format's version.
const MAGIC: &[u8; 8] = b"rpsetup1";

/// A setup as bytes, numbers little-endian: the config's JSON, K, the target's planes, the mesh.
pub fn encode(setup: &ScoreSetup<'_>) -> Vec<u8> {
    let mut w = Writer(MAGIC.to_vec());
    // serde_json's float_roundtrip reads back every weight exactly.
    let config = serde_json::to_vec(setup.config).expect("a SearchConfig serialises");
    w.len(config.len());
    w.0.extend(config);
    let k = &setup.k;
    w.f64s(&[k.fx, k.fy, k.cx, k.cy]);
    w.u32s(&[k.width, k.height]);
    let t = setup.target;
    w.u32s(&[t.width, t.height]);
    w.f32s(&t.rgb);
    w.0.push(u8::from(t.sem.is_some()));
    if let Some(sem) = &t.sem {
        w.f32s(sem);
    }
    let m = setup.mesh;
    w.f32s(m.positions.as_flattened());
    w.f32s(m.attributes.as_flattened());
    w.u32s(m.pixels.as_flattened());
    w.u32s(m.triangles.as_flattened());
    w.0
}

/// The setup of [`encode`]'s bytes, checked to be whole.
pub fn decode(bytes: &[u8]) -> Result<OwnedSetup, Error> {
    let bad = |what: &str| Error::Config(format!("a scoring setup for a helper worker: {what}"));
    let mut r = Reader(bytes);
    if r.take(MAGIC.len()) != Some(MAGIC.as_slice()) {
        return Err(bad("not one (or another version)"));
    }
    let n = r.len().ok_or_else(|| bad("truncated"))?;
    let json = r.take(n).ok_or_else(|| bad("truncated"))?;
    let config: SearchConfig =
        serde_json::from_slice(json).map_err(|e| bad(&format!("its config: {e}")))?;
    let read = || bad("truncated");
    let [fx, fy, cx, cy] = r.f64s::<4>().ok_or_else(read)?;
    let [width, height] = r.u32s::<2>().ok_or_else(read)?;
    let k = Intrinsics {
        fx,
        fy,
        cx,
        cy,
        width,
        height,
    };
    let [tw, th] = r.u32s::<2>().ok_or_else(read)?;
    let rgb = r.f32_vec().ok_or_else(read)?;
    let sem = match r.take(1).ok_or_else(read)?[0] {
        0 => None,
        _ => Some(r.f32_vec().ok_or_else(read)?),
    };
    let target = LossTarget {
        width: tw,
        height: th,
        rgb,
        sem,
    };
    let mesh = Mesh {
        positions: chunked::<3, _>(r.f32_vec().ok_or_else(read)?).ok_or_else(read)?,
        attributes: chunked::<ATTRIBUTES, _>(r.f32_vec().ok_or_else(read)?).ok_or_else(read)?,
        pixels: chunked::<2, _>(r.u32_vec().ok_or_else(read)?).ok_or_else(read)?,
        triangles: chunked::<3, _>(r.u32_vec().ok_or_else(read)?).ok_or_else(read)?,
    };
    if !r.0.is_empty() {
        return Err(bad("bytes after its end"));
    }
    let vertices = mesh.positions.len();
    let planes = 3 * tw as usize * th as usize;
    let whole = mesh.attributes.len() == vertices
        && mesh.pixels.len() == vertices
        && mesh
            .triangles
            .iter()
            .flatten()
            .all(|&i| (i as usize) < vertices)
        && target.rgb.len() == planes
        && target.sem.as_ref().is_none_or(|s| s.len() == planes);
    if !whole {
        return Err(bad("its mesh or target do not fit together"));
    }
    Ok(OwnedSetup {
        mesh,
        k,
        target,
        config,
    })
}

/// `values` in groups of `N`, when they divide evenly.
fn chunked<const N: usize, T: Copy + Default>(values: Vec<T>) -> Option<Vec<[T; N]>> {
    values.len().is_multiple_of(N).then(|| {
        values
            .chunks_exact(N)
            .map(|c| std::array::from_fn(|i| c[i]))
            .collect()
    })
}

struct Writer(Vec<u8>);

impl Writer {
    fn len(&mut self, n: usize) {
        self.0.extend((n as u64).to_le_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        self.0.extend(v.iter().flat_map(|x| x.to_le_bytes()));
    }
    fn u32s(&mut self, v: &[u32]) {
        self.len(v.len());
        self.0.extend(v.iter().flat_map(|x| x.to_le_bytes()));
    }
    fn f32s(&mut self, v: &[f32]) {
        self.len(v.len());
        self.0.extend(v.iter().flat_map(|x| x.to_le_bytes()));
    }
}

struct Reader<'a>(&'a [u8]);

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let (head, rest) = self.0.split_at_checked(n)?;
        self.0 = rest;
        Some(head)
    }
    fn len(&mut self) -> Option<usize> {
        let b = self.take(8)?;
        usize::try_from(u64::from_le_bytes(b.try_into().ok()?)).ok()
    }
    fn words<const W: usize>(&mut self, n: usize) -> Option<impl Iterator<Item = [u8; W]> + 'a> {
        let b = self.take(n.checked_mul(W)?)?;
        Some(b.chunks_exact(W).map(|c| c.try_into().expect("W bytes")))
    }
    fn f64s<const N: usize>(&mut self) -> Option<[f64; N]> {
        let mut v = self.words::<8>(N)?.map(f64::from_le_bytes);
        Some(std::array::from_fn(|_| v.next().unwrap_or_default()))
    }
    /// `N` u32 after the count `N` that [`Writer::u32s`] writes.
    fn u32s<const N: usize>(&mut self) -> Option<[u32; N]> {
        let v = self.u32_vec()?;
        v.try_into().ok()
    }
    fn u32_vec(&mut self) -> Option<Vec<u32>> {
        let n = self.len()?;
        Some(self.words::<4>(n)?.map(u32::from_le_bytes).collect())
    }
    fn f32_vec(&mut self) -> Option<Vec<f32>> {
        let n = self.len()?;
        Some(self.words::<4>(n)?.map(f32::from_le_bytes).collect())
    }
}

/// A helper's scorer: a decoded setup and its target's statistics, kept for every share it scores.
pub struct HelperScorer {
    setup: OwnedSetup,
    loss: CpuLoss,
}

impl HelperScorer {
    /// The scorer of [`encode`]'s bytes.
    pub fn new(bytes: &[u8]) -> Result<Self, Error> {
        let setup = decode(bytes)?;
        let loss = CpuLoss::new(&setup.setup())?;
        Ok(Self { setup, loss })
    }

    /// Losses of poses given as [`pose_numbers`].
    pub fn losses(&self, numbers: &[f64]) -> Result<Vec<f32>, Error> {
        cpu_losses(&self.setup.setup(), &self.loss, &poses_of(numbers)?)
    }

    /// The semantic group's share of a refinement evaluation at one pose ([`pose_numbers`]): the loss's
    /// gradient with respect to the render's semantic pixels, `[3][h][w]`, then the group's MS-SSIM.
    pub fn semantic_gradient(&self, numbers: &[f64]) -> Result<Vec<f32>, Error> {
        let setup = self.setup.setup();
        let [pose] = poses_of(numbers)?[..] else {
            return Err(Error::Helper(format!(
                "{} numbers are not one pose",
                numbers.len()
            )));
        };
        let img = crate::cpu::raster::render_at(setup.mesh, &setup.k, &pose, setup.config.culling);
        let (ms, mut out) = self
            .loss
            .semantic_gradient(&setup, &img)?
            .ok_or_else(|| Error::Helper("the setup has no semantic group".into()))?;
        out.push(ms);
        Ok(out)
    }
}

/// The CPU twins on this thread and on the helpers, each scoring one share of every batch.
pub struct SharedScorer<'a> {
    local: CpuScorer<'a>,
    helpers: &'a dyn Helpers,
    handle: u32,
}

impl<'a> SharedScorer<'a> {
    /// Gives the helpers `setup` and keeps it here.
    pub fn new(helpers: &'a dyn Helpers, setup: ScoreSetup<'a>) -> Result<Self, Error> {
        let handle = helpers.open(&encode(&setup))?;
        Ok(Self {
            local: CpuScorer::new(setup)?,
            helpers,
            handle,
        })
    }
}

impl Drop for SharedScorer<'_> {
    fn drop(&mut self) {
        self.helpers.close(self.handle);
    }
}

impl Scorer for SharedScorer<'_> {
    async fn losses(&mut self, poses: &[Pose]) -> Result<Vec<f32>, Error> {
        let parts = shares(poses.len(), self.helpers.count() + 1);
        let (mine, theirs) = parts.split_first().expect("one share at least");
        let pending: Vec<Losses<'_>> = theirs
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let numbers = pose_numbers(&poses[r.clone()]);
                self.helpers.score(self.handle, i, numbers)
            })
            .collect();
        let mut out = self.local.losses(&poses[mine.clone()]).await?;
        for (p, r) in pending.into_iter().zip(theirs) {
            let losses = p.await?;
            if losses.len() != r.len() {
                return Err(Error::Helper(format!(
                    "{} losses for {} poses",
                    losses.len(),
                    r.len()
                )));
            }
            out.extend(losses);
        }
        Ok(out)
    }

    fn report_every(&self) -> usize {
        REPORT_EVERY * (self.helpers.count() + 1)
    }
}

impl GradientScorer for SharedScorer<'_> {
    /// The RGB group here, the semantic group on the first helper meanwhile.
    async fn loss_and_gradient(&mut self, pose: &Pose) -> Result<(f32, PoseGradient), Error> {
        if self.helpers.count() == 0 || !self.local.has_semantic() {
            return self.local.gradient_sharing(pose, None).await;
        }
        let reply = self
            .helpers
            .semantic_gradient(self.handle, 0, pose_numbers(&[*pose]));
        let semantic: GroupGradient<'_> = Box::pin(async move {
            let mut gradient = reply.await?;
            let ms = gradient
                .pop()
                .ok_or_else(|| Error::Helper("an empty semantic gradient".into()))?;
            Ok((ms, gradient))
        });
        self.local.gradient_sharing(pose, Some(semantic)).await
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_cover_every_item_once_in_order() {
        for (n, w) in [(0, 3), (1, 3), (10, 3), (128, 2), (7, 1), (5, 0)] {
            let s = shares(n, w);
            assert_eq!(s.len(), w.max(1));
            assert_eq!(s.iter().map(|r| r.len()).sum::<usize>(), n);
            assert!(s.windows(2).all(|p| p[0].end == p[1].start));
            let lens: Vec<usize> = s.iter().map(|r| r.len()).collect();
            let (lo, hi) = (lens.iter().min(), lens.iter().max());
            assert!(hi.zip(lo).is_some_and(|(h, l)| h - l <= 1), "{lens:?}");
        }
    }

    #[test]
    fn poses_survive_their_numbers() {
        let poses = [Pose {
            r: DMat3::from_axis_angle(DVec3::new(0.2, -1.0, 0.4).normalize(), 1.1),
            t: DVec3::new(0.01, -0.02, 0.93),
        }];
        assert_eq!(poses_of(&pose_numbers(&poses)).expect("whole"), poses);
        assert!(poses_of(&[0.0; 13]).is_err());
    }
}
