//! A small pool of spinning helper threads for the batch-1 inference kernels.
//!
//! A batch-1 policy call is a chain of a few hundred products of 20–200 µs each (the U-Net's
//! convolutions and Linear layers at one sample). Handing each to rayon costs a wake-up of a
//! sleeping worker per call: measured on this project's 2-core machine, the batch-1 U-Net ran no
//! faster on two threads than on one, with a quarter of its time in the kernel's scheduler
//! (`sched_yield`, futex wake-ups). Here the helpers keep spinning for [`SPIN`] after each job,
//! so the next product of the same call finds them awake; after that they sleep until a job
//! arrives.
//!
//! [`for_each_task`] runs `f(0) … f(n − 1)` on the calling thread and the helpers, each index
//! exactly once; which thread runs which index is not fixed, so `f` must write disjoint outputs
//! per index (results then do not depend on the schedule). There are `RAYON_NUM_THREADS − 1`
//! helpers (else one fewer than the available parallelism; none with `RAYON_NUM_THREADS=1`),
//! started on first use; callers decide from the current rayon pool's size whether to split. One job runs at a time: a call that finds the pool busy (another thread's job, or a call
//! from inside a task) runs its tasks on its own thread, in order.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, AtomicUsize, Ordering::SeqCst};
use std::sync::{Mutex, OnceLock};
use std::thread::Thread;
use std::time::{Duration, Instant};

/// How long a helper keeps spinning for the next job after one ends.
pub const SPIN: Duration = Duration::from_micros(50);

/// One published job: the task function and its counters (lives on the caller's stack).
struct Job<'a> {
    f: &'a (dyn Fn(usize) + Sync),
    n: usize,
    next: AtomicUsize,
    done: AtomicUsize,
    panicked: AtomicBool,
}

impl Job<'_> {
    /// Claims and runs tasks until none is left.
    fn work(&self) {
        loop {
            let i = self.next.fetch_add(1, SeqCst);
            if i >= self.n {
                return;
            }
            if catch_unwind(AssertUnwindSafe(|| (self.f)(i))).is_err() {
                self.panicked.store(true, SeqCst);
            }
            self.done.fetch_add(1, SeqCst);
        }
    }
}

struct Pool {
    /// Odd while a job is published; each publication and each closing adds one.
    seq: AtomicU64,
    /// The published job (type-erased `*const Job`).
    job: AtomicPtr<()>,
    /// Helpers currently looking at the published job.
    refs: AtomicUsize,
    /// Helpers asleep (or about to be).
    sleeping: AtomicUsize,
    /// Serialises callers.
    busy: Mutex<()>,
    helpers: Vec<Thread>,
}

thread_local! {
    /// Set on the pool's helpers and inside tasks: nested calls run inline.
    static INSIDE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn pool() -> &'static Pool {
    static POOL: OnceLock<&'static Pool> = OnceLock::new();
    POOL.get_or_init(|| {
        // As many threads as rayon's global pool would have (RAYON_NUM_THREADS, else the
        // available parallelism), the caller being one of them; not the current pool's size,
        // which may be a one-thread pool of a training shard or a test.
        let threads = std::env::var("RAYON_NUM_THREADS")
            .ok()
            .and_then(|v| v.trim().parse::<usize>().ok())
            .filter(|&n| n > 0)
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        let count = threads.saturating_sub(1);
        // Helpers need the pool's address before the pool (with their handles) exists: start
        // them parked on a handle cell, then publish the pool.
        let cell: &'static OnceLock<&'static Pool> = Box::leak(Box::new(OnceLock::new()));
        let mut helpers = Vec::with_capacity(count);
        for i in 0..count {
            let spawned = std::thread::Builder::new()
                .name(format!("poco-spin-{i}"))
                .spawn(move || {
                    let pool = loop {
                        if let Some(p) = cell.get() {
                            break *p;
                        }
                        std::thread::park();
                    };
                    helper(pool);
                });
            match spawned {
                Ok(h) => helpers.push(h.thread().clone()),
                // Without a helper the calls still run, on the caller alone.
                Err(_) => break,
            }
        }
        let p: &'static Pool = Box::leak(Box::new(Pool {
            seq: AtomicU64::new(0),
            job: AtomicPtr::new(std::ptr::null_mut()),
            refs: AtomicUsize::new(0),
            sleeping: AtomicUsize::new(0),
            busy: Mutex::new(()),
            helpers,
        }));
        let _ = cell.set(p);
        for t in &p.helpers {
            t.unpark();
        }
        p
    })
}

fn helper(pool: &'static Pool) -> ! {
    INSIDE.with(|c| c.set(true));
    let mut seen = 0u64;
    let mut idle_since = Instant::now();
    let mut spins = 0u64;
    loop {
        let s = pool.seq.load(SeqCst);
        if s % 2 == 1 && s != seen {
            pool.refs.fetch_add(1, SeqCst);
            // Still the same job? Then the caller waits for `refs` to drop before it returns.
            if pool.seq.load(SeqCst) == s {
                // SAFETY: the job stays alive while `seq == s` was observed after taking a ref
                // (the caller closes the job, then waits until `refs` is zero, then returns).
                let job = unsafe { &*(pool.job.load(SeqCst) as *const Job<'_>) };
                job.work();
            }
            pool.refs.fetch_sub(1, SeqCst);
            seen = s;
            idle_since = Instant::now();
            continue;
        }
        spins += 1;
        // The clock only every 64 spins (a vDSO call is ~20 ns, a spin-loop hint ~1 ns).
        if !spins.is_multiple_of(64) || idle_since.elapsed() < SPIN {
            std::hint::spin_loop();
            continue;
        }
        pool.sleeping.fetch_add(1, SeqCst);
        // Re-check after announcing the sleep: a job published before the announcement is
        // seen here; one published after it unparks this thread.
        let s = pool.seq.load(SeqCst);
        if !(s % 2 == 1 && s != seen) {
            std::thread::park_timeout(Duration::from_millis(100));
        }
        pool.sleeping.fetch_sub(1, SeqCst);
        idle_since = Instant::now();
    }
}

/// Runs `f(i)` for every `i < n`, spread over the calling thread and the pool's helpers, and
/// returns when all have finished (see the module docs). A panic in a task is re-raised here
/// after every task has run.
pub fn for_each_task(n: usize, f: &(dyn Fn(usize) + Sync)) {
    if n == 0 {
        return;
    }
    let inline = || {
        for i in 0..n {
            f(i);
        }
    };
    if n == 1 || INSIDE.with(|c| c.get()) {
        return inline();
    }
    let pool = pool();
    if pool.helpers.is_empty() {
        return inline();
    }
    // A caller that re-raised a task's panic poisoned the lock; the pool itself is intact.
    let guard = match pool.busy.try_lock() {
        Ok(g) => g,
        Err(std::sync::TryLockError::Poisoned(p)) => p.into_inner(),
        Err(std::sync::TryLockError::WouldBlock) => return inline(),
    };
    let job = Job {
        f,
        n,
        next: AtomicUsize::new(0),
        done: AtomicUsize::new(0),
        panicked: AtomicBool::new(false),
    };
    pool.job.store(&job as *const Job<'_> as *mut (), SeqCst);
    pool.seq.fetch_add(1, SeqCst);
    if pool.sleeping.load(SeqCst) > 0 {
        for t in &pool.helpers {
            t.unpark();
        }
    }
    INSIDE.with(|c| c.set(true));
    job.work();
    INSIDE.with(|c| c.set(false));
    while job.done.load(SeqCst) < n {
        std::hint::spin_loop();
    }
    pool.seq.fetch_add(1, SeqCst);
    while pool.refs.load(SeqCst) > 0 {
        std::hint::spin_loop();
    }
    if job.panicked.load(SeqCst) {
        drop(guard);
        panic!("a task of poco_tensor::spin::for_each_task panicked");
    }
}

/// A mutable slice's base pointer, shared by tasks that write disjoint chunks of it.
struct Chunks<T>(*mut T);
// SAFETY: every task writes only its own chunk (see `for_each_chunk_mut`).
unsafe impl<T: Send> Send for Chunks<T> {}
// SAFETY: as above.
unsafe impl<T: Send> Sync for Chunks<T> {}

impl<T> Chunks<T> {
    fn get(&self) -> *mut T {
        self.0
    }
}

/// `f(i, chunk_i)` for every `step`-long chunk of `data` (the last one may be shorter), as
/// [`for_each_task`]: `data.par_chunks_mut(step).enumerate().for_each(f)` on the spinning
/// helpers.
pub fn for_each_chunk_mut<T: Send>(
    data: &mut [T],
    step: usize,
    f: &(dyn Fn(usize, &mut [T]) + Sync),
) {
    let (len, step) = (data.len(), step.max(1));
    let base = Chunks(data.as_mut_ptr());
    for_each_task(len.div_ceil(step), &|i| {
        let (a, b) = (i * step, ((i + 1) * step).min(len));
        // SAFETY: chunk i is `data[a..b]`, disjoint from every other task's, and `data` is
        // borrowed mutably for the whole call.
        let chunk = unsafe { std::slice::from_raw_parts_mut(base.get().add(a), b - a) };
        f(i, chunk);
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU32;

    #[test]
    fn every_index_runs_exactly_once_across_many_jobs() {
        for n in [0usize, 1, 2, 3, 7, 64, 1000] {
            for _ in 0..50 {
                let hits: Vec<AtomicU32> = (0..n).map(|_| AtomicU32::new(0)).collect();
                for_each_task(n, &|i| {
                    hits[i].fetch_add(1, SeqCst);
                });
                assert!(hits.iter().all(|h| h.load(SeqCst) == 1), "n = {n}");
            }
        }
    }

    #[test]
    fn callers_on_several_threads_and_nested_calls_all_complete() {
        let total = AtomicUsize::new(0);
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| {
                    for _ in 0..200 {
                        for_each_task(5, &|_| {
                            // A nested call runs inline on this task's thread.
                            for_each_task(3, &|_| {
                                total.fetch_add(1, SeqCst);
                            });
                        });
                    }
                });
            }
        });
        assert_eq!(total.load(SeqCst), 4 * 200 * 5 * 3);
    }

    #[test]
    fn a_job_after_the_helpers_fell_asleep_still_runs_everywhere() {
        for_each_task(4, &|_| {});
        std::thread::sleep(SPIN * 4);
        let hits: Vec<AtomicU32> = (0..16).map(|_| AtomicU32::new(0)).collect();
        for_each_task(16, &|i| {
            hits[i].fetch_add(1, SeqCst);
        });
        assert!(hits.iter().all(|h| h.load(SeqCst) == 1));
    }

    #[test]
    fn helpers_take_part_when_there_is_more_than_one_core() {
        if pool().helpers.is_empty() {
            return; // one core (or RAYON_NUM_THREADS=1): every call runs on its caller
        }
        let me = std::thread::current().id();
        let elsewhere = AtomicUsize::new(0);
        // Other tests may hold the pool meanwhile (this test's calls then run inline); over
        // jobs of tasks that take a few microseconds each, for up to 10 s, some must run on a
        // helper.
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(10) {
            for_each_task(16, &|_| {
                let t = Instant::now();
                while t.elapsed() < Duration::from_micros(20) {
                    std::hint::spin_loop();
                }
                if std::thread::current().id() != me {
                    elsewhere.fetch_add(1, SeqCst);
                }
            });
            if elsewhere.load(SeqCst) > 0 {
                break;
            }
        }
        assert!(elsewhere.load(SeqCst) > 0, "no task ran on a helper");
    }

    #[test]
    fn chunks_cover_the_slice_once_with_their_indices() {
        for (len, step) in [(0usize, 3usize), (10, 3), (12, 4), (5, 8), (1000, 7)] {
            let mut v = vec![usize::MAX; len];
            for_each_chunk_mut(&mut v, step, &|i, c| {
                for (j, x) in c.iter_mut().enumerate() {
                    *x = i * step + j;
                }
            });
            assert!(v.iter().enumerate().all(|(i, &x)| x == i), "{len} {step}");
        }
    }

    #[test]
    fn a_panicking_task_is_reported_after_the_others_ran() {
        let ran = AtomicUsize::new(0);
        let r = catch_unwind(AssertUnwindSafe(|| {
            for_each_task(8, &|i| {
                ran.fetch_add(1, SeqCst);
                assert!(i != 3, "task 3 fails");
            })
        }));
        assert!(r.is_err());
        assert_eq!(ran.load(SeqCst), 8);
        // The pool still works afterwards (on its helpers too: see the test above).
        let hits = AtomicUsize::new(0);
        for_each_task(8, &|_| {
            hits.fetch_add(1, SeqCst);
        });
        assert_eq!(hits.load(SeqCst), 8);
    }
}
