//! The integration loop allocates nothing (counting global allocator).

use launchbench::config;
use launchbench::model::{Plant, Twin};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn integration_loop_does_not_allocate() {
    let c = config::reference();
    let twin = Twin::new(&c.launcher);
    let plant = Plant::new(&c.launcher);
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let a = twin.launch(c.solver.twin_step_s, 1.0, 10.0, &mut ()).unwrap();
    let b = plant.launch(c.solver.plant_step_s, 1.0, 10.0, &mut ()).unwrap();
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(a.t_s > 0.1 && b.t_s > 0.1);
    assert_eq!(after - before, 0, "allocations during two launches");
}
