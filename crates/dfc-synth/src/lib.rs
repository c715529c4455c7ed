//! # dfc-synth
//!
//! Synthetic scan pairs with exact ground truth, for training the DFC network and for
//! benchmarks of hundreds of pairs: reproducible from a seed, fast, and built to look like the
//! real data sets (the measured comparison is in this crate's `README.md`).
//!
//! Three kinds of pairs:
//!
//! 1. [`Kind::Indoor`], like 3DMatch fragments: procedural rooms with doors, windows and
//!    furniture, a handheld RGB-D camera (Kinect intrinsics, 0.3-4 m, depth noise growing with
//!    depth squared, disparity quantisation, projector shadows, missing returns at grazing angles
//!    and edges), 50 fused frames per fragment, expressed in the frame of its first camera.
//! 2. [`Kind::Outdoor`], like KITTI: a sloped street with kerbs, facades with recessed windows,
//!    parked cars, poles, trees and bushes, scanned by a 64-beam spinning lidar.
//! 3. [`Kind::Object`], like the Stanford bunny scans: a composite shape scanned from several
//!    viewpoints around it.
//!
//! For multiway registration, [`sequence`] makes ICL-NUIM-like sequences instead of pairs: one
//! indoor scene, a camera walk that comes back to where it started, and many fragments with
//! exact `world_from_fragment` poses (`dfc synth --kind indoor --sequence N`).
//!
//! Each pair's source gets a random rigid motion (rotation uniform on SO(3)); the ground truth
//! `target_from_source` maps source points onto the target (`p_target = T * p_source`). The
//! overlap of each pair (see [`stats::overlap_ratio`]) is steered into the requested range.
//! Every pair is generated from its own sub-seed of `(seed, index)`, so the output does not
//! depend on the number of threads or on which other pairs are generated.
//!
//! # Examples
//! ```
//! use dfc_synth::{Kind, SynthOptions, generate_pair};
//!
//! let mut options = SynthOptions::new(Kind::Object, 7);
//! options.object.ray_spacing_m = 0.002; // coarse and fast, for the example
//! let pair = generate_pair(&options, 0).unwrap();
//! assert!(pair.overlap >= 0.3);
//! // The ground truth moves the source onto the target.
//! let p = pair.target_from_source.apply(pair.source.points[0]);
//! assert!(p.iter().all(|c| c.is_finite()));
//! ```

pub mod crop;
pub mod indoor;
mod math;
pub mod object;
pub mod outdoor;
pub mod scene;
pub mod sequence;
pub mod stats;

use std::path::Path;
use std::str::FromStr;

use dfc_core::io::manifest::{PairSpec, format_pairs_tsv};
use dfc_core::{Error, PointCloud, Result, Transform};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

pub use indoor::IndoorParams;
pub use object::ObjectParams;
pub use outdoor::OutdoorParams;

/// What kind of scans to make.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// RGB-D fragments of rooms (3DMatch-like).
    Indoor,
    /// Spinning-LiDAR sweeps of streets (KITTI-like).
    Outdoor,
    /// Range scans of an object from several viewpoints (Stanford-bunny-like).
    Object,
}

impl Kind {
    /// The kind's name as the CLI spells it.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Kind::Indoor => "indoor",
            Kind::Outdoor => "outdoor",
            Kind::Object => "object",
        }
    }

    /// The overlap range used when none is asked for: 3DMatch-like (0.3-1) indoors and for
    /// objects, any (0-1) outdoors, where the 10-20 m spacing of the sweeps decides it.
    #[must_use]
    pub fn default_overlap(self) -> (f64, f64) {
        match self {
            Kind::Indoor | Kind::Object => (0.3, 1.0),
            Kind::Outdoor => (0.0, 1.0),
        }
    }
}

impl FromStr for Kind {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "indoor" => Ok(Kind::Indoor),
            "outdoor" => Ok(Kind::Outdoor),
            "object" => Ok(Kind::Object),
            other => Err(Error::Config(format!(
                "unknown synth kind `{other}` (expected indoor, outdoor or object)"
            ))),
        }
    }
}

/// Everything that decides the generated pairs. Two equal `SynthOptions` give identical pairs.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthOptions {
    /// What to scan.
    pub kind: Kind,
    /// Master seed; pair `i` uses the sub-seed [`pair_seed`]`(seed, i)`.
    pub seed: u64,
    /// Accepted overlap range `[lo, hi]` (fractions, see [`stats::overlap_ratio`]); `None`: the
    /// kind's [`Kind::default_overlap`].
    pub overlap: Option<(f64, f64)>,
    /// Sensor noise, quantisation and random dropouts on (default). Off gives noiseless pairs
    /// whose points lie exactly on the scene's surfaces (occlusion and shadows remain).
    pub noise: bool,
    /// Indoor settings.
    pub indoor: IndoorParams,
    /// Outdoor settings.
    pub outdoor: OutdoorParams,
    /// Object settings.
    pub object: ObjectParams,
}

impl SynthOptions {
    /// Defaults for `kind` with `seed`.
    #[must_use]
    pub fn new(kind: Kind, seed: u64) -> Self {
        Self {
            kind,
            seed,
            overlap: None,
            noise: true,
            indoor: IndoorParams::default(),
            outdoor: OutdoorParams::default(),
            object: ObjectParams::default(),
        }
    }

    /// The overlap range in force.
    #[must_use]
    pub fn overlap_range(&self) -> (f64, f64) {
        self.overlap.unwrap_or_else(|| self.kind.default_overlap())
    }

    /// Checks the options.
    ///
    /// # Errors
    /// [`Error::Config`] for an empty or out-of-[0, 1] overlap range or a bad parameter.
    pub fn validate(&self) -> Result<()> {
        validate_overlap(self.overlap_range())?;
        self.indoor.validate()?;
        self.outdoor.validate()?;
        self.object.validate()
    }
}

/// Checks an overlap range `(lo, hi)`: `0 <= lo < hi <= 1`.
///
/// # Errors
/// [`Error::Config`] otherwise.
pub fn validate_overlap((lo, hi): (f64, f64)) -> Result<()> {
    if lo.is_finite() && hi.is_finite() && (0.0..=1.0).contains(&lo) && (0.0..=1.0).contains(&hi) && lo < hi {
        Ok(())
    } else {
        Err(Error::Config(format!("the overlap range must satisfy 0 <= lo < hi <= 1, got {lo}-{hi}")))
    }
}

/// Parses an overlap range `LO-HI` (fractions, for example `0.1-0.3`).
///
/// # Errors
/// [`Error::Config`] if it is not two numbers with `0 <= LO < HI <= 1`.
pub fn parse_overlap(text: &str) -> Result<(f64, f64)> {
    let bad = || {
        Error::Config(format!(
            "--overlap must be LO-HI with 0 <= LO < HI <= 1 (for example 0.1-0.3), got `{text}`"
        ))
    };
    let (a, b) = text.split_once('-').ok_or_else(bad)?;
    let lo: f64 = a.trim().parse().map_err(|_| bad())?;
    let hi: f64 = b.trim().parse().map_err(|_| bad())?;
    if !(lo.is_finite()
        && hi.is_finite()
        && (0.0..=1.0).contains(&lo)
        && (0.0..=1.0).contains(&hi)
        && lo < hi)
    {
        return Err(bad());
    }
    Ok((lo, hi))
}

/// A generated pair, in memory.
#[derive(Debug, Clone)]
pub struct SynthPair {
    /// Unique name, `<kind>_<index>` with the index zero-padded to 5 digits.
    pub name: String,
    /// Dataset label: `3dmatch` (overlap >= 0.3) or `3dlomatch` indoors, `kitti`, `object`.
    pub dataset: String,
    /// The cloud to move (after the random rigid motion), metres.
    pub source: PointCloud,
    /// The fixed cloud, metres, in the frame of its first sensor pose.
    pub target: PointCloud,
    /// Ground truth: `p_target = target_from_source * p_source`.
    pub target_from_source: Transform,
    /// Overlap of the pair (see [`stats::overlap_ratio`]), fraction.
    pub overlap: f64,
    /// Success threshold on rotation error, degrees.
    pub re_max_deg: f64,
    /// Success threshold on translation error, metres.
    pub te_max_m: f64,
    /// Protocol voxel size, metres.
    pub voxel_m: f64,
}

/// The sub-seed of pair `index` (`SplitMix64` of the two), so each pair is independent of the
/// others and of the thread count.
#[must_use]
pub fn pair_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0x632B_E59B_D9B4_E019);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A standard normal sample (Box-Muller), from `rng`.
pub(crate) fn gauss(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A rotation uniform on SO(3) (a normalised Gaussian quaternion) and a translation uniform in
/// the cube of half side `translation_m`.
#[must_use]
pub fn random_motion(rng: &mut impl Rng, translation_m: f64) -> Transform {
    let mut q = [0.0f64; 4];
    loop {
        for c in &mut q {
            *c = gauss(rng);
        }
        let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        if n > 1e-6 {
            q = q.map(|c| c / n);
            break;
        }
    }
    let [w, x, y, z] = q;
    let rotation = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ];
    let translation = [0, 1, 2].map(|_| rng.random_range(-translation_m..=translation_m));
    Transform { rotation, translation }
}

/// A finished pair: the target in its sensor frame, the source moved by the random motion.
#[derive(Debug, Clone)]
pub(crate) struct RawPair {
    pub source: Vec<dfc_core::Point>,
    pub target: Vec<dfc_core::Point>,
    /// Ground truth, `p_target = target_from_source * p_source`.
    pub target_from_source: Transform,
    pub overlap: f64,
}

impl RawPair {
    /// Applies `motion` to a source given in its sensor frame (`target_from_sensor` maps that
    /// frame to the target) and measures the overlap at `voxel_m` on the final clouds, exactly
    /// as [`stats::overlap_ratio`] measures it on the written files.
    pub(crate) fn finish(
        source_sensor: &[dfc_core::Point],
        target: Vec<dfc_core::Point>,
        target_from_sensor: &Transform,
        motion: &Transform,
        voxel_m: f64,
    ) -> Result<Self> {
        let source: Vec<dfc_core::Point> = source_sensor.iter().map(|p| motion.apply(*p)).collect();
        let target_from_source = *target_from_sensor * motion.inverse();
        let overlap = stats::overlap_ratio(&source, &target, &target_from_source, voxel_m)?;
        Ok(Self { source, target, target_from_source, overlap })
    }
}

/// Generates pair `index` of the data set described by `options`.
///
/// # Errors
/// [`Error::Config`] for invalid options; [`Error::InvalidInput`] if no pair with an overlap in
/// the requested range was found after many tries (a range that the kind cannot produce).
pub fn generate_pair(options: &SynthOptions, index: u64) -> Result<SynthPair> {
    options.validate()?;
    let seed = pair_seed(options.seed, index);
    let range = options.overlap_range();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0005_EED0_FA11);
    let s = options.object.size_m / 0.15;
    let translation_m = match options.kind {
        Kind::Indoor => 2.0,
        Kind::Outdoor => 10.0,
        Kind::Object => 0.1 * s,
    };
    let motion = random_motion(&mut rng, translation_m);
    let (raw, re_max_deg, te_max_m, voxel_m, dataset) = match options.kind {
        Kind::Indoor => {
            let raw = indoor::generate(&options.indoor, options.noise, seed, range, &motion)?;
            let label = if raw.overlap >= 0.3 { "3dmatch" } else { "3dlomatch" };
            (raw, 15.0, 0.3, 0.05, label)
        }
        Kind::Outdoor => (
            outdoor::generate(&options.outdoor, options.noise, seed, range, &motion)?,
            5.0,
            0.6,
            0.3,
            "kitti",
        ),
        Kind::Object => (
            object::generate(&options.object, options.noise, seed, range, &motion)?,
            5.0,
            0.005 * s,
            0.002 * s,
            "object",
        ),
    };
    let RawPair { source, target, target_from_source, overlap } = raw;
    let (source, target) = (PointCloud::new(source), PointCloud::new(target));
    Ok(SynthPair {
        name: format!("{}_{index:05}", options.kind.name()),
        dataset: dataset.to_string(),
        source,
        target,
        target_from_source,
        overlap,
        re_max_deg,
        te_max_m,
        voxel_m,
    })
}

/// Generates pairs `0..count` in parallel (rayon), writes `OUT/clouds/<name>_{source,target}.ply`
/// and `OUT/pairs.tsv`, and returns the manifest rows. `on_pair` is called once per finished pair
/// (in any order), for progress reports. The files are byte-identical for equal options whatever
/// the thread count.
///
/// # Errors
/// As [`generate_pair`]; [`Error::Io`] if a file cannot be written.
pub fn write_dataset(
    options: &SynthOptions,
    count: usize,
    out: &Path,
    on_pair: &(dyn Fn(&SynthPair) + Sync),
) -> Result<Vec<PairSpec>> {
    options.validate()?;
    if count == 0 {
        return Err(Error::Config("the number of pairs must be at least 1".into()));
    }
    let clouds = out.join("clouds");
    std::fs::create_dir_all(&clouds).map_err(|e| Error::io(&clouds, e))?;
    let specs: Vec<PairSpec> = (0..count as u64)
        .into_par_iter()
        .map(|i| {
            let pair = generate_pair(options, i)?;
            let source = clouds.join(format!("{}_source.ply", pair.name));
            let target = clouds.join(format!("{}_target.ply", pair.name));
            dfc_core::io::write_ply(&source, &pair.source)?;
            dfc_core::io::write_ply(&target, &pair.target)?;
            on_pair(&pair);
            Ok(PairSpec {
                name: pair.name,
                dataset: pair.dataset,
                source,
                target,
                re_max_deg: pair.re_max_deg,
                te_max_m: pair.te_max_m,
                voxel_m: pair.voxel_m,
                target_from_source: pair.target_from_source,
            })
        })
        .collect::<Result<_>>()?;
    let manifest = out.join("pairs.tsv");
    std::fs::write(&manifest, format_pairs_tsv(&specs, out)).map_err(|e| Error::io(&manifest, e))?;
    Ok(specs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlap_parses_and_rejects() {
        assert_eq!(parse_overlap("0.1-0.3").unwrap(), (0.1, 0.3));
        for bad in ["0.5-0.2", "0.3", "a-b", "0.2-1.5", "-0.1-0.2"] {
            assert!(parse_overlap(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn random_motion_is_a_rotation() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..20 {
            let t = random_motion(&mut rng, 1.0);
            let r = t.rotation;
            let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
                - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
                + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
            assert!((det - 1.0).abs() < 1e-12);
            let id = t * t.inverse();
            assert!((id.rotation[0][0] - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn pair_seeds_differ() {
        assert_ne!(pair_seed(1, 0), pair_seed(1, 1));
        assert_ne!(pair_seed(1, 0), pair_seed(2, 0));
    }
}
