//! A small fork-join team for splitting the networks' batches over threads.
//!
//! Why not rayon: measured on this project's 2-vCPU machine, a rayon worker that has gone
//! idle between two parallel regions takes long enough to wake that a 256-column backward
//! pass split in two ran its halves one after the other (662 us against 498 us on one
//! thread, each half alone 290 us). The team's helpers instead spin for a bounded time
//! ([`SPIN`]) before parking, as the OpenMP runtime under PyTorch does, so the many short
//! parallel regions of one learner update start without a wake-up each. When the cores are
//! shared with other processes (the actors and the replay server of a 2-core cluster), a
//! helper may not get a core for a whole time slice: the caller then takes back every task
//! no helper has started by the time its own is done, so a region never waits for a helper
//! that has not begun. With one thread (the default) nothing is spawned and every task runs
//! on the caller.
//!
//! The thread count is process-wide ([`set_threads`]); workspaces read it when they are made.

use std::any::Any;
use std::cell::UnsafeCell;
use std::panic::{self, AssertUnwindSafe};
use std::sync::atomic::{AtomicU8, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock, TryLockError};
use std::thread::{self, Thread};
use std::time::{Duration, Instant};

/// How long an idle helper spins before it parks.
pub const SPIN: Duration = Duration::from_millis(2);

static THREADS: AtomicUsize = AtomicUsize::new(1);

/// Sets the number of threads that workspaces made from now on split their batches over
/// (1 = no parallelism, the default). Returns the previous value.
pub fn set_threads(threads: usize) -> usize {
    THREADS.swap(threads.max(1), Ordering::Relaxed)
}

/// The current setting of [`set_threads`].
pub fn threads() -> usize {
    THREADS.load(Ordering::Relaxed)
}

// A slot's life: IDLE -> POSTED (by `run`) -> RUNNING (claimed by the helper, or by `run`
// itself when the helper has not claimed it by the time the caller's own task is done) ->
// DONE (by whichever ran it) -> IDLE (by `run`, once it has seen DONE).
const IDLE: u8 = 0;
const POSTED: u8 = 1;
const RUNNING: u8 = 2;
const DONE: u8 = 3;

#[cfg(test)]
thread_local! {
    /// How many posted tasks `run` took back and ran itself on this thread (for the tests).
    static TAKEN_BACK: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// A type-erased `&F` with `F: Fn(usize) + Sync` and the task index to call it with.
#[derive(Clone, Copy)]
struct Job {
    data: *const (),
    call: unsafe fn(*const (), usize),
    index: usize,
}

unsafe fn call_job<F: Fn(usize) + Sync>(data: *const (), index: usize) {
    // SAFETY: `data` was made from a `&F` in `run`, which outlives the job (see there).
    let f = unsafe { &*(data as *const F) };
    f(index)
}

struct Slot {
    state: AtomicU8,
    job: UnsafeCell<Option<Job>>,
    panic: Mutex<Option<Box<dyn Any + Send>>>,
}

// SAFETY: `job` is written only by the caller of `run` while the slot is IDLE and read only
// by the helper after it saw POSTED (release/acquire on `state`), so accesses never overlap;
// the closure behind it is `Sync`.
unsafe impl Sync for Slot {}
unsafe impl Send for Slot {}

struct Helper {
    slot: Arc<Slot>,
    thread: Thread,
}

fn helper_loop(slot: Arc<Slot>) {
    loop {
        let start = Instant::now();
        let mut spins = 0u32;
        // Claiming the job (POSTED -> RUNNING) races with `run` taking it back; whoever
        // wins the exchange runs it.
        while slot
            .state
            .compare_exchange_weak(POSTED, RUNNING, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
        {
            spins = spins.wrapping_add(1);
            if !spins.is_multiple_of(64) || start.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                // `run` unparks after posting, so a post between the check and here is
                // not lost: park returns at once when the token is set.
                thread::park();
            }
        }
        // SAFETY: see `Slot`: the caller wrote the job before releasing POSTED.
        let job = unsafe { (*slot.job.get()).expect("a posted slot has a job") };
        let result = panic::catch_unwind(AssertUnwindSafe(|| unsafe {
            (job.call)(job.data, job.index)
        }));
        if let Err(payload) = result {
            *slot.panic.lock().unwrap_or_else(|e| e.into_inner()) = Some(payload);
        }
        slot.state.store(DONE, Ordering::Release);
    }
}

struct Team {
    helpers: Mutex<Vec<Helper>>,
}

fn team() -> &'static Team {
    static TEAM: OnceLock<Team> = OnceLock::new();
    TEAM.get_or_init(|| Team {
        helpers: Mutex::new(Vec::new()),
    })
}

/// Runs `f(0)`, ..., `f(tasks - 1)`, task 0 on the calling thread and the others on the
/// team's helpers (spawned on first use; a task no helper has started by the time task 0
/// is done runs on the caller too), and returns when all have finished. A panic in
/// any task is re-raised here after every task has ended. When another thread is using
/// the team at the same moment (e.g. tests in parallel), the tasks run one after the other
/// on the caller instead.
pub fn run<F: Fn(usize) + Sync>(tasks: usize, f: F) {
    if tasks <= 1 {
        if tasks == 1 {
            f(0);
        }
        return;
    }
    let mut helpers = match team().helpers.try_lock() {
        Ok(h) => h,
        Err(TryLockError::WouldBlock) => {
            // Every task still runs, and the first panic is re-raised after the last.
            let mut first_panic = None;
            for i in 0..tasks {
                if let Err(p) = panic::catch_unwind(AssertUnwindSafe(|| f(i))) {
                    first_panic.get_or_insert(p);
                }
            }
            if let Some(p) = first_panic {
                panic::resume_unwind(p);
            }
            return;
        }
        Err(TryLockError::Poisoned(e)) => e.into_inner(),
    };
    while helpers.len() < tasks - 1 {
        let slot = Arc::new(Slot {
            state: AtomicU8::new(IDLE),
            job: UnsafeCell::new(None),
            panic: Mutex::new(None),
        });
        let for_thread = Arc::clone(&slot);
        let handle = thread::Builder::new()
            .name(format!("nets-team-{}", helpers.len() + 1))
            .spawn(move || helper_loop(for_thread))
            .expect("spawning a team thread");
        helpers.push(Helper {
            slot,
            thread: handle.thread().clone(),
        });
    }
    for (i, h) in helpers[..tasks - 1].iter().enumerate() {
        // SAFETY: the slot is IDLE (every earlier `run` waited for DONE and reset it), so
        // the helper does not read `job` now. The `&f` stays valid: this function does not
        // return or unwind before every posted job reported DONE (below).
        unsafe {
            *h.slot.job.get() = Some(Job {
                data: &f as *const F as *const (),
                call: call_job::<F>,
                index: i + 1,
            });
        }
        h.slot.state.store(POSTED, Ordering::Release);
        h.thread.unpark();
    }
    let mut first_panic = panic::catch_unwind(AssertUnwindSafe(|| f(0))).err();
    // A helper that has not claimed its task yet (parked, or descheduled because the
    // machine's cores are busy with other processes) would hold the caller up for a whole
    // wake-up or time slice; the caller takes such tasks back and runs them itself. With
    // every core free the helpers claim their tasks within microseconds and nothing changes.
    for (i, h) in helpers[..tasks - 1].iter().enumerate() {
        if h.slot
            .state
            .compare_exchange(POSTED, RUNNING, Ordering::Acquire, Ordering::Relaxed)
            .is_ok()
        {
            #[cfg(test)]
            TAKEN_BACK.with(|n| n.set(n.get() + 1));
            if let Err(p) = panic::catch_unwind(AssertUnwindSafe(|| f(i + 1))) {
                first_panic.get_or_insert(p);
            }
            h.slot.state.store(DONE, Ordering::Release);
        }
    }
    for h in &helpers[..tasks - 1] {
        let mut spins = 0u32;
        while h.slot.state.load(Ordering::Acquire) != DONE {
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(1024) {
                thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
        h.slot.state.store(IDLE, Ordering::Relaxed);
        if let Some(p) = h
            .slot
            .panic
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
        {
            first_panic.get_or_insert(p);
        }
    }
    drop(helpers);
    if let Some(p) = first_panic {
        panic::resume_unwind(p);
    }
}

/// Long elementwise passes (Adam, Polyak) split into one part per thread from this length on;
/// shorter ones run on the caller (a parallel region costs a few microseconds).
pub const MIN_SPLIT: usize = 16 * 1024;
/// Most parts such a pass is split into.
pub const MAX_SPLIT: usize = 8;

/// Into how many parts of at least [`MIN_SPLIT`] elements a pass over `len` elements splits
/// with the current thread count, and the length of each part but the last.
pub fn split(len: usize) -> (usize, usize) {
    split_with(len, MIN_SPLIT)
}

/// [`split`] with parts of at least `min_part` items, for passes whose items cost more than
/// an element of Adam (e.g. a batch column of a mixture density).
pub fn split_with(len: usize, min_part: usize) -> (usize, usize) {
    let parts = threads().min(len / min_part.max(1)).clamp(1, MAX_SPLIT);
    (parts, len.div_ceil(parts).max(1))
}

/// Calls `f(i, &mut items[i])` for every item, spread over `items.len()` tasks of [`run`].
pub fn for_each_mut<T: Send, F: Fn(usize, &mut T) + Sync>(items: &mut [T], f: F) {
    struct Items<T>(*mut T);
    // SAFETY: each task touches only its own element (below), and T: Send.
    unsafe impl<T: Send> Sync for Items<T> {}
    let n = items.len();
    let base = Items(items.as_mut_ptr());
    let base = &base;
    run(n, move |i| {
        // SAFETY: i < n, and `run` calls each index exactly once, so the `&mut` are disjoint
        // and live only while `items` is mutably borrowed by this function.
        let item = unsafe { &mut *base.0.add(i) };
        f(i, item)
    });
}

/// [`for_each_mut`] with each item also given its own piece of `data`: item i gets
/// `data[i * piece..(i + 1) * piece]`, cut at the end of `data` (empty past it). The
/// networks' shards write their outputs and input gradients straight into the batch's
/// matrices this way, with no copy after the parallel part.
pub fn for_each_mut_with_piece<T: Send, U: Send, F: Fn(usize, &mut T, &mut [U]) + Sync>(
    items: &mut [T],
    data: &mut [U],
    piece: usize,
    f: F,
) {
    struct Data<U>(*mut U, usize);
    // SAFETY: each task touches only its own piece (below), and U: Send.
    unsafe impl<U: Send> Sync for Data<U> {}
    let data = Data(data.as_mut_ptr(), data.len());
    let data = &data;
    for_each_mut(items, move |i, item| {
        let start = (i * piece).min(data.1);
        let end = (start + piece).min(data.1);
        // SAFETY: the ranges of different i are disjoint and inside `data`, which stays
        // mutably borrowed while the tasks run.
        let part = unsafe { std::slice::from_raw_parts_mut(data.0.add(start), end - start) };
        f(i, item, part)
    });
}

/// `dst += source(0) + ... + source(n - 1)`, the sources added in this order to each
/// element (the same bits with any thread count), split over the threads
/// like Adam's passes. Every source has `dst`'s length.
pub fn add_all<'a, S: Fn(usize) -> &'a [f32] + Sync>(dst: &mut [f32], n: usize, source: S) {
    let (total, (parts, len)) = (dst.len(), split(dst.len()));
    // A slice of `()` costs no allocation.
    for_each_mut_with_piece(&mut vec![(); parts], dst, len, |i, _, part| {
        for k in 0..n {
            let s = source(k);
            assert_eq!(s.len(), total, "source {k} has the destination's length");
            crate::kernels::add_assign(part, &s[i * len..][..part.len()]);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_task_runs_once_and_results_land_in_place() {
        let mut v = vec![0usize; 5];
        for_each_mut(&mut v, |i, x| *x += i * 10 + 1);
        assert_eq!(v, vec![1, 11, 21, 31, 41]);
        for_each_mut(&mut v, |i, x| *x += i);
        assert_eq!(v, vec![1, 12, 23, 34, 45]);
    }

    #[test]
    fn each_item_gets_its_own_piece_and_the_last_is_cut() {
        let mut items = vec![0usize; 4];
        let mut data = vec![0u32; 10];
        for_each_mut_with_piece(&mut items, &mut data, 3, |i, item, part| {
            *item = part.len();
            part.fill(i as u32 + 1);
        });
        assert_eq!(items, vec![3, 3, 3, 1]);
        assert_eq!(data, vec![1, 1, 1, 2, 2, 2, 3, 3, 3, 4]);
        let mut short = vec![0u32; 2];
        for_each_mut_with_piece(&mut items, &mut short, 3, |_, item, part| {
            *item = part.len()
        });
        assert_eq!(items, vec![2, 0, 0, 0]);
    }

    #[test]
    fn tasks_a_parked_helper_has_not_claimed_run_on_the_caller_exactly_once() {
        let taken_back = || TAKEN_BACK.with(|n| n.get());
        let before = taken_back();
        for _ in 0..20 {
            // Long enough for the helper to stop spinning and park: waking it takes longer
            // than the caller's empty task, so the caller takes the other task back.
            thread::sleep(SPIN * 3);
            let runs = [AtomicUsize::new(0), AtomicUsize::new(0)];
            run(2, |i| {
                runs[i].fetch_add(1, Ordering::SeqCst);
            });
            assert_eq!(runs.map(|r| r.into_inner()), [1, 1]);
        }
        assert!(
            taken_back() > before,
            "no task was taken back from a parked helper"
        );
    }

    #[test]
    fn a_helper_and_the_caller_racing_for_a_task_run_it_once() {
        // Tasks of about the caller's length, so the helper's claim and the caller's
        // take-back meet often.
        let mut v = vec![0u64; 2];
        for round in 0..5000u64 {
            for_each_mut(&mut v, |i, x| {
                for _ in 0..(round % 7) * 50 {
                    std::hint::black_box(&*x);
                }
                *x += 1 + i as u64;
            });
        }
        assert_eq!(v, vec![5000, 10000]);
    }

    #[test]
    fn a_panicking_task_is_reraised_after_all_tasks_end() {
        let done = AtomicUsize::new(0);
        let r = panic::catch_unwind(AssertUnwindSafe(|| {
            run(3, |i| {
                if i == 1 {
                    panic!("task 1 fails");
                }
                done.fetch_add(1, Ordering::SeqCst);
            })
        }));
        assert!(r.is_err());
        assert_eq!(done.load(Ordering::SeqCst), 2);
        // The team still works afterwards.
        let mut v = vec![0; 3];
        for_each_mut(&mut v, |i, x| *x = i);
        assert_eq!(v, vec![0, 1, 2]);
    }
}
