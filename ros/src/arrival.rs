//! Samples handled where they arrive: on the RustDDS event-loop thread that received the
//! datagram, instead of waking the node's own thread for each one (issue 19).
//!
//! A subscription's async stream registers a `Waker` with RustDDS, and the event loop wakes it
//! when a sample is added. An ordinary waker hands the sample over to the node's thread: a
//! second thread hand-over per datagram, after the kernel's. An [`OnArrival`] is a waker that
//! does the work itself: it locks the node's state, drains the subscription (each sample to the
//! node's handler, which may publish) and registers itself again, all on the thread that woke
//! it. The node's thread then only runs timers, services and the rest, on the same state behind
//! the same lock.
//!
//! RustDDS wakes a reader's waker from its event loop only, after the sample is in the cache and
//! with no lock of its own held (patches/PATCHES.md, patch 13). A drain must not wait for that
//! event loop: a reliable write may wait up to its blocking time for acknowledgements that only
//! the event loop takes in, so the shells leave those writes (and what follows them) to the
//! node's thread ([`Outbox`], [`NodeThread::wake`]). A drain runs under the state's lock, so the node's
//! thread holds that lock only to compute and publish, never around a terminal write or a wait. A panicking handler does not take
//! the event loop down with it: the panic is caught, the state's lock is poisoned, and the
//! node's thread is notified, so that it finds the poisoned lock and ends with an error.

use std::collections::VecDeque;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::pin::pin;
use std::sync::{Arc, Mutex, MutexGuard, Weak};
use std::task::{Context, Poll, Wake, Waker};
use std::time::Duration;

use futures::Stream;
use tokio::sync::Notify;

/// What can go wrong with the state the DDS thread shares with the node's thread.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    /// Its lock was poisoned: a handler panicked on the DDS thread.
    #[error("a message handler panicked on the DDS thread (its message is above)")]
    HandlerPanicked,
    /// The DDS thread did not let go of it.
    #[error("the DDS thread still held the node's state {0:?} after the run")]
    StillHeld(Duration),
}

/// Locks the state the DDS thread shares with the node's thread.
pub fn lock<S>(state: &Mutex<S>) -> Result<MutexGuard<'_, S>, StateError> {
    state.lock().map_err(|_| StateError::HandlerPanicked)
}

/// The state back from the DDS thread once the node is done with it: a drain that runs right
/// now holds it for a moment (an [`OnArrival`] holds it weakly otherwise). The node's drains
/// should ignore what arrives by then (a flag in the state), so that nothing changes it after
/// the run.
pub async fn into_inner<S>(mut state: Arc<Mutex<S>>) -> Result<S, StateError> {
    const PATIENCE: Duration = Duration::from_secs(1);
    let since = std::time::Instant::now();
    loop {
        match Arc::try_unwrap(state) {
            Ok(s) => return s.into_inner().map_err(|_| StateError::HandlerPanicked),
            Err(_) if since.elapsed() > PATIENCE => return Err(StateError::StillHeld(PATIENCE)),
            Err(back) => state = back,
        }
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
}

/// Every item `stream` holds, to `handle`, until it is pending (and so has registered the
/// context's waker): what an [`OnArrival`]'s drain does with each of its subscription's streams.
pub fn drain<T>(cx: &mut Context<'_>, stream: impl Stream<Item = T>, mut handle: impl FnMut(T)) {
    let mut stream = pin!(stream);
    while let Poll::Ready(Some(item)) = stream.as_mut().poll_next(cx) {
        handle(item);
    }
}

/// Which thread a shell's call runs on: the node's own, or the DDS thread, which must not make a
/// write that may wait for its own event loop (a reliable one whose readers have not
/// acknowledged: up to its blocking time, during which the participant would receive nothing).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Thread {
    Node,
    Dds,
}

/// A machine's transmits on their way out, shared by the two threads. On the DDS thread, a
/// transmit that may wait is held for the node's thread, and so is every one after it (a
/// machine's transmits keep their order); the node's thread sends the held ones first.
pub struct Outbox<T> {
    held: VecDeque<T>,
}

impl<T> Default for Outbox<T> {
    fn default() -> Self {
        Outbox { held: VecDeque::new() }
    }
}

impl<T> Outbox<T> {
    /// The next transmit to send now, on thread `on`: from `poll` (the machine's), after those
    /// held on the node's thread; on the DDS thread, holding each for which `may_wait` is true
    /// and all that follow it.
    pub fn next(
        &mut self,
        on: Thread,
        mut poll: impl FnMut() -> Option<T>,
        may_wait: impl Fn(&T) -> bool,
    ) -> Option<T> {
        match on {
            Thread::Node => self.held.pop_front().or_else(poll),
            Thread::Dds => loop {
                let t = poll()?;
                if self.held.is_empty() && !may_wait(&t) {
                    return Some(t);
                }
                self.held.push_back(t);
            },
        }
    }

    /// Is anything held for the node's thread?
    pub fn holds(&self) -> bool {
        !self.held.is_empty()
    }
}

/// The node's thread as the DDS thread sees it: the deadline its timer is set to, and how to
/// wake it when work done on arrival needs it sooner.
pub struct NodeThread {
    armed: Option<f64>,
    notify: Arc<Notify>,
}

impl NodeThread {
    /// The node's thread, which waits on the returned [`Notify`] beside its timer.
    pub fn new() -> (NodeThread, Arc<Notify>) {
        let notify = Arc::new(Notify::new());
        (NodeThread { armed: None, notify: notify.clone() }, notify)
    }

    /// The node's thread has set its timer to `deadline`.
    pub fn armed(&mut self, deadline: f64) {
        self.armed = Some(deadline);
    }

    /// Wakes the node's thread, e.g. to publish what must not be published on the DDS thread.
    pub fn wake(&self) {
        self.notify.notify_one();
    }

    /// After work on arrival: wakes the node's thread if it must act before its timer fires
    /// (`next`: when it must act; None: now, e.g. a machine has ended).
    pub fn wake_if_needed(&self, next: Option<f64>) {
        let late = match (next, self.armed) {
            (Some(n), Some(armed)) => n < armed,
            _ => true,
        };
        if late {
            self.notify.notify_one();
        }
    }
}

/// What an [`OnArrival`] runs: the state, and a context whose waker is the `OnArrival` itself
/// (the one to poll the subscription's stream with until it is pending).
type Drain<S> = dyn Fn(&mut S, &mut Context<'_>) + Send + Sync;

/// A waker that drains one subscription into shared state on the thread that wakes it.
pub struct OnArrival<S> {
    state: Weak<Mutex<S>>,
    drain: Box<Drain<S>>,
    /// Notified when a drain panicked.
    node: Arc<Notify>,
}

impl<S: Send + 'static> OnArrival<S> {
    /// Drains now, on this thread, and from then on whenever RustDDS wakes the waker that
    /// `drain` registers by polling its subscription's stream with the context it is given.
    /// `drain` must poll until the stream is pending: a stream left ready is never woken again.
    /// Holds the state weakly: when the node drops it, the waker left with RustDDS does nothing.
    pub fn arm(
        state: &Arc<Mutex<S>>,
        node: &Arc<Notify>,
        drain: impl Fn(&mut S, &mut Context<'_>) + Send + Sync + 'static,
    ) {
        let me = Arc::new(OnArrival { state: Arc::downgrade(state), drain: Box::new(drain), node: node.clone() });
        me.run();
    }

    fn run(self: &Arc<Self>) {
        let Some(state) = self.state.upgrade() else { return };
        let waker = Waker::from(self.clone());
        let mut cx = Context::from_waker(&waker);
        // A poisoned lock: a drain panicked before; the node's thread is ending the process.
        let Ok(mut s) = state.lock() else { return };
        let drained = catch_unwind(AssertUnwindSafe(|| (self.drain)(&mut s, &mut cx)));
        if drained.is_err() {
            // Poison the lock for the node's thread to find, then wake it.
            let _ = catch_unwind(AssertUnwindSafe(move || {
                let _held = s;
                panic!("poisoning the node's state after a handler panicked on the DDS thread");
            }));
            self.node.notify_one();
        }
    }
}

impl<S: Send + 'static> Wake for OnArrival<S> {
    fn wake(self: Arc<Self>) {
        self.run();
    }

    fn wake_by_ref(self: &Arc<Self>) {
        self.run();
    }
}

#[cfg(test)]
mod tests {
    use std::pin::Pin;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::task::Poll;

    use futures::Stream;

    use super::*;

    /// A stream over a shared queue that keeps one waker, as a RustDDS reader does: it is
    /// taken out and woken, with its slot unlocked, when a value is pushed.
    #[derive(Default)]
    struct Queue {
        values: Mutex<Vec<u32>>,
        waker: Mutex<Option<Waker>>,
        registrations: AtomicUsize,
    }

    impl Queue {
        fn push(&self, v: u32) {
            self.values.lock().unwrap().push(v);
            let w = self.waker.lock().unwrap().take();
            if let Some(w) = w {
                w.wake();
            }
        }
    }

    struct Reading<'a>(&'a Queue);

    impl Stream for Reading<'_> {
        type Item = u32;
        fn poll_next(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<u32>> {
            let mut values = self.0.values.lock().unwrap();
            if values.is_empty() {
                *self.0.waker.lock().unwrap() = Some(cx.waker().clone());
                self.0.registrations.fetch_add(1, Ordering::SeqCst);
                Poll::Pending
            } else {
                Poll::Ready(Some(values.remove(0)))
            }
        }
    }

    struct Node {
        queue: Arc<Queue>,
        seen: Vec<u32>,
    }

    fn drain_queue(n: &mut Node, cx: &mut Context<'_>) {
        let queue = n.queue.clone();
        drain(cx, Reading(&queue), |v| {
            assert!(v != 999, "a handler that panics");
            n.seen.push(v);
        });
    }

    #[test]
    fn samples_are_handled_on_the_thread_that_pushes_them_in_order() {
        let queue = Arc::new(Queue::default());
        queue.values.lock().unwrap().push(1);
        let state = Arc::new(Mutex::new(Node { queue: queue.clone(), seen: Vec::new() }));
        OnArrival::arm(&state, &Arc::new(Notify::new()), drain_queue);
        assert_eq!(state.lock().unwrap().seen, [1], "what was there before is drained when armed");
        let q = queue.clone();
        std::thread::spawn(move || (2..=100).for_each(|v| q.push(v))).join().unwrap();
        assert_eq!(state.lock().unwrap().seen, (1..=100).collect::<Vec<_>>());
        assert_eq!(queue.registrations.load(Ordering::SeqCst), 100, "registered again after each");
    }

    #[test]
    fn the_node_thread_is_woken_only_when_it_must_act_before_its_timer() {
        let (mut t, notify) = NodeThread::new();
        let woken = || {
            let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
            rt.block_on(async { tokio::time::timeout(std::time::Duration::from_millis(20), notify.notified()).await })
                .is_ok()
        };
        t.armed(2.0);
        t.wake_if_needed(Some(3.0));
        assert!(!woken(), "a later deadline: the timer fires first, and the node sets it again");
        t.wake_if_needed(Some(1.0));
        assert!(woken(), "an earlier deadline");
        t.wake_if_needed(None);
        assert!(woken(), "nothing left to wait for");
    }

    #[test]
    fn the_dds_thread_holds_what_may_wait_and_all_after_it_in_order() {
        let mut machine: VecDeque<u32> = (1..=5).collect();
        let mut out = Outbox::default();
        let may_wait = |t: &u32| *t == 3;
        let mut sent = Vec::new();
        while let Some(t) = out.next(Thread::Dds, || machine.pop_front(), may_wait) {
            sent.push(t);
        }
        assert_eq!(sent, [1, 2], "3 may wait: it and what follows are held");
        assert!(out.holds());
        machine.push_back(6);
        while let Some(t) = out.next(Thread::Node, || machine.pop_front(), may_wait) {
            sent.push(t);
        }
        assert_eq!(sent, [1, 2, 3, 4, 5, 6], "the node's thread sends the held ones first");
        assert!(!out.holds());
    }

    #[test]
    fn a_dropped_state_is_left_alone() {
        let queue = Arc::new(Queue::default());
        let state = Arc::new(Mutex::new(Node { queue: queue.clone(), seen: Vec::new() }));
        OnArrival::arm(&state, &Arc::new(Notify::new()), drain_queue);
        drop(state);
        queue.push(7);
        assert_eq!(queue.values.lock().unwrap().len(), 1, "nobody took it");
    }

    #[test]
    fn a_panicking_handler_poisons_the_state_and_notifies_the_node() {
        let queue = Arc::new(Queue::default());
        let state = Arc::new(Mutex::new(Node { queue: queue.clone(), seen: Vec::new() }));
        let node = Arc::new(Notify::new());
        OnArrival::arm(&state, &node, drain_queue);
        let q = queue.clone();
        let pusher = std::thread::spawn(move || q.push(999));
        assert!(pusher.join().is_ok(), "the pushing thread survives the handler's panic");
        assert!(state.lock().is_err(), "the state is poisoned");
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        let notified =
            rt.block_on(async { tokio::time::timeout(std::time::Duration::from_secs(5), node.notified()).await });
        assert!(notified.is_ok(), "the node's thread is notified");
    }
}
