//! The bounded CPU pool: every plan or render runs here, on tokio's
//! blocking threads, never on the async runtime.
//!
//! Admission is bounded twice: `slots` jobs run at once and at most `queue`
//! wait; a job beyond that is refused at once (503 + Retry-After) rather
//! than joining an unbounded queue, and one that waits a whole deadline for
//! a slot without starting is refused too (503: the server was busy, the
//! request was not too big). A running job gets a cancellation flag that is
//! raised when its deadline (of run time) passes or when the server's
//! shutdown grace runs out ([`CpuPool::abort_running`]); the permits are
//! held until the work really ends, so abandoned work still counts against
//! the slots. Not a scheduler: first come, first served.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::Semaphore;

/// Why a CPU job produced no value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CpuError {
    #[error("all {slots} CPU slots and {queue} queue places are taken")]
    Saturated { slots: usize, queue: usize },
    #[error("the work exceeded its deadline of {deadline:?} and was cancelled")]
    Deadline { deadline: Duration },
    /// Every slot stayed busy for the whole deadline: the work never
    /// started.
    #[error("no CPU slot came free within {waited:?}; the work did not start")]
    QueueTimeout { waited: Duration },
    #[error("the server is shutting down")]
    ShuttingDown,
    #[error("the work panicked: {0}")]
    Panicked(String),
}

/// Counters exported by `/metrics` and `/readyz`.
#[derive(Debug, Default)]
struct Gauges {
    queued: AtomicUsize,
    running: AtomicUsize,
}

/// The pool. Cheap to clone.
#[derive(Clone)]
pub struct CpuPool {
    slots: usize,
    queue: usize,
    admit: Arc<Semaphore>,
    run: Arc<Semaphore>,
    gauges: Arc<Gauges>,
    /// Raised on shutdown: new work is refused, running work finishes.
    stopping: Arc<AtomicBool>,
    /// The cancellation flags of the work running now.
    flags: Arc<Mutex<Vec<Arc<AtomicBool>>>>,
}

impl CpuPool {
    pub fn new(slots: usize, queue: usize) -> Self {
        CpuPool {
            slots,
            queue,
            admit: Arc::new(Semaphore::new(slots + queue)),
            run: Arc::new(Semaphore::new(slots)),
            gauges: Arc::default(),
            stopping: Arc::default(),
            flags: Arc::default(),
        }
    }

    pub fn slots(&self) -> usize {
        self.slots
    }
    pub fn queue_capacity(&self) -> usize {
        self.queue
    }
    /// Jobs admitted and waiting for a slot.
    pub fn queued(&self) -> usize {
        self.gauges.queued.load(Ordering::Relaxed)
    }
    /// Jobs running now.
    pub fn running(&self) -> usize {
        self.gauges.running.load(Ordering::Relaxed)
    }
    /// True when a new job would be refused.
    pub fn saturated(&self) -> bool {
        self.admit.available_permits() == 0
    }

    /// Stop admitting work (shutdown); running work finishes.
    pub fn close(&self) {
        self.stopping.store(true, Ordering::SeqCst);
    }

    /// Raise the cancellation flag of all work running now (the shutdown
    /// grace is over: nobody waits for its answer any more, and the
    /// process should not outlive the grace by as long as it would run).
    pub fn abort_running(&self) {
        for f in self.flags.lock().expect("lock").iter() {
            f.store(true, Ordering::SeqCst);
        }
    }

    /// Run `work` on the blocking pool under the limits. `work` receives the
    /// cancellation flag and must poll it. A job that waits `deadline` for
    /// a slot gets [`CpuError::QueueTimeout`] without running; `deadline`
    /// after it starts the flag is raised and the caller gets
    /// [`CpuError::Deadline`] at once.
    pub async fn run<T, F>(&self, deadline: Duration, work: F) -> Result<T, CpuError>
    where
        T: Send + 'static,
        F: FnOnce(&AtomicBool) -> T + Send + 'static,
    {
        if self.stopping.load(Ordering::SeqCst) {
            return Err(CpuError::ShuttingDown);
        }
        let admitted = self
            .admit
            .clone()
            .try_acquire_owned()
            .map_err(|_| CpuError::Saturated {
                slots: self.slots,
                queue: self.queue,
            })?;
        // A request queued behind work that will not end soon is answered
        // at its deadline instead of waiting for as long as that work runs;
        // the deadline of its own run starts when it gets a slot (a plan
        // that waited is not thereby too big).
        self.gauges.queued.fetch_add(1, Ordering::Relaxed);
        let slot = tokio::time::timeout(deadline, self.run.clone().acquire_owned()).await;
        self.gauges.queued.fetch_sub(1, Ordering::Relaxed);
        let slot = slot
            .map_err(|_| CpuError::QueueTimeout { waited: deadline })?
            .map_err(|_| CpuError::ShuttingDown)?;
        let cancel = Arc::new(AtomicBool::new(false));
        let flag = cancel.clone();
        let gauges = self.gauges.clone();
        let flags = self.flags.clone();
        flags.lock().expect("lock").push(cancel.clone());
        gauges.running.fetch_add(1, Ordering::Relaxed);
        let handle = tokio::task::spawn_blocking(move || {
            // The permits live as long as the work, even when the caller
            // has given up on it.
            let _permits = (admitted, slot);
            let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(&flag)));
            flags
                .lock()
                .expect("lock")
                .retain(|f| !Arc::ptr_eq(f, &flag));
            gauges.running.fetch_sub(1, Ordering::Relaxed);
            out
        });
        tokio::select! {
            joined = handle => match joined {
                Ok(Ok(v)) => Ok(v),
                Ok(Err(p)) => Err(CpuError::Panicked(panic_text(&p))),
                Err(e) => Err(CpuError::Panicked(e.to_string())),
            },
            _ = tokio::time::sleep(deadline) => {
                cancel.store(true, Ordering::SeqCst);
                Err(CpuError::Deadline { deadline })
            }
        }
    }
}

fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<String>()
        .cloned()
        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "(non-string panic)".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn refuses_beyond_slots_plus_queue() {
        let pool = CpuPool::new(1, 1);
        let gate = Arc::new(AtomicBool::new(false));
        let mut running = Vec::new();
        for _ in 0..2 {
            let (p, g) = (pool.clone(), gate.clone());
            running.push(tokio::spawn(async move {
                p.run(Duration::from_secs(30), move |_| {
                    while !g.load(Ordering::SeqCst) {
                        std::thread::sleep(Duration::from_millis(5));
                    }
                    7
                })
                .await
            }));
        }
        // Wait until one runs and one waits.
        while pool.running() + pool.queued() < 2 {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        assert!(pool.saturated());
        let third = pool.run(Duration::from_secs(1), |_| 0).await;
        assert_eq!(third, Err(CpuError::Saturated { slots: 1, queue: 1 }));
        gate.store(true, Ordering::SeqCst);
        for r in running {
            assert_eq!(r.await.unwrap(), Ok(7));
        }
        assert!(!pool.saturated());
    }

    #[tokio::test]
    async fn deadline_raises_the_flag_and_keeps_the_slot_until_work_ends() {
        let pool = CpuPool::new(1, 0);
        let seen = Arc::new(AtomicBool::new(false));
        let s = seen.clone();
        let r = pool
            .run(Duration::from_millis(50), move |cancel| {
                while !cancel.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(2));
                }
                std::thread::sleep(Duration::from_millis(100));
                s.store(true, Ordering::SeqCst);
            })
            .await;
        assert!(matches!(r, Err(CpuError::Deadline { .. })));
        // The abandoned work still holds the only slot.
        assert!(pool.saturated());
        while !seen.load(Ordering::SeqCst) {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        while pool.saturated() {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        assert_eq!(pool.run(Duration::from_secs(1), |_| 3).await, Ok(3));
    }

    #[tokio::test]
    async fn a_queued_job_is_answered_at_its_deadline_and_never_runs() {
        // One slot held by work that ignores its flag: the queued job's
        // deadline bounds its wait, and once it gave up it never runs. It
        // is told the server was busy, not that its work was too big.
        let pool = CpuPool::new(1, 1);
        let gate = Arc::new(AtomicBool::new(false));
        let g = gate.clone();
        let hog = tokio::spawn({
            let p = pool.clone();
            async move {
                p.run(Duration::from_millis(20), move |_| {
                    while !g.load(Ordering::SeqCst) {
                        std::thread::sleep(Duration::from_millis(2));
                    }
                })
                .await
            }
        });
        while pool.running() == 0 {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        let ran = Arc::new(AtomicBool::new(false));
        let r = ran.clone();
        let t0 = std::time::Instant::now();
        let queued = pool
            .run(Duration::from_millis(100), move |_| {
                r.store(true, Ordering::SeqCst)
            })
            .await;
        assert_eq!(
            queued,
            Err(CpuError::QueueTimeout {
                waited: Duration::from_millis(100)
            })
        );
        assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
        assert_eq!(pool.queued(), 0);
        gate.store(true, Ordering::SeqCst);
        assert!(matches!(hog.await.unwrap(), Err(CpuError::Deadline { .. })));
        assert_eq!(pool.run(Duration::from_secs(1), |_| 5).await, Ok(5));
        assert!(!ran.load(Ordering::SeqCst));
    }

    #[tokio::test]
    async fn a_job_that_waited_gets_its_whole_deadline_to_run() {
        // Work waits 150 ms for the slot, then needs 100 ms of its 200 ms
        // deadline: it finishes (the wait is not charged to it).
        let pool = CpuPool::new(1, 1);
        let hog = tokio::spawn({
            let p = pool.clone();
            async move {
                p.run(Duration::from_secs(5), |_| {
                    std::thread::sleep(Duration::from_millis(150))
                })
                .await
            }
        });
        while pool.running() == 0 {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        let r = pool
            .run(Duration::from_millis(200), |_| {
                std::thread::sleep(Duration::from_millis(100));
                9
            })
            .await;
        assert_eq!(r, Ok(9));
        assert_eq!(hog.await.unwrap(), Ok(()));
    }

    #[tokio::test]
    async fn abort_running_raises_every_running_flag_and_only_theirs() {
        let pool = CpuPool::new(2, 0);
        let mut running = Vec::new();
        for k in 0..2 {
            let p = pool.clone();
            running.push(tokio::spawn(async move {
                p.run(Duration::from_secs(30), move |cancel| {
                    while !cancel.load(Ordering::SeqCst) {
                        std::thread::sleep(Duration::from_millis(2));
                    }
                    k
                })
                .await
            }));
        }
        while pool.running() < 2 {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        pool.abort_running();
        let mut got = Vec::new();
        for r in running {
            got.push(r.await.unwrap());
        }
        assert_eq!(got, vec![Ok(0), Ok(1)]);
        // Finished work leaves the registry: later work is not aborted.
        assert!(pool.flags.lock().unwrap().is_empty());
        let later = pool
            .run(Duration::from_secs(1), |cancel| {
                cancel.load(Ordering::SeqCst)
            })
            .await;
        assert_eq!(later, Ok(false));
    }

    #[tokio::test]
    async fn panics_are_errors_not_crashes() {
        let pool = CpuPool::new(1, 0);
        let r: Result<(), _> = pool.run(Duration::from_secs(1), |_| panic!("boom")).await;
        assert_eq!(r, Err(CpuError::Panicked("boom".into())));
        assert_eq!(pool.run(Duration::from_secs(1), |_| 1).await, Ok(1));
    }
}
