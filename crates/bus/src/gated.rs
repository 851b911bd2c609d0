//! A future that is polled again only after it has woken its task.
//!
//! A node loop polls its shutdown future on every turn of its `select!`, a thousand times for
//! each time it could have changed; behind the gate that costs a flag check.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::task::{Context, Poll, Wake, Waker};

use futures_util::task::AtomicWaker;

/// A future polled again only after it woke its task (see the module docs).
pub struct Gated<F> {
    future: F,
    flag: Arc<WakeFlag>,
}

/// Set when the gated future wakes; passes the wake-up on to the task.
#[derive(Default)]
struct WakeFlag {
    woken: AtomicBool,
    task: AtomicWaker,
}

impl Wake for WakeFlag {
    fn wake(self: Arc<Self>) {
        self.wake_by_ref();
    }

    fn wake_by_ref(self: &Arc<Self>) {
        self.woken.store(true, Ordering::Release);
        self.task.wake();
    }
}

impl<F: Future + Unpin> Gated<F> {
    /// Gate `future`; its first poll goes through.
    pub fn new(future: F) -> Gated<F> {
        let flag = Arc::new(WakeFlag::default());
        // The first poll goes through.
        flag.woken.store(true, Ordering::Relaxed);
        Gated { future, flag }
    }
}

impl<F: Future + Unpin> Future for Gated<F> {
    type Output = F::Output;

    fn poll(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<F::Output> {
        let this = self.get_mut();
        // Every poll registers the task: a wake-up takes the waker.
        this.flag.task.register(cx.waker());
        if !this.flag.woken.swap(false, Ordering::AcqRel) {
            return Poll::Pending;
        }
        let waker = Waker::from(Arc::clone(&this.flag));
        Pin::new(&mut this.future).poll(&mut Context::from_waker(&waker))
    }
}

#[cfg(test)]
mod test {
    use super::*;

    /// Counts its polls; ready on the third.
    struct Counting(u32);

    impl Future for Counting {
        type Output = u32;
        fn poll(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<u32> {
            self.0 += 1;
            if self.0 >= 3 {
                Poll::Ready(self.0)
            } else {
                cx.waker().wake_by_ref();
                Poll::Pending
            }
        }
    }

    #[test]
    fn polls_the_inner_future_only_after_it_woke() {
        let waker = Waker::from(Arc::new(Noop));
        let mut cx = Context::from_waker(&waker);
        let mut gated = Gated::new(Counting(0));
        // First poll goes through; the inner future wakes itself, so the second does too.
        assert_eq!(Pin::new(&mut gated).poll(&mut cx), Poll::Pending);
        assert_eq!(Pin::new(&mut gated).poll(&mut cx), Poll::Pending);
        assert_eq!(Pin::new(&mut gated).poll(&mut cx), Poll::Ready(3));
        // A future that never wakes is polled once only.
        let mut silent = Gated::new(std::future::pending::<()>());
        assert_eq!(Pin::new(&mut silent).poll(&mut cx), Poll::Pending);
        assert!(!silent.flag.woken.load(Ordering::Acquire));
        assert_eq!(Pin::new(&mut silent).poll(&mut cx), Poll::Pending);
    }

    struct Noop;
    impl Wake for Noop {
        fn wake(self: Arc<Self>) {}
    }
}
