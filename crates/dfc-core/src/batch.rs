//! Batch registration: many independent pairs, each cloud described once.
//!
//! `dfc batch` and the Python `register_many` register a list of pairs whose clouds repeat (a
//! scene's fragments paired several ways, a map against many scans). Every pair gets exactly the
//! [`Registration`] that [`Registrar::register`] returns for it alone (bit for bit: a test), but
//! a cloud used by several pairs is read, downsampled, given normals and FPFH once
//! ([`Registrar::describe`]) and matched from that description
//! ([`Registrar::register_described`], ICP always, as `register`). The jobs run a window at a
//! time, in order:
//!
//! 1. The window's clouds not seen before are loaded (in parallel) and summarised: point count,
//!    `origin_m` and centroid, what a pair's plan needs once the cloud itself is dropped.
//! 2. Each job's plan: its working origin (`register`'s rule: zero near zero, else the target's
//!    centroid in whole metres), then its voxel size: the job's, the registrar's configured one,
//!    or one chosen from the larger cloud ([`Registrar::voxel_size`], computed once per cloud,
//!    registrar and origin).
//! 3. The descriptions the plans need that are not kept from an earlier window: the clouds are
//!    loaded again where needed and described in parallel, keyed by cloud, registrar, voxel size
//!    and origin.
//! 4. The window's pairs are registered in parallel; each result goes to the caller in job order
//!    as soon as every earlier job's has.
//! 5. A cloud's descriptions are dropped once no later job uses the cloud, so memory holds the
//!    window's clouds and those a later job still needs (in a manifest where each cloud's pairs
//!    are near each other, a few windows' worth; in an every-pair-of-N manifest, all N).
//!
//! The results do not depend on the number of threads or on the window size: each registration
//! is deterministic, and descriptions are keyed by everything they depend on.

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use rayon::prelude::*;

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::pipeline::{
    Described, IcpWhen, Registrar, Registration, Search, working_origin_of, world_centroid,
};

/// One pair of a batch: indices into the batch's clouds and registrars.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchJob {
    /// The cloud to move.
    pub source: usize,
    /// The fixed cloud.
    pub target: usize,
    /// The voxel size for this pair, metres; `None`: the registrar's configured one, or one
    /// chosen from the clouds.
    pub voxel_size_m: Option<f64>,
    /// Which of the batch's registrars registers it.
    pub registrar: usize,
}

/// The result of one job of a batch.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchResult {
    /// The registration, as [`Registrar::register`] returns it for the pair alone. Its stage
    /// timings count each of the two clouds' descriptions in full (also when an earlier job made
    /// it), so `timings.total_ms` is the work of registering the pair alone, not the wall time
    /// the batch spent on it.
    pub registration: Registration,
    /// Time spent reading the two clouds, milliseconds (the first time each was read).
    pub load_ms: f64,
}

/// Where a batch's clouds come from: `count` clouds, cloud `k` read by `load(k)` (called again
/// when a cloud dropped from memory is needed again) and named `label(k)` in error messages.
pub struct CloudSource<'a> {
    /// Number of clouds.
    pub count: usize,
    /// Reads cloud `k`.
    pub load: &'a (dyn Fn(usize) -> Result<Arc<PointCloud>> + Sync),
    /// Names cloud `k` in error messages (a path, or where an array came from).
    pub label: &'a (dyn Fn(usize) -> String + Sync),
}

/// The default window: four jobs per worker thread, at least 16.
#[must_use]
pub fn default_window_pairs() -> usize {
    (4 * rayon::current_num_threads()).max(16)
}

/// Registers every job of `jobs` (see the module documentation). `on_done(k, result)` receives
/// job `k`'s result, in job order, each as soon as the jobs before it are done; an error it
/// returns stops the batch (jobs already running finish, no new one starts) and is returned.
/// `on_done` runs on a worker thread while holding a lock: it must not start parallel work.
/// `window_pairs` is the number of jobs per window (`None`: [`default_window_pairs`]).
///
/// A job whose clouds cannot be read or registered gets an `Err` (the same error for every job
/// of a cloud that cannot be read); the batch goes on with the others.
///
/// # Errors
/// The first error `on_done` returned.
pub fn register_batch<F, E>(
    registrars: &[Registrar],
    clouds: &CloudSource<'_>,
    jobs: &[BatchJob],
    window_pairs: Option<usize>,
    on_done: F,
) -> std::result::Result<(), E>
where
    F: FnMut(usize, Result<BatchResult>) -> std::result::Result<(), E> + Send,
    E: Send,
{
    let window = window_pairs.unwrap_or_else(default_window_pairs).max(1);
    let mut state = State::new(registrars, clouds, jobs);
    let out = Mutex::new(Output { on_done, next: 0, pending: BTreeMap::new(), error: None });
    for (w, chunk) in jobs.chunks(window).enumerate() {
        if out.lock().unwrap_or_else(PoisonError::into_inner).error.is_some() {
            break;
        }
        let first = w * window;
        let plans = state.prepare(chunk);
        let ready = &state;
        chunk.par_iter().zip(plans).enumerate().for_each(|(i, (job, plan))| {
            let stopped = out.lock().unwrap_or_else(PoisonError::into_inner).error.is_some();
            let result = if stopped {
                Err(Error::InvalidInput("batch stopped".into()))
            } else {
                plan.and_then(|p| ready.register(job, &p))
            };
            out.lock().unwrap_or_else(PoisonError::into_inner).deliver(first + i, result);
        });
        state.release(chunk);
    }
    let out = out.into_inner().unwrap_or_else(PoisonError::into_inner);
    out.error.map_or(Ok(()), Err)
}

/// The in-order hand-over of results to the caller.
struct Output<F, E> {
    on_done: F,
    next: usize,
    pending: BTreeMap<usize, Result<BatchResult>>,
    error: Option<E>,
}

impl<F, E> Output<F, E>
where
    F: FnMut(usize, Result<BatchResult>) -> std::result::Result<(), E>,
{
    fn deliver(&mut self, k: usize, result: Result<BatchResult>) {
        self.pending.insert(k, result);
        while let Some(r) = self.pending.remove(&self.next) {
            if self.error.is_none()
                && let Err(e) = (self.on_done)(self.next, r)
            {
                self.error = Some(e);
            }
            self.next += 1;
        }
    }
}

/// What a job's plan keeps of a cloud once the cloud itself is dropped.
#[derive(Debug, Clone, Copy)]
struct Summary {
    len: usize,
    origin_m: [f64; 3],
    centroid_m: [f64; 3],
    load_ms: f64,
}

/// Everything a description depends on besides the configuration's fixed parts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct Key {
    cloud: usize,
    registrar: usize,
    voxel_bits: u64,
    origin_bits: [u64; 3],
}

/// A job's plan: the working origin, the voxel size and whether it was chosen from the clouds.
#[derive(Debug, Clone, Copy)]
struct Plan {
    origin_m: [f64; 3],
    voxel_size_m: f64,
    voxel_auto: bool,
}

impl Plan {
    fn key(&self, cloud: usize, registrar: usize) -> Key {
        Key {
            cloud,
            registrar,
            voxel_bits: self.voxel_size_m.to_bits(),
            origin_bits: self.origin_m.map(f64::to_bits),
        }
    }
}

type Shared<T> = Arc<Result<T>>;

struct State<'a> {
    registrars: &'a [Registrar],
    clouds: &'a CloudSource<'a>,
    summaries: Vec<Option<Shared<Summary>>>,
    /// Per cloud, the jobs after the current window that still use it.
    remaining: Vec<usize>,
    /// Automatic voxel sizes by (cloud, registrar, origin).
    auto_voxel: HashMap<(usize, usize, [u64; 3]), Shared<f64>>,
    described: HashMap<Key, Shared<Described>>,
}

/// A copy of `e` for every job it concerns (errors hold an `io::Error`, which is not `Clone`).
fn duplicate(e: &Error) -> Error {
    match e {
        Error::Io { path, error } => Error::Io {
            path: path.clone(),
            error: error.raw_os_error().map_or_else(
                || std::io::Error::new(error.kind(), error.to_string()),
                std::io::Error::from_raw_os_error,
            ),
        },
        Error::Format { path, message } => Error::Format { path: path.clone(), message: message.clone() },
        Error::UnknownFormat { path } => Error::UnknownFormat { path: path.clone() },
        Error::UnknownOutputFormat { path, extension } => {
            Error::UnknownOutputFormat { path: path.clone(), extension: extension.clone() }
        }
        Error::InvalidInput(m) => Error::InvalidInput(m.clone()),
        Error::Config(m) => Error::Config(m.clone()),
        Error::Model { path, message } => Error::Model { path: path.clone(), message: message.clone() },
        Error::Runtime(m) => Error::Runtime(m.clone()),
    }
}

fn shared<T>(r: &Shared<T>) -> Result<&T> {
    r.as_ref().as_ref().map_err(duplicate)
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// `cloud` in the working frame `origin_m` (unchanged when it is already there, as
/// `Registrar::register` leaves it).
fn in_frame(cloud: &PointCloud, origin_m: [f64; 3]) -> std::borrow::Cow<'_, PointCloud> {
    if cloud.origin_m == origin_m {
        std::borrow::Cow::Borrowed(cloud)
    } else {
        std::borrow::Cow::Owned(cloud.relative_to(origin_m))
    }
}

impl<'a> State<'a> {
    fn new(registrars: &'a [Registrar], clouds: &'a CloudSource<'a>, jobs: &'a [BatchJob]) -> Self {
        let mut remaining = vec![0usize; clouds.count];
        for j in jobs {
            for c in [j.source, j.target] {
                if let Some(r) = remaining.get_mut(c) {
                    *r += 1;
                }
            }
        }
        Self {
            registrars,
            clouds,
            summaries: vec![None; clouds.count],
            remaining,
            auto_voxel: HashMap::new(),
            described: HashMap::new(),
        }
    }

    fn check(&self, job: &BatchJob) -> Result<()> {
        let n = self.clouds.count;
        if job.source >= n || job.target >= n || job.registrar >= self.registrars.len() {
            return Err(Error::InvalidInput(format!(
                "batch job refers to cloud {} / {} of {n} or registrar {} of {}",
                job.source,
                job.target,
                job.registrar,
                self.registrars.len()
            )));
        }
        if let Some(v) = job.voxel_size_m
            && !(v.is_finite() && v > 0.0)
        {
            return Err(Error::InvalidInput(format!(
                "the voxel size must be a positive number of metres, got {v}"
            )));
        }
        Ok(())
    }

    /// Loads the clouds of `ids` that `raw` lacks, in parallel.
    fn load(
        &self,
        raw: &mut HashMap<usize, Shared<(Arc<PointCloud>, f64)>>,
        ids: impl IntoIterator<Item = usize>,
    ) {
        let mut want: Vec<usize> = ids.into_iter().filter(|c| !raw.contains_key(c)).collect();
        want.sort_unstable();
        want.dedup();
        let loaded: Vec<_> = want
            .par_iter()
            .map(|&c| {
                let t = Instant::now();
                (c, Arc::new((self.clouds.load)(c).map(|cloud| (cloud, ms(t)))))
            })
            .collect();
        raw.extend(loaded);
    }

    /// Steps 1 to 3 of the module documentation for the window `chunk`: the plan of every job,
    /// its clouds described.
    fn prepare(&mut self, chunk: &[BatchJob]) -> Vec<Result<Plan>> {
        let mut raw = HashMap::new();
        let valid: Vec<bool> = chunk.iter().map(|j| self.check(j).is_ok()).collect();
        let clouds_of = |pick: &dyn Fn(&BatchJob) -> bool| -> Vec<usize> {
            chunk
                .iter()
                .zip(&valid)
                .filter(|(j, ok)| **ok && pick(j))
                .flat_map(|(j, _)| [j.source, j.target])
                .collect()
        };
        // 1. Summaries of the clouds not seen before.
        let unseen =
            clouds_of(&|_| true).into_iter().filter(|&c| self.summaries[c].is_none()).collect::<Vec<_>>();
        self.load(&mut raw, unseen.iter().copied());
        for c in unseen {
            let s = match raw[&c].as_ref() {
                Ok((cloud, load_ms)) => Ok(Summary {
                    len: cloud.len(),
                    origin_m: cloud.origin_m,
                    centroid_m: world_centroid(cloud),
                    load_ms: *load_ms,
                }),
                Err(e) => Err(duplicate(e)),
            };
            self.summaries[c] = Some(Arc::new(s));
        }
        // 2. Origins, then the automatic voxel sizes still unknown.
        let summary = |c: usize| -> Result<Summary> {
            self.summaries[c].as_ref().map_or_else(
                || Err(Error::InvalidInput(format!("cloud {c} was not loaded"))),
                |s| shared(s).copied(),
            )
        };
        let origins: Vec<Result<[f64; 3]>> = chunk
            .iter()
            .zip(&valid)
            .map(|(j, ok)| {
                if !ok {
                    return self.check(j).map(|()| [0.0; 3]);
                }
                let (s, t) = (summary(j.source)?, summary(j.target)?);
                Ok(working_origin_of(t.centroid_m, s.origin_m == [0.0; 3] && t.origin_m == [0.0; 3]))
            })
            .collect();
        // The cloud an automatic voxel comes from: the larger one (the source on a tie), as
        // `Registrar::voxel_size`.
        let auto_of = |j: &BatchJob, origin: &[f64; 3]| -> Option<(usize, usize, [u64; 3])> {
            let fixed = j.voxel_size_m.or(self.registrars[j.registrar].config().preprocess.voxel_size_m);
            if fixed.is_some() {
                return None;
            }
            let (s, t) = (summary(j.source).ok()?, summary(j.target).ok()?);
            let big = if s.len >= t.len { j.source } else { j.target };
            Some((big, j.registrar, origin.map(f64::to_bits)))
        };
        let mut auto_keys: Vec<_> = chunk
            .iter()
            .zip(&origins)
            .filter_map(|(j, o)| o.as_ref().ok().and_then(|o| auto_of(j, o)))
            .filter(|k| !self.auto_voxel.contains_key(k))
            .collect();
        auto_keys.sort_unstable();
        auto_keys.dedup();
        self.load(&mut raw, auto_keys.iter().map(|k| k.0));
        let voxels: Vec<_> = auto_keys
            .par_iter()
            .map(|&(c, r, o)| {
                let v = shared(&raw[&c]).and_then(|(cloud, _)| {
                    let cloud = in_frame(cloud, o.map(f64::from_bits));
                    self.registrars[r].voxel_size(&cloud, &cloud).map(|(v, _)| v)
                });
                ((c, r, o), Arc::new(v))
            })
            .collect();
        self.auto_voxel.extend(voxels);
        let plans: Vec<Result<Plan>> = chunk
            .iter()
            .zip(origins)
            .map(|(j, origin)| {
                let origin_m = origin?;
                let (voxel_size_m, voxel_auto) = match auto_of(j, &origin_m) {
                    None => (
                        j.voxel_size_m
                            .or(self.registrars[j.registrar].config().preprocess.voxel_size_m)
                            .unwrap_or(f64::NAN),
                        false,
                    ),
                    Some(k) => (*shared(&self.auto_voxel[&k])?, true),
                };
                Ok(Plan { origin_m, voxel_size_m, voxel_auto })
            })
            .collect();
        // 3. The descriptions not kept from an earlier window.
        let mut keys: Vec<Key> = chunk
            .iter()
            .zip(&plans)
            .filter_map(|(j, p)| p.as_ref().ok().map(|p| (j, *p)))
            .flat_map(|(j, p)| [p.key(j.source, j.registrar), p.key(j.target, j.registrar)])
            .filter(|k| !self.described.contains_key(k))
            .collect();
        keys.sort_unstable_by_key(|k| (k.cloud, k.registrar, k.voxel_bits, k.origin_bits));
        keys.dedup();
        self.load(&mut raw, keys.iter().map(|k| k.cloud));
        let described: Vec<_> = keys
            .par_iter()
            .map(|k| {
                let d = shared(&raw[&k.cloud]).and_then(|(cloud, _)| {
                    let cloud = in_frame(cloud, k.origin_bits.map(f64::from_bits));
                    self.registrars[k.registrar].describe(
                        &cloud,
                        f64::from_bits(k.voxel_bits),
                        &(self.clouds.label)(k.cloud),
                    )
                });
                (*k, Arc::new(d))
            })
            .collect();
        self.described.extend(described);
        plans
    }

    /// Step 4: one job, its clouds described.
    fn register(&self, job: &BatchJob, plan: &Plan) -> Result<BatchResult> {
        let get = |c: usize| -> Result<&Described> {
            self.described.get(&plan.key(c, job.registrar)).map_or_else(
                || Err(Error::InvalidInput(format!("cloud {c} was not described"))),
                |d| shared(d),
            )
        };
        let (source, target) = (get(job.source)?, get(job.target)?);
        let mut r = self.registrars[job.registrar].register_described(
            source,
            target,
            IcpWhen::Always,
            Search::Configured,
        )?;
        r.voxel_auto = plan.voxel_auto;
        // The descriptions' stages count in the pair's total, as in `Registrar::register`.
        r.timings.total_ms += source.timings.total_ms + target.timings.total_ms;
        let load = |c: usize| {
            self.summaries[c].as_ref().and_then(|s| s.as_ref().as_ref().ok()).map_or(0.0, |s| s.load_ms)
        };
        let load_ms =
            if job.source == job.target { load(job.source) } else { load(job.source) + load(job.target) };
        Ok(BatchResult { registration: r, load_ms })
    }

    /// Step 5: the clouds no later job uses are dropped.
    fn release(&mut self, chunk: &[BatchJob]) {
        for j in chunk {
            for c in [j.source, j.target] {
                if let Some(r) = self.remaining.get_mut(c) {
                    *r = r.saturating_sub(1);
                }
            }
        }
        let remaining = &self.remaining;
        self.described.retain(|k, _| remaining[k.cloud] > 0);
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicUsize, Ordering};

    use super::*;
    use crate::geometry::Transform;
    use crate::{Config, Preset};

    /// Points on three perpendicular wavy walls (the crate example's scan), moved by `t`.
    fn walls(t: &Transform) -> PointCloud {
        let mut pts = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                let (a, b) = (i as f32 * 0.05, j as f32 * 0.05);
                let w = 0.05 * (5.0 * a).sin() * (4.0 * b).cos();
                for p in [[a, b, w], [a, w, b], [w, a, b]] {
                    pts.push(t.apply(p));
                }
            }
        }
        PointCloud::new(pts)
    }

    fn registrar() -> Registrar {
        let mut c = Config::preset(Preset::Indoor);
        c.preprocess.voxel_size_m = Some(0.05);
        Registrar::new(c).unwrap()
    }

    #[test]
    fn unreadable_clouds_fail_their_pairs_only_and_every_cloud_is_read_once() {
        let clouds: Vec<Arc<PointCloud>> = [0.0, 0.3, 0.6]
            .iter()
            .map(|&a| Arc::new(walls(&Transform::from_axis_angle([0.1, 1.0, 0.2], a, [0.1, -0.2, a]))))
            .collect();
        let reads: Vec<AtomicUsize> = (0..4).map(|_| AtomicUsize::new(0)).collect();
        let load = |k: usize| {
            reads[k].fetch_add(1, Ordering::Relaxed);
            clouds.get(k).cloned().ok_or_else(|| {
                Error::io(format!("missing_{k}.ply"), std::io::Error::from(std::io::ErrorKind::NotFound))
            })
        };
        let label = |k: usize| format!("cloud {k}");
        let source = CloudSource { count: 4, load: &load, label: &label };
        let job = |source, target| BatchJob { source, target, voxel_size_m: None, registrar: 0 };
        let jobs = [job(1, 0), job(3, 0), job(2, 1), job(0, 3), job(2, 0), job(9, 0), job(1, 0)];
        let registrars = [registrar()];
        let mut got = Vec::new();
        let r: std::result::Result<(), ()> = register_batch(&registrars, &source, &jobs, Some(2), |k, r| {
            got.push((k, r));
            Ok(())
        });
        assert!(r.is_ok());
        assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), (0..jobs.len()).collect::<Vec<_>>());
        for (k, r) in &got {
            match k {
                1 | 3 => {
                    let e = r.as_ref().unwrap_err().to_string();
                    assert!(e.contains("missing_3.ply") && e.contains("cannot access"), "{e}");
                }
                5 => assert!(r.as_ref().unwrap_err().to_string().contains("refers to cloud 9"), "{r:?}"),
                _ => {
                    let b = r.as_ref().unwrap();
                    assert!(b.registration.verified, "job {k}: {:?}", b.registration.reason);
                }
            }
        }
        // Every cloud read once (the missing one tried once), though used by several windows.
        assert!(reads.iter().all(|n| n.load(Ordering::Relaxed) == 1), "{reads:?}");
        // Jobs 0 and 6 are the same pair: the same result.
        let same = |k: usize| {
            let mut r = got[k].1.as_ref().unwrap().registration.clone();
            r.timings = crate::pipeline::Timings::default();
            r
        };
        assert_eq!(same(0), same(6));
    }

    #[test]
    fn an_error_of_the_caller_stops_the_batch() {
        let cloud = Arc::new(walls(&Transform::IDENTITY));
        let load = |_: usize| Ok(Arc::clone(&cloud));
        let label = |k: usize| format!("cloud {k}");
        let source = CloudSource { count: 1, load: &load, label: &label };
        let jobs = vec![BatchJob { source: 0, target: 0, voxel_size_m: None, registrar: 0 }; 6];
        let mut calls = 0;
        let r = register_batch(&[registrar()], &source, &jobs, Some(2), |k, _| {
            calls += 1;
            if k == 1 { Err("disk full") } else { Ok(()) }
        });
        assert_eq!(r, Err("disk full"));
        assert_eq!(calls, 2, "no result is handed over after the error");
    }
}
