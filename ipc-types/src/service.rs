//! The fleet's iceoryx2 service type, [`FleetIpc`]: iceoryx2 0.10's `ipc::Service` in every
//! part that touches shared memory, files or other processes (the same storages, connections,
//! events and monitoring, so its services are the very services an `ipc::Service` process —
//! `fleet-tunnel`, the Python client — opens), and one process-local difference: the shared
//! state iceoryx2 keeps beside each loaned sample lives in recycled blocks ([`Recycled`])
//! instead of a fresh `Rc` per loan.
//!
//! Why: `Publisher::loan_uninit` boxes that state (`ChunkMutSharedState::new`), so with
//! `ipc::Service` every tick of a robot (beacon, command) and of the world (a sense frame per
//! robot, links, truth) allocated once per sample, the only heap allocations left on the
//! per-tick path (docs/benchmarks.md, "Allocations"). A recycled block is taken back when the
//! sample is sent or dropped and handed to the next loan of the same layout, so once the
//! first ticks have filled the free lists a tick allocates nothing.

use core::alloc::Layout;
use core::cell::{Cell, RefCell};
use core::fmt::Debug;
use core::marker::PhantomData;
use core::ops::Deref;
use core::ptr::NonNull;

use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::arc_sync_policy::{ArcSyncPolicy, ArcSyncPolicyCreationError, LockGuard};
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::{
    bag, dynamic_storage, event, hash, monitoring, reactor, resizable_shared_memory, serialize,
    shared_memory, static_storage, zero_copy_connection,
};

/// iceoryx2's `ipc::Service` with recycled per-sample state (see the module).
#[derive(Debug, Clone)]
pub struct FleetIpc {}

impl iceoryx2::service::Service for FleetIpc {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    type Event = event::recommended::Ipc;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> = Recycled<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl iceoryx2::service::internal::ServiceInternal<FleetIpc> for FleetIpc {}

/// Free blocks, per layout, of this thread. iceoryx2's single-threaded policy keeps ports and
/// samples on the thread that made them (they are neither `Send` nor `Sync`), so a block is
/// always given back on the thread that took it.
struct FreeLists {
    lists: Vec<(Layout, Vec<NonNull<u8>>)>,
}

impl FreeLists {
    fn take(&mut self, layout: Layout) -> Option<NonNull<u8>> {
        self.lists
            .iter_mut()
            .find(|(l, _)| *l == layout)
            .and_then(|(_, v)| v.pop())
    }

    fn give(&mut self, layout: Layout, block: NonNull<u8>) {
        match self.lists.iter_mut().find(|(l, _)| *l == layout) {
            Some((_, v)) => v.push(block),
            None => self.lists.push((layout, vec![block])),
        }
    }
}

impl Drop for FreeLists {
    fn drop(&mut self) {
        for (layout, blocks) in self.lists.drain(..) {
            for b in blocks {
                // SAFETY: every block in a list was allocated with its list's layout.
                unsafe { std::alloc::dealloc(b.as_ptr(), layout) };
            }
        }
    }
}

thread_local! {
    static FREE: RefCell<FreeLists> = const { RefCell::new(FreeLists { lists: Vec::new() }) };
}

struct Block<T> {
    count: Cell<usize>,
    value: T,
}

/// A single-threaded reference-counted box, like iceoryx2's `SingleThreaded` policy (an `Rc`),
/// whose memory comes from and returns to this thread's free list of its layout.
pub struct Recycled<T: Send + Debug + Abandonable> {
    block: NonNull<Block<T>>,
    /// Neither `Send` nor `Sync`, as an `Rc`.
    _single: PhantomData<*const ()>,
}

impl<T: Send + Debug + Abandonable> Recycled<T> {
    fn block(&self) -> &Block<T> {
        // SAFETY: the block lives while any handle does (the count is at least this one).
        unsafe { self.block.as_ref() }
    }

    fn alloc(value: T) -> NonNull<Block<T>> {
        let layout = Layout::new::<Block<T>>();
        let raw = FREE
            .try_with(|f| f.borrow_mut().take(layout))
            .ok()
            .flatten()
            .unwrap_or_else(|| {
                // SAFETY: Block<T> holds a usize, so its layout is not zero-sized.
                let p = unsafe { std::alloc::alloc(layout) };
                NonNull::new(p).unwrap_or_else(|| std::alloc::handle_alloc_error(layout))
            });
        let block = raw.cast::<Block<T>>();
        // SAFETY: `raw` is a free block of Block<T>'s layout.
        unsafe {
            block.as_ptr().write(Block {
                count: Cell::new(1),
                value,
            })
        };
        block
    }
}

impl<T: Send + Debug + Abandonable> Debug for Recycled<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Recycled")
            .field("value", &self.block().value)
            .finish()
    }
}

impl<T: Send + Debug + Abandonable> Clone for Recycled<T> {
    fn clone(&self) -> Self {
        let c = &self.block().count;
        c.set(c.get() + 1);
        Self {
            block: self.block,
            _single: PhantomData,
        }
    }
}

impl<T: Send + Debug + Abandonable> Drop for Recycled<T> {
    fn drop(&mut self) {
        let c = &self.block().count;
        let left = c.get() - 1;
        c.set(left);
        if left > 0 {
            return;
        }
        let layout = Layout::new::<Block<T>>();
        // SAFETY: the last handle: nobody reads the value again.
        unsafe { core::ptr::drop_in_place(self.block.as_ptr()) };
        let raw = self.block.cast::<u8>();
        // Back to the free list; if the thread's lists are gone (its exit), to the allocator.
        let kept = FREE.try_with(|f| f.borrow_mut().give(layout, raw)).is_ok();
        if !kept {
            // SAFETY: allocated with this layout.
            unsafe { std::alloc::dealloc(raw.as_ptr(), layout) };
        }
    }
}

impl<T: Send + Debug + Abandonable> Abandonable for Recycled<T> {
    unsafe fn abandon_in_place(this: NonNull<Self>) {
        // As iceoryx2's `SingleThreaded`: the last handle abandons the value (and its block
        // is never reused), any other just lets go.
        // SAFETY: the caller passes a valid, not yet dropped handle.
        let handle = unsafe { this.as_ref() };
        if handle.block().count.get() == 1 {
            // SAFETY: the only handle, so nobody else reaches the value.
            let value = unsafe { NonNull::new_unchecked(&raw mut (*handle.block.as_ptr()).value) };
            unsafe { T::abandon_in_place(value) };
        } else {
            // SAFETY: drops this handle once (the caller forgets it after).
            unsafe { core::ptr::drop_in_place(this.as_ptr()) };
        }
    }
}

/// The guard of [`Recycled::lock`]: a second handle, as `SingleThreaded`'s guard is.
pub struct Guard<'parent, T: Send + Debug + Abandonable> {
    handle: Recycled<T>,
    _lifetime: PhantomData<&'parent ()>,
}

impl<T: Send + Debug + Abandonable> Deref for Guard<'_, T> {
    type Target = T;

    fn deref(&self) -> &T {
        &self.handle.block().value
    }
}

impl<'parent, T: Send + Debug + Abandonable> LockGuard<'parent, T> for Guard<'parent, T> {}

impl<T: Send + Debug + Abandonable> ArcSyncPolicy<T> for Recycled<T> {
    type LockGuard<'parent>
        = Guard<'parent, T>
    where
        Self: 'parent,
        T: 'parent;

    fn new(value: T) -> Result<Self, ArcSyncPolicyCreationError> {
        Ok(Self {
            block: Self::alloc(value),
            _single: PhantomData,
        })
    }

    fn lock(&self) -> Self::LockGuard<'_> {
        Guard {
            handle: self.clone(),
            _lifetime: PhantomData,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::rc::Rc;

    #[derive(Debug)]
    struct Counted(Rc<Cell<u32>>);

    // SAFETY (test only): the value never leaves the thread.
    unsafe impl Send for Counted {}

    impl Drop for Counted {
        fn drop(&mut self) {
            self.0.set(self.0.get() + 1);
        }
    }

    impl Abandonable for Counted {
        unsafe fn abandon_in_place(_this: NonNull<Self>) {}
    }

    #[test]
    fn a_recycled_box_drops_its_value_once_with_its_last_handle_and_reuses_the_block() {
        let drops = Rc::new(Cell::new(0));
        let a = Recycled::new(Counted(drops.clone())).unwrap();
        let first = a.block.cast::<u8>();
        let b = a.clone();
        {
            let g = a.lock();
            assert!(Rc::ptr_eq(&g.0, &drops));
        }
        drop(a);
        assert_eq!(drops.get(), 0, "a handle is still alive");
        drop(b);
        assert_eq!(drops.get(), 1);
        // The next box of the same layout takes the freed block.
        let c = Recycled::new(Counted(drops.clone())).unwrap();
        assert_eq!(c.block.cast::<u8>(), first);
        drop(c);
        assert_eq!(drops.get(), 2);
    }
}
