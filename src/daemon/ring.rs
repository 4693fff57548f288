//! The lock-free hand-over of preallocated buffers between two threads.
//!
//! A pool ([`pool`]) is a fixed set of boxed buffers moving between a producer and a consumer
//! over two single-producer single-consumer rings (crate `ringbuf`): `filled` carries buffers with
//! data to the consumer, `free` brings them back. Nothing is allocated after construction, and
//! neither side ever blocks on the other: a producer with no free buffer either waits (lossless
//! replay) or drops and counts (live capture), by its own choice.

use ringbuf::traits::{Consumer as _, Observer as _, Producer as _, Split as _};
use ringbuf::{HeapCons, HeapProd, HeapRb};
use std::sync::{Arc, OnceLock};
use std::thread::Thread;
use std::time::Duration;

/// Wakes a thread parked waiting for buffers.
#[derive(Debug, Clone, Default)]
pub struct Parker(Arc<OnceLock<Thread>>);

impl Parker {
    /// Registers the calling thread as the one to wake.
    pub fn register(&self) {
        let _ = self.0.set(std::thread::current());
    }

    /// Wakes the registered thread, if any (cheap when it is not parked).
    pub fn wake(&self) {
        if let Some(t) = self.0.get() {
            t.unpark();
        }
    }
}

/// How long a waiting side parks before looking again (a wake-up cuts it short).
pub const PARK: Duration = Duration::from_millis(2);

/// The producer's end of a pool.
pub struct PoolProducer<T> {
    filled: HeapProd<Box<T>>,
    free: HeapCons<Box<T>>,
    /// Wakes the consumer.
    pub consumer: Parker,
    /// This side's own parker, for the consumer to wake.
    pub me: Parker,
}

/// The consumer's end of a pool.
pub struct PoolConsumer<T> {
    filled: HeapCons<Box<T>>,
    free: HeapProd<Box<T>>,
    /// Wakes the producer.
    pub producer: Parker,
    /// This side's own parker, for the producer to wake.
    pub me: Parker,
}

/// Makes a pool of `n` buffers made by `make`, all free.
pub fn pool<T>(n: usize, mut make: impl FnMut() -> T) -> (PoolProducer<T>, PoolConsumer<T>) {
    let n = n.max(1);
    let (filled_p, filled_c) = HeapRb::<Box<T>>::new(n).split();
    let (mut free_p, free_c) = HeapRb::<Box<T>>::new(n).split();
    for _ in 0..n {
        // Cannot fail: the ring has room for exactly `n`.
        let _ = free_p.try_push(Box::new(make()));
    }
    let (prod_parker, cons_parker) = (Parker::default(), Parker::default());
    (
        PoolProducer {
            filled: filled_p,
            free: free_c,
            consumer: cons_parker.clone(),
            me: prod_parker.clone(),
        },
        PoolConsumer {
            filled: filled_c,
            free: free_p,
            producer: prod_parker,
            me: cons_parker,
        },
    )
}

impl<T> PoolProducer<T> {
    /// A free buffer, if one is back.
    pub fn take(&mut self) -> Option<Box<T>> {
        self.free.try_pop()
    }

    /// Hands a filled buffer to the consumer and wakes it.
    pub fn send(&mut self, b: Box<T>) {
        // Cannot fail: every buffer is either free, filled or held, and the rings hold all.
        let _ = self.filled.try_push(b);
        self.consumer.wake();
    }

    /// Buffers waiting for the consumer.
    pub fn queued(&self) -> usize {
        self.filled.occupied_len()
    }
}

impl<T> PoolConsumer<T> {
    /// The next filled buffer, if any.
    pub fn receive(&mut self) -> Option<Box<T>> {
        self.filled.try_pop()
    }

    /// Gives a buffer back to the producer and wakes it.
    pub fn give_back(&mut self, b: Box<T>) {
        let _ = self.free.try_push(b);
        self.producer.wake();
    }

    /// Buffers waiting to be received.
    pub fn queued(&self) -> usize {
        self.filled.occupied_len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_go_round_in_order_and_none_is_lost() {
        let (mut p, mut c) = pool(3, || 0u64);
        let consumer = std::thread::spawn(move || {
            c.me.register();
            let mut seen = Vec::new();
            while seen.len() < 1000 {
                match c.receive() {
                    Some(b) => {
                        seen.push(*b);
                        c.give_back(b);
                    }
                    None => std::thread::park_timeout(PARK),
                }
            }
            seen
        });
        p.me.register();
        let mut next = 0;
        while next < 1000 {
            match p.take() {
                Some(mut b) => {
                    *b = next;
                    p.send(b);
                    next += 1;
                }
                None => std::thread::park_timeout(PARK),
            }
        }
        let seen = consumer.join().unwrap();
        assert_eq!(seen, (0..1000).collect::<Vec<_>>());
    }

    #[test]
    fn an_empty_free_ring_is_seen_not_waited_on() {
        let (mut p, _c) = pool(2, || 0u8);
        let a = p.take().unwrap();
        let b = p.take().unwrap();
        assert!(p.take().is_none(), "only two buffers exist");
        p.send(a);
        p.send(b);
        assert_eq!(p.queued(), 2);
    }
}
