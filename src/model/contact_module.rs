//! The contact module (SPEC §4, paper §3): a 3D contact point as a Gaussian
//! heatmap in a 16³ voxel grid over a fixed metric range, and the grid of
//! voxel centres, each through five Conv3d layers (four with MaxPool2), 16
//! features each, 32 in all. What a frame without a contact point gets is
//! [`ContactUnknown`]: ours, a learned 32-vector in place of the module's
//! output, or the official learned 16³ volume in place of its heatmap.
//!
//! Parameters (PyTorch-style, `{p}` the module's prefix):
//! `{p}.heatmap_branch.{0,3,6,9,12}.{weight,bias}` (Sequential of
//! Conv3d/ReLU/MaxPool3d), `{p}.grid_branch.*` likewise, either `{p}.unknown`
//! `[32]` or `{p}.unknown_contact` `[16, 16, 16]` (the official name), and the
//! frozen `{p}.grid_range` [2, 3] (per-axis min and max, metres), computed
//! from the train clips by the registry so checkpoints carry it. Which of the
//! two unknowns a checkpoint holds says how it was built
//! ([`ContactUnknown::of_checkpoint`]).
//!
//! The heatmaps are built on the host (only the 7³ support of each volume is
//! non-zero) and uploaded: B·T·16³ floats per InterCode step (15.7 MB at
//! B 32, T 30); the measured host cost is in the report of `model_bench`.

use crate::choice::Choice;
use std::sync::Arc;

use crate::autograd::{
    elementwise as ag, reduce::reshape, shape::concat, shape::repeat, Tape, Var,
};
use crate::nn::{Bound, Conv3d, HostRng, ParamStore};
use crate::runtime::{shape_err, Context, Result, Tensor};

/// Voxels per axis.
pub const GRID: usize = 16;
/// Features per branch, and of the whole module.
pub const BRANCH_FEATURES: usize = 16;
pub const FEATURES: usize = 2 * BRANCH_FEATURES;
/// Half-width of the Gaussian's support (7³ voxels), in voxels.
const SUPPORT: i64 = 3;
const SIGMA: f32 = 1.0;

/// What stands in for the contact of a frame (or clip) without one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ContactUnknown {
    /// OUR CHOICE: a learned 32-vector `{p}.unknown` (randn) replaces the
    /// module's output features.
    #[default]
    Features,
    /// The official `ContactModule` (`models/vq/encdec.py`): a learned 16³
    /// volume `{p}.unknown_contact` (randn) replaces the heatmap before the
    /// convs, so an unknown contact goes through the same branch. (The
    /// official learned 3×16³ `unknown_grid` stands in for an unknown grid;
    /// ours is always known, the train clips' range, so it has none.)
    Volume,
}

impl Choice for ContactUnknown {
    const ALL: &'static [ContactUnknown] = &[ContactUnknown::Features, ContactUnknown::Volume];
    const WHAT: &'static str = "a contact unknown";

    fn name(self) -> &'static str {
        match self {
            ContactUnknown::Features => "features",
            ContactUnknown::Volume => "volume",
        }
    }
}

crate::serde_by_name!(ContactUnknown);

impl ContactUnknown {
    /// A phrase for reports.
    pub fn describe(self) -> &'static str {
        match self {
            ContactUnknown::Features => {
                "a learned 32-vector replaces the contact module's output (ours)"
            }
            ContactUnknown::Volume => {
                "a learned 16³ volume replaces the contact module's input heatmap (official)"
            }
        }
    }

    /// The unknown a checkpoint's parameter names imply: `Volume` when some
    /// name ends in `.unknown_contact`, else `Features`.
    pub fn of_checkpoint<'a>(names: impl IntoIterator<Item = &'a String>) -> ContactUnknown {
        if names.into_iter().any(|n| n.ends_with(".unknown_contact")) {
            ContactUnknown::Volume
        } else {
            ContactUnknown::Features
        }
    }
}

/// How a frame's contact becomes its heatmap volume.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ContactVolume {
    /// OUR CHOICE: one Gaussian at the frame's contact point (the centroid
    /// of its contact vertices, what the paper's input is), at the voxel
    /// holding it (clamped into the grid).
    #[default]
    Centroid,
    /// The official volume (`data/t2m_dataset.py` `compute_contact_volumes`):
    /// the sum of a Gaussian at every contact vertex of the frame, each at
    /// voxel ⌊u·(16 − 1)⌋ of its position u normalised to the grid's range,
    /// cut where it leaves the grid. The vertices are the true hand's
    /// (the bundled hand skinned from the raw trajectory, as the losses do);
    /// a clip without contact labels (`predict`) has its one point.
    Vertices,
}

impl Choice for ContactVolume {
    const ALL: &'static [ContactVolume] = &[ContactVolume::Centroid, ContactVolume::Vertices];
    const WHAT: &'static str = "a contact volume";

    fn name(self) -> &'static str {
        match self {
            ContactVolume::Centroid => "centroid",
            ContactVolume::Vertices => "vertices",
        }
    }
}

crate::serde_by_name!(ContactVolume);

impl ContactVolume {
    /// A phrase for reports.
    pub fn describe(self) -> &'static str {
        match self {
            ContactVolume::Centroid => "one Gaussian at the contact point (ours)",
            ContactVolume::Vertices => "the sum of Gaussians at every contact vertex (official)",
        }
    }
}

/// What the module reads for N rows (frames or clips): each row's contact
/// point and whether it has one, and for `ContactVolume::Vertices` the
/// points its Gaussians sit at (`[k·3]`, empty where unknown).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ContactRows {
    /// [N·3]
    pub points: Vec<f32>,
    /// `[N]`
    pub known: Vec<bool>,
    pub sites: Option<Vec<Vec<f32>>>,
}

/// Per-axis metric range of the voxel grid: [min xyz, max xyz].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridRange {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

impl GridRange {
    /// The bounding box of `points` ([N·3]) taken where `known`; an axis of
    /// zero span is widened by 1 mm each way so voxels have a size. Errors
    /// when no point is known (a voxel grid needs a range).
    pub fn from_points(points: &[f32], known: &[bool]) -> Result<GridRange> {
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        for (p, _) in points.chunks_exact(3).zip(known).filter(|(_, &k)| k) {
            for a in 0..3 {
                min[a] = min[a].min(p[a]);
                max[a] = max[a].max(p[a]);
            }
        }
        if !min[0].is_finite() {
            return Err(shape_err(
                "contact grid range",
                "no frame of the train clips has a contact point",
            ));
        }
        for a in 0..3 {
            if max[a] - min[a] < 1e-6 {
                min[a] -= 1e-3;
                max[a] += 1e-3;
            }
        }
        Ok(GridRange { min, max })
    }

    fn to_vec(self) -> Vec<f32> {
        self.min.iter().chain(&self.max).copied().collect()
    }

    fn from_slice(v: &[f32]) -> Result<GridRange> {
        if v.len() != 6 || v.iter().any(|x| !x.is_finite()) || (0..3).any(|a| v[a + 3] <= v[a]) {
            return Err(shape_err(
                "contact grid_range",
                format!("{v:?} is not [min xyz, max xyz] with max > min"),
            ));
        }
        Ok(GridRange {
            min: [v[0], v[1], v[2]],
            max: [v[3], v[4], v[5]],
        })
    }

    /// The voxel holding `p` (clamped into the grid).
    fn voxel(&self, p: &[f32]) -> [i64; 3] {
        let mut v = [0; 3];
        for a in 0..3 {
            let f = (p[a] - self.min[a]) / (self.max[a] - self.min[a]) * GRID as f32;
            v[a] = (f.floor() as i64).clamp(0, GRID as i64 - 1);
        }
        v
    }
}

/// The 7³ Gaussian (σ = 1 voxel), normalised to sum to 1 over its support.
fn gaussian_kernel() -> Vec<f32> {
    let w = (2 * SUPPORT + 1) as usize;
    let mut k = Vec::with_capacity(w * w * w);
    for dz in -SUPPORT..=SUPPORT {
        for dy in -SUPPORT..=SUPPORT {
            for dx in -SUPPORT..=SUPPORT {
                let r2 = (dx * dx + dy * dy + dz * dz) as f32;
                k.push((-r2 / (2.0 * SIGMA * SIGMA)).exp());
            }
        }
    }
    let s: f32 = k.iter().sum();
    k.iter().map(|v| v / s).collect()
}

/// Adds `kernel` (the 7³ Gaussian) centred at voxel `c` (x, y, z) to one
/// volume `row` (z, y, x), cut where it leaves the grid.
fn add_kernel(row: &mut [f32], kernel: &[f32], c: [i64; 3]) {
    let w = (2 * SUPPORT + 1) as usize;
    let inside = |i: i64| (0..GRID as i64).contains(&i);
    for (kz, z) in (c[2] - SUPPORT..=c[2] + SUPPORT).enumerate() {
        for (ky, y) in (c[1] - SUPPORT..=c[1] + SUPPORT).enumerate() {
            for (kx, x) in (c[0] - SUPPORT..=c[0] + SUPPORT).enumerate() {
                if inside(x) && inside(y) && inside(z) {
                    row[(z as usize * GRID + y as usize) * GRID + x as usize] +=
                        kernel[(kz * w + ky) * w + kx];
                }
            }
        }
    }
}

/// Heatmaps [N, 1, 16, 16, 16] (z, y, x) of `points` [N·3]; all zeros where
/// not `known` (those frames take the learned unknown vector anyway).
pub fn heatmaps(range: &GridRange, points: &[f32], known: &[bool]) -> Vec<f32> {
    let vol = GRID * GRID * GRID;
    let kernel = gaussian_kernel();
    let mut out = vec![0.0; known.len() * vol];
    for (row, (p, &k)) in out
        .chunks_exact_mut(vol)
        .zip(points.chunks_exact(3).zip(known))
    {
        if k {
            add_kernel(row, &kernel, range.voxel(p));
        }
    }
    out
}

/// Heatmaps [N, 1, 16, 16, 16] (z, y, x) summing a Gaussian at each point
/// of `sites[n]` ([k·3]), placed as the official code places them: at voxel
/// ⌊u·(16 − 1)⌋ (toward zero) of the normalised position u, the kernel cut
/// where it leaves the grid, so a point far outside adds nothing.
pub fn site_heatmaps(range: &GridRange, sites: &[Vec<f32>]) -> Vec<f32> {
    let vol = GRID * GRID * GRID;
    let kernel = gaussian_kernel();
    let mut out = vec![0.0; sites.len() * vol];
    for (row, points) in out.chunks_exact_mut(vol).zip(sites) {
        for p in points.chunks_exact(3) {
            let mut c = [0i64; 3];
            for a in 0..3 {
                let u = (p[a] - range.min[a]) / (range.max[a] - range.min[a]);
                c[a] = (u * (GRID - 1) as f32) as i64;
            }
            add_kernel(row, &kernel, c);
        }
    }
    out
}

/// [1, 3, 16, 16, 16]: channel a holds axis a's coordinate of each voxel centre.
pub fn voxel_centres(range: &GridRange) -> Vec<f32> {
    let vol = GRID * GRID * GRID;
    let mut out = vec![0.0; 3 * vol];
    for z in 0..GRID {
        for y in 0..GRID {
            for x in 0..GRID {
                let i = (z * GRID + y) * GRID + x;
                for (a, idx) in [x, y, z].into_iter().enumerate() {
                    let step = (range.max[a] - range.min[a]) / GRID as f32;
                    out[a * vol + i] = range.min[a] + (idx as f32 + 0.5) * step;
                }
            }
        }
    }
    out
}

/// One branch: Conv3d(c→4) ReLU Pool, (4→8) ReLU Pool, (8→8) ReLU Pool,
/// (8→16) ReLU Pool, (16→16) ReLU; 16³ → 1³.
#[derive(Clone, Debug)]
struct Branch {
    convs: Vec<Conv3d>,
}

impl Branch {
    fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        name: &str,
        cin: usize,
    ) -> Result<Branch> {
        let chans = [cin, 4, 8, 8, 16, 16];
        let convs = (0..5)
            .map(|i| {
                Conv3d::new(
                    ctx,
                    store,
                    rng,
                    &format!("{name}.{}", 3 * i),
                    chans[i],
                    chans[i + 1],
                    3,
                    1,
                )
            })
            .collect::<Result<_>>()?;
        Ok(Branch { convs })
    }

    /// x [N, c, 16, 16, 16] -> [N, 16].
    fn forward(&self, p: &Bound, x: &Var) -> Result<Var> {
        let mut h = x.clone();
        for (i, conv) in self.convs.iter().enumerate() {
            h = if i < 4 {
                conv.forward_relu_pool(p, &h)?
            } else {
                conv.forward(p, &h, true)?
            };
        }
        reshape(&h, &[x.shape()[0], BRANCH_FEATURES])
    }
}

#[derive(Clone, Debug)]
pub struct ContactModule {
    pub prefix: String,
    pub unknown: ContactUnknown,
    pub volume: ContactVolume,
    heatmap: Branch,
    grid: Branch,
}

impl ContactModule {
    /// Registers the module's parameters under `prefix` (its grid range frozen).
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        prefix: &str,
        range: GridRange,
        (unknown, volume): (ContactUnknown, ContactVolume),
    ) -> Result<ContactModule> {
        let heatmap = Branch::new(ctx, store, rng, &format!("{prefix}.heatmap_branch"), 1)?;
        let grid = Branch::new(ctx, store, rng, &format!("{prefix}.grid_branch"), 3)?;
        match unknown {
            ContactUnknown::Features => {
                store.add_learned(ctx, rng, &format!("{prefix}.unknown"), &[FEATURES], 1.0)?
            }
            ContactUnknown::Volume => store.add_learned(
                ctx,
                rng,
                &format!("{prefix}.unknown_contact"),
                &[GRID, GRID, GRID],
                1.0,
            )?,
        }
        let range_name = format!("{prefix}.grid_range");
        store.add_host(ctx, &range_name, &range.to_vec(), &[2, 3])?;
        store.frozen.insert(range_name);
        Ok(ContactModule {
            prefix: prefix.to_string(),
            unknown,
            volume,
            heatmap,
            grid,
        })
    }

    /// The grid range as stored (read back: a checkpoint may have replaced it).
    pub fn range(&self, store: &ParamStore) -> Result<GridRange> {
        GridRange::from_slice(&store.read(&format!("{}.grid_range", self.prefix))?)
    }

    /// Features [N, 32] of N rows; rows without a contact are the learned
    /// unknown vector (`Features`) or the branch's features of the learned
    /// unknown volume (`Volume`). With `ContactVolume::Vertices` the rows
    /// must carry their sites.
    pub fn forward(
        &self,
        store: &ParamStore,
        p: &Bound,
        tape: &Tape,
        rows: &ContactRows,
    ) -> Result<Var> {
        let (points, known) = (&rows.points[..], &rows.known[..]);
        let n = known.len();
        if points.len() != 3 * n || n == 0 {
            return Err(shape_err(
                &self.prefix,
                format!(
                    "{} point coordinates for {n} frames (need 3 per frame, n >= 1)",
                    points.len()
                ),
            ));
        }
        let unknown_name = match self.unknown {
            ContactUnknown::Features => format!("{}.unknown", self.prefix),
            ContactUnknown::Volume => format!("{}.unknown_contact", self.prefix),
        };
        let unknown = p.get(&unknown_name)?;
        let ctx = unknown.value.ctx().clone();
        let range = self.range(store)?;
        let mask: Vec<f32> = known.iter().map(|&k| k as u8 as f32).collect();
        let inv: Vec<f32> = mask.iter().map(|m| 1.0 - m).collect();
        let mask = tape.constant(Tensor::from_slice(&ctx, &mask, &[n, 1])?);
        let inv = tape.constant(Tensor::from_slice(&ctx, &inv, &[n, 1])?);
        let vol = GRID * GRID * GRID;
        let volumes = match (self.volume, &rows.sites) {
            (ContactVolume::Centroid, _) => heatmaps(&range, points, known),
            (ContactVolume::Vertices, Some(sites)) if sites.len() == n => {
                site_heatmaps(&range, sites)
            }
            (ContactVolume::Vertices, sites) => {
                return Err(shape_err(
                    &self.prefix,
                    format!(
                        "the official volume needs each row's contact vertices: {} site lists \
                         for {n} rows",
                        sites.as_ref().map_or(0, |s| s.len())
                    ),
                ))
            }
        };
        let heat = tape.constant(Tensor::from_slice(&ctx, &volumes, &[n, vol])?);
        // Official: the unknown volume goes in where the heatmap is all zeros.
        let heat = match self.unknown {
            ContactUnknown::Features => heat,
            ContactUnknown::Volume => {
                ag::add(&heat, &ag::mul(&inv, &reshape(unknown, &[1, vol])?)?)?
            }
        };
        let heat_features = self
            .heatmap
            .forward(p, &reshape(&heat, &[n, 1, GRID, GRID, GRID])?)?;
        // The grid of voxel centres is the same input for every frame: run
        // its branch once on one volume and broadcast the 16 outputs (exactly
        // what running it per frame gives, at 1/N of the cost).
        let centres = Tensor::from_slice(&ctx, &voxel_centres(&range), &[1, 3, GRID, GRID, GRID])?;
        let grid_features = self.grid.forward(p, &tape.constant(centres))?;
        let features = concat(&[&heat_features, &repeat(&grid_features, &[n, 1])?], 1)?;
        match self.unknown {
            ContactUnknown::Features => {
                ag::add(&ag::mul(&features, &mask)?, &ag::mul(&inv, unknown)?)
            }
            ContactUnknown::Volume => Ok(features),
        }
    }
}
