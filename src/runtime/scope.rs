//! Waiting on wgpu's futures, natively and on the web.
//!
//! Native hosts can block on a future (an error scope's verdict, a buffer
//! map); a web page cannot: the browser answers from its event loop, which
//! never runs while we block. So on `wasm32` error scopes are not pushed at
//! all (errors reach the device's uncaptured-error handler, which the context
//! reports at its next submit) and readback is only offered as a future.

use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context as TaskContext, Poll, Waker};

/// An error scope that can be closed without an executor.
pub(crate) struct ErrorScope {
    #[cfg(not(target_arch = "wasm32"))]
    guard: wgpu::ErrorScopeGuard,
}

impl ErrorScope {
    /// Opens a scope on `device` catching errors of `filter`.
    #[cfg_attr(target_arch = "wasm32", allow(unused_variables))]
    pub(crate) fn push(device: &wgpu::Device, filter: wgpu::ErrorFilter) -> ErrorScope {
        ErrorScope {
            #[cfg(not(target_arch = "wasm32"))]
            guard: device.push_error_scope(filter),
        }
    }

    /// Closes the scope and returns the first error it caught. On the web
    /// this is always `None`: the error goes to the uncaptured handler.
    pub(crate) fn pop(self) -> Option<wgpu::Error> {
        #[cfg(not(target_arch = "wasm32"))]
        {
            pollster::block_on(self.guard.pop())
        }
        #[cfg(target_arch = "wasm32")]
        {
            None
        }
    }
}

/// A one-shot slot that a wgpu callback fills and a future awaits.
pub(crate) struct Oneshot<T> {
    state: Arc<Mutex<(Option<T>, Option<Waker>)>>,
}

/// The sending half of a [`Oneshot`], handed to the callback.
pub(crate) struct OneshotSender<T> {
    state: Arc<Mutex<(Option<T>, Option<Waker>)>>,
}

impl<T> Oneshot<T> {
    pub(crate) fn new() -> (OneshotSender<T>, Oneshot<T>) {
        let state = Arc::new(Mutex::new((None, None)));
        (
            OneshotSender {
                state: state.clone(),
            },
            Oneshot { state },
        )
    }
}

impl<T> OneshotSender<T> {
    pub(crate) fn send(self, value: T) {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        s.0 = Some(value);
        if let Some(w) = s.1.take() {
            w.wake();
        }
    }
}

impl<T> Future for Oneshot<T> {
    type Output = T;
    fn poll(self: Pin<&mut Self>, cx: &mut TaskContext<'_>) -> Poll<T> {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        match s.0.take() {
            Some(v) => Poll::Ready(v),
            None => {
                s.1 = Some(cx.waker().clone());
                Poll::Pending
            }
        }
    }
}
