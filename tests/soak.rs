//! Soak runs, short: the four hard scenes of docs/robustness.md at N = 256, each
//! through its relaxation and 2 x 10^4 production steps, the mesh validated and
//! every position, area, perimeter and force checked finite every 2000 steps, the
//! energy per cell bounded. p0 = 5.5 needs a smaller `run.dt` than the default 0.01
//! (at 0.01 its run stops after about 10^4 production steps, an ignored test for
//! its cost); v0 = 1 runs at 0.01 with coarse steps counted and warned about (or
//! stops, blaming run.dt, as it does sooner or later), and at
//! 0.0005 without. The long runs: `examples/soak.rs`.

use confluent_suite::soak::{Soak, soak};

fn run(keys: &[&str], steps: u64) -> Soak {
    let mut sets: Vec<String> = vec![
        "tissue.cells=256".into(),
        "run.relax_steps=10000".into(),
        format!("run.steps={steps}"),
    ];
    sets.extend(keys.iter().map(|k| k.to_string()));
    let s = soak(&sets, 2000).unwrap_or_else(|e| panic!("{keys:?}: {e}"));
    eprintln!("{keys:?}: {s}");
    assert_eq!(s.validations, steps / 2000 + 1);
    assert_eq!(s.non_finite, 0);
    s
}

/// The energy per cell stays within `(lo, hi)` over production.
fn bounded(s: &Soak, lo: f64, hi: f64) {
    assert!(
        lo <= s.energy.0 && s.energy.1 <= hi,
        "energy per cell {:?} outside ({lo}, {hi})",
        s.energy
    );
}

#[test]
fn cell_disorder_p0_3() {
    let s = run(
        &[
            "tissue.shape_index=3.0",
            "disorder.kind=cell",
            "disorder.sigma=0.3",
        ],
        20_000,
    );
    bounded(&s, 0.7, 0.9);
}

#[test]
fn substrate_sigma_half() {
    let s = run(&["disorder.kind=substrate", "disorder.sigma=0.5"], 20_000);
    bounded(&s, 0.1, 0.4);
}

/// At run.dt = 0.01 this scene blows up (see `p0_5_5_default_dt`); at 0.001 it runs.
#[test]
fn homogeneous_p0_5_5() {
    let s = run(
        &[
            "tissue.shape_index=5.5",
            "disorder.kind=none",
            "run.dt=0.001",
        ],
        20_000,
    );
    bounded(&s, 0.0, 0.1);
}

/// At 0.0005 no step is coarse (see `v0_1_default_dt` for 0.01).
#[test]
fn fast_cells_v0_1() {
    let s = run(&["motility.v0=1", "run.dt=0.0005"], 20_000);
    bounded(&s, 0.03, 0.15);
    assert_eq!(s.production.coarse_steps, 0);
}

#[test]
#[ignore = "slow (a rebuild every step): the run stops, naming the shape index and run.dt"]
fn p0_5_5_default_dt() {
    let sets: Vec<String> = [
        "tissue.cells=256",
        "run.relax_steps=10000",
        "run.steps=100000",
    ]
    .iter()
    .chain(&["tissue.shape_index=5.5", "disorder.kind=none"])
    .map(|s| s.to_string())
    .collect();
    let e = soak(&sets, 2000).expect_err("the run stops");
    assert!(
        e.contains("shape index") && e.contains("reduce run.dt"),
        "{e}"
    );
}

/// Cells driven at v0 = 1 are now and then pressed together; at dt = 0.01 a few
/// steps move one by more than half a spacing, counted, not fatal, and now and
/// then one moves by more than two spacings: the run stops, blaming run.dt (the
/// long soak stops at production step 395 585, docs/robustness.md; of six seeds
/// here, two stop within 2 x 10^4 steps). Either ending is the robust one; at
/// run.dt = 0.0005 (above) the run always finishes.
#[test]
fn v0_1_default_dt() {
    let sets: Vec<String> = [
        "tissue.cells=256",
        "run.relax_steps=10000",
        "run.steps=20000",
    ]
    .into_iter()
    .chain(["motility.v0=1"])
    .map(String::from)
    .collect();
    match soak(&sets, 2000) {
        Ok(s) => {
            assert_eq!(s.non_finite, 0);
            bounded(&s, 0.03, 0.15);
            assert!(s.production.coarse_steps < 200, "{:?}", s.production);
        }
        Err(e) => {
            let e = e.to_string();
            assert!(e.contains("blew up") && e.contains("reduce run.dt"), "{e}");
        }
    }
}
