//! The rayon thread pools the wheel's work runs in, built per process so that dfc keeps working
//! in a child created by `fork()` (multiprocessing's fork start method, `ProcessPoolExecutor` on
//! Linux, PyTorch `DataLoader` workers).
//!
//! 1. A fork copies only the calling thread: a pool built before it has no threads in the child,
//!    and work sent to it waits forever. rayon's global pool cannot be rebuilt, so the wheel
//!    never uses it: every call runs its detached work in [`run`], inside a pool of its own.
//! 2. The pools are kept with the id of the process that built them. A call from another process
//!    (a forked child) finds a foreign id and builds new pools; `dfc/__init__.py` also calls
//!    [`after_fork_in_child`] from `os.register_at_fork`, so the child starts clean at once.
//! 3. A stale pool is leaked, not dropped: dropping it would signal threads that do not exist in
//!    the child, through locks that a parent thread may have held at the fork.
//! 4. Pools are cached by thread count (`dfc.register(..., threads=n)`; `None`: rayon's default,
//!    `RAYON_NUM_THREADS` or one per core), so a call spawns no threads after the first.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError, TryLockError};

use pyo3::prelude::*;
use rayon::{ThreadPool, ThreadPoolBuilder};

use crate::error::DfcError;

/// The pools of one process, by thread count (0: rayon's default).
struct Pools {
    pid: u32,
    by_threads: HashMap<usize, Arc<ThreadPool>>,
}

static POOLS: Mutex<Option<Pools>> = Mutex::new(None);

fn lock() -> MutexGuard<'static, Option<Pools>> {
    // The map holds no invariant a panic could break: a poisoned lock is still usable.
    POOLS.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Forgets the pools of another process (step 3: leaked, never dropped); keeps this process's.
fn drop_foreign(pools: &mut Option<Pools>, pid: u32) {
    if pools.as_ref().is_some_and(|p| p.pid != pid) {
        std::mem::forget(pools.take());
    }
}

/// This process's pool with `threads` threads (`None`: rayon's default), built on first use.
///
/// # Errors
/// `dfc.DfcError` if the pool's threads cannot be spawned.
fn pool(threads: Option<usize>) -> PyResult<Arc<ThreadPool>> {
    let pid = std::process::id();
    let key = threads.unwrap_or(0);
    {
        let mut pools = lock();
        drop_foreign(&mut pools, pid);
        if let Some(p) = pools.as_ref().and_then(|p| p.by_threads.get(&key)) {
            return Ok(Arc::clone(p));
        }
    }
    // Built outside the lock, which is only ever held for a lookup: a fork while another thread
    // builds a pool cannot leave the child waiting on it.
    let built = ThreadPoolBuilder::new()
        .num_threads(key)
        // `dfc-i` in the default pool, `dfc-i/n` in a pool of n threads (`threads=n`).
        .thread_name(move |i| if key == 0 { format!("dfc-{i}") } else { format!("dfc-{i}/{key}") })
        .build()
        .map_err(|e| DfcError::new_err(format!("cannot start dfc's worker threads: {e}")))?;
    let mut pools = lock();
    drop_foreign(&mut pools, pid);
    let pools = pools.get_or_insert_with(|| Pools { pid, by_threads: HashMap::new() });
    // Another thread may have built the same pool meanwhile: keep the first.
    Ok(Arc::clone(pools.by_threads.entry(key).or_insert_with(|| Arc::new(built))))
}

/// Runs `work` with the GIL released, inside this process's pool of `threads` threads (`None`:
/// rayon's default): every parallel loop of dfc-core within `work` runs on that pool.
///
/// # Errors
/// `dfc.DfcError` if the pool cannot be built; `work`'s own errors are in its return value.
pub fn run<T: Send>(py: Python<'_>, threads: Option<usize>, work: impl FnOnce() -> T + Send) -> PyResult<T> {
    let pool = pool(threads)?;
    Ok(py.detach(|| pool.install(work)))
}

/// Marks the pools as unusable in a child just forked (`os.register_at_fork(after_in_child=...)`
/// in `dfc/__init__.py`): the next call builds new ones. Internal: not part of the API.
#[pyfunction]
#[pyo3(name = "_after_fork_in_child")]
pub fn after_fork_in_child() {
    // In the child only the forking thread exists, so the lock is free unless that thread held
    // it (for a map lookup, step 1 of `pool`); then there is nothing this hook can do.
    let pools = match POOLS.try_lock() {
        Ok(g) => Some(g),
        Err(TryLockError::Poisoned(e)) => Some(e.into_inner()),
        Err(TryLockError::WouldBlock) => None,
    };
    if let Some(mut pools) = pools {
        std::mem::forget(pools.take());
    }
}
