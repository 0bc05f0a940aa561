//! Op-level time profile of forward and backward passes, and the allocator setting for
//! training.
//!
//! Set `POCO_PROFILE_OPS=1` in the environment (read once, at the first op) and every op that
//! records a backward closure adds to a per-op-name table: its forward time (measured as the
//! time since the previous recorded op ended on the same thread, so glue code between ops is
//! charged to the op that follows it) and the time of its backward closure. [`report`] returns
//! the table sorted by total time; [`reset`] clears it. With the variable unset, the cost is one
//! relaxed atomic load per op.
//!
//! Only ops that track gradients are seen (inference under [`no_grad`](crate::no_grad) records
//! nothing), and the forward figure of an op includes whatever ran since the previous op on
//! that thread (batch assembly before the first op, for example).

use std::cell::Cell;
use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU8, Ordering};
use std::time::Instant;

/// 0 = not read yet, 1 = off, 2 = on.
static STATE: AtomicU8 = AtomicU8::new(0);
static TABLE: Mutex<Option<HashMap<&'static str, OpTime>>> = Mutex::new(None);

thread_local! {
    static LAST: Cell<Option<Instant>> = const { Cell::new(None) };
}

/// Accumulated time of one op name.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct OpTime {
    /// Forward calls recorded.
    pub calls: u64,
    /// Seconds of forward time.
    pub forward_s: f64,
    /// Seconds inside the op's backward closure.
    pub backward_s: f64,
}

/// Whether profiling is on (`POCO_PROFILE_OPS` set to anything but `0` or empty).
pub fn enabled() -> bool {
    match STATE.load(Ordering::Relaxed) {
        1 => false,
        2 => true,
        _ => {
            let on = std::env::var("POCO_PROFILE_OPS").is_ok_and(|v| !v.is_empty() && v != "0");
            STATE.store(if on { 2 } else { 1 }, Ordering::Relaxed);
            on
        }
    }
}

/// Switches profiling on or off for the whole process, overriding `POCO_PROFILE_OPS`.
pub fn set_enabled(on: bool) {
    STATE.store(if on { 2 } else { 1 }, Ordering::Relaxed);
}

fn add(name: &'static str, forward_s: f64, backward_s: f64, calls: u64) {
    let mut table = TABLE.lock().unwrap_or_else(|e| e.into_inner());
    let entry = table
        .get_or_insert_with(HashMap::new)
        .entry(name)
        .or_default();
    entry.calls += calls;
    entry.forward_s += forward_s;
    entry.backward_s += backward_s;
}

/// Called when an op records its node: charges the time since the previous op on this thread.
pub(crate) fn forward_op(name: &'static str) {
    if !enabled() {
        return;
    }
    let now = Instant::now();
    let since = LAST.with(|l| l.replace(Some(now)));
    let dt = since.map_or(0.0, |t| now.duration_since(t).as_secs_f64());
    add(name, dt, 0.0, 1);
}

/// Charges the time since the previous op (or [`mark`]) on this thread to `name`, as if an op
/// of that name had just recorded itself: for work between ops that is not an op, such as
/// batch assembly.
pub fn charge(name: &'static str) {
    forward_op(name);
}

/// Marks "now" as the end of the previous op on this thread (the start of a forward pass).
pub fn mark() {
    if enabled() {
        LAST.with(|l| l.set(Some(Instant::now())));
    }
}

/// Runs one backward closure, timing it when profiling is on.
pub(crate) fn backward_op<T>(name: &'static str, f: impl FnOnce() -> T) -> T {
    if !enabled() {
        return f();
    }
    let t = Instant::now();
    let out = f();
    add(name, 0.0, t.elapsed().as_secs_f64(), 0);
    out
}

/// The table so far, by total (forward + backward) time, largest first.
pub fn report() -> Vec<(&'static str, OpTime)> {
    let table = TABLE.lock().unwrap_or_else(|e| e.into_inner());
    let mut rows: Vec<_> = table
        .as_ref()
        .map(|t| t.iter().map(|(k, v)| (*k, *v)).collect())
        .unwrap_or_default();
    rows.sort_by(|a, b| {
        (b.1.forward_s + b.1.backward_s).total_cmp(&(a.1.forward_s + a.1.backward_s))
    });
    rows
}

/// [`report`] as an aligned text table with each op's share of the total.
pub fn report_table() -> String {
    let rows = report();
    let total: f64 = rows.iter().map(|(_, t)| t.forward_s + t.backward_s).sum();
    let mut s = format!(
        "{:<24} {:>8} {:>11} {:>11} {:>7}\n",
        "op", "calls", "forward ms", "backward ms", "share"
    );
    for (name, t) in rows {
        s.push_str(&format!(
            "{:<24} {:>8} {:>11.1} {:>11.1} {:>6.1}%\n",
            name,
            t.calls,
            t.forward_s * 1e3,
            t.backward_s * 1e3,
            100.0 * (t.forward_s + t.backward_s) / total.max(f64::MIN_POSITIVE)
        ));
    }
    s
}

/// Clears the table.
pub fn reset() {
    *TABLE.lock().unwrap_or_else(|e| e.into_inner()) = None;
}

/// Tunes glibc's allocator for training: large buffers are kept and reused instead of being
/// returned to the kernel after every op.
///
/// A training step allocates and frees buffers of 1–16 MB hundreds of times (activations and
/// gradients of the per-point layers). glibc serves those with `mmap` and gives them back with
/// `munmap`, so every step faults in fresh zeroed pages: 3.7–4.8 × fewer page faults and about 9 %
/// less CPU time over the train-step bench with these settings (docs/benchmarks.md).
/// Sets `M_MMAP_THRESHOLD` to 32 MiB (the largest glibc accepts), `M_TRIM_THRESHOLD` to 1 GiB
/// and `M_TOP_PAD` to 64 MiB. The process then keeps up to that much freed memory mapped.
/// Returns whether the settings were applied (false on targets other than Linux with glibc,
/// where it does nothing). Call it once, early, from a binary; libraries should not.
pub fn tune_allocator_for_training() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only changes allocator parameters; it is thread-safe in glibc.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30) == 1
                && libc::mallopt(libc::M_TOP_PAD, 64 << 20) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ParamStore, Tensor, nn::Linear, nn::Module};

    #[test]
    fn profile_counts_forward_and_backward_by_op() {
        set_enabled(true);
        reset();
        let store = ParamStore::new(0);
        let lin = Linear::new(&store.root().pp("l"), 3, 2).unwrap();
        let x = Tensor::ones(&[4, 3]).unwrap();
        mark();
        let loss = lin.forward(&x).unwrap().relu().unwrap().sum_all().unwrap();
        loss.backward().unwrap();
        let rows = report();
        set_enabled(false);
        let get = |n: &str| rows.iter().find(|(k, _)| *k == n).map(|(_, t)| *t);
        let linear = get("linear").expect("linear profiled");
        // ≥: tests running beside this one on other threads are profiled while it is on.
        assert!(linear.calls >= 1);
        assert!(linear.backward_s > 0.0);
        assert!(get("relu").expect("relu profiled").calls >= 1);
        assert!(report_table().contains("linear"));
    }

    #[test]
    fn allocator_settings_are_accepted() {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        assert!(tune_allocator_for_training());
        // Memory still works after the change.
        let v = vec![1.0f32; 10 << 20];
        assert_eq!(v.iter().sum::<f32>() as usize, 10 << 20);
    }
}
