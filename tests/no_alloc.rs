//! Core never allocates: a counting global allocator sees zero allocations across
//! repeated moves, mesh repairs (with flips), rebuilds, force evaluations and the
//! rigidity observers and whole steps (either integrator, either mesh filter) once
//! the buffers exist.

use confluent_core::dynamics::{Active, Fixed, Motion};
use confluent_core::rng::{Purpose, Stream};
use confluent_core::{Dynamics, Integrator, MeshFilter, Stepper};
use confluent_suite::{Points, Rng};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn repair_and_forces_do_not_allocate() {
    let mut rng = Rng::new(9);
    let mut t = Points::hexagonal(32, 32).jitter(0.3, &mut rng).tissue(3.8);
    let steps: Vec<(f64, f64)> = (0..t.len() * 50)
        .map(|_| (0.01 * rng.normal(), 0.01 * rng.normal()))
        .collect();
    let mut flips = 0;
    let n = t.len();
    let mut nodes = vec![confluent_core::rigidity::ClusterNode::default(); n];
    let (mut lp, mut ls) = (vec![0i32; n], vec![0i32; n]);
    let mut wraps = 0;
    COUNTING.with(|c| c.set(true));
    for s in 0..50 {
        for i in 0..t.len() {
            let (dx, dy) = steps[s * t.len() + i];
            let (x, y) = t.bx.wrap(t.cells.x[i] + dx, t.cells.y[i] + dy);
            t.cells.x[i] = x;
            t.cells.y[i] = y;
        }
        flips += t.repair().unwrap().flips;
        t.evaluate().unwrap();
        // The rigidity observers too, labels included.
        let o = confluent_core::rigidity::observe(
            &t.mesh,
            &t.bx,
            &t.cells.view(),
            1.0,
            3.81,
            &mut nodes,
            [Some(&mut lp), Some(&mut ls)],
        )
        .unwrap();
        wraps += o.wraps[0] + o.wraps[1];
        if s % 10 == 0 {
            t.build().unwrap();
        }
    }
    COUNTING.with(|c| c.set(false));
    assert!(flips > 0, "the test should exercise flips");
    assert!(wraps > 0, "the observers should find wrapping clusters");
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed), 0);
    // Whole steps with each integrator and filter (the host's predictor buffer is
    // allocated by its first Heun step, before counting).
    let mut motion = Motion {
        theta: vec![0.3; n],
        dx: vec![0.0; n],
        dy: vec![0.0; n],
    };
    let mut noise = Stream::new(1, 0, Purpose::Noise);
    let active = Active {
        v0: 0.1,
        rotational_diffusion: 1.0,
    };
    for integrator in [Integrator::Euler, Integrator::Heun] {
        for filter in [MeshFilter::Certified, MeshFilter::Exact] {
            let dynamics = Dynamics {
                dt: 0.01,
                mobility: 1.0,
                max_move: f64::INFINITY,
                integrator,
            };
            let stepper =
                Stepper::new(t.bx, t.moduli, dynamics, Fixed, active).with_mesh_filter(filter);
            let mut step = |t: &mut confluent::tissue::Tissue| {
                t.step(
                    &stepper,
                    &mut motion.view_mut(),
                    &mut noise,
                    |_, _, _, _| {},
                )
                .unwrap()
            };
            step(&mut t);
            COUNTING.with(|c| c.set(true));
            for _ in 0..20 {
                step(&mut t);
            }
            COUNTING.with(|c| c.set(false));
        }
    }
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed), 0);
    // The counter does see allocations made while counting.
    COUNTING.with(|c| c.set(true));
    let probe = std::hint::black_box(vec![1u8; 16]);
    COUNTING.with(|c| c.set(false));
    drop(probe);
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed), 1);
}
