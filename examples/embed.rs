//! Embedding the SPV step in a host simulator.
//!
//! The host owns the tissue (here `confluent::tissue::Tissue`, which owns every
//! buffer core's step borrows; a `no_std` host lends static arrays sized by
//! `confluent_core::StepSizes` instead, as `.ci/nostd` does) and calls core's step
//! once per time step. Its hook runs between the SPV forces and the move: here a
//! toy "optical trap" pulls the first cell towards the box centre, and its
//! neighbours follow, squeezed.
//!
//!     cargo run --release --example embed

use confluent::tissue::Tissue;
use confluent_core::dynamics::{Active, Fixed, Motion};
use confluent_core::rng::{Purpose, Stream};
use confluent_core::{Dynamics, Integrator, Moduli, PeriodicBox, Stepper};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n = 400;
    let l = (n as f64).sqrt();
    let bx = PeriodicBox::new(l, l)?;
    let mut rng = Stream::new(7, 0, Purpose::Initial);
    let x = (0..n).map(|_| l * rng.uniform()).collect();
    let y = (0..n).map(|_| l * rng.uniform()).collect();
    let moduli = Moduli::default();
    let mut tissue = Tissue::new(bx, x, y, vec![3.7; n], moduli)?;
    let mut motion = Motion {
        theta: (0..n)
            .map(|_| std::f64::consts::TAU * rng.uniform())
            .collect(),
        dx: vec![0.0; n],
        dy: vec![0.0; n],
    };
    let activity = Active {
        v0: 0.05,
        rotational_diffusion: 1.0,
    };
    // Relaxing from random positions: moves capped at a tenth of a cell.
    let dynamics = Dynamics {
        dt: 0.01,
        mobility: 1.0,
        max_move: 0.1,
        integrator: Integrator::Euler,
    };
    let stepper = Stepper::new(bx, moduli, dynamics, Fixed, activity);
    let mut noise = Stream::new(7, 0, Purpose::Noise);
    let trap = (0.5 * l, 0.5 * l);
    for step in 0..=5000 {
        let stepper = if step < 500 {
            stepper
        } else {
            stepper.with_max_move(f64::INFINITY)
        };
        let mut pull = (0.0, 0.0);
        tissue.step(
            &stepper,
            &mut motion.view_mut(),
            &mut noise,
            |cells, _, _, _| {
                // The host's own force: a harmonic trap on cell 0.
                pull = bx.min_image(trap.0 - cells.x[0], trap.1 - cells.y[0]);
                cells.fx[0] += 0.5 * pull.0;
                cells.fy[0] += 0.5 * pull.1;
            },
        )?;
        if step % 1000 == 0 {
            let c = &tissue.cells;
            println!(
                "step {step:5}  energy/cell {:.5}  cell 0 at ({:.3}, {:.3}), {:.3} from the trap",
                stepper.energy(&c.view()) / n as f64,
                c.x[0],
                c.y[0],
                pull.0.hypot(pull.1)
            );
        }
    }
    Ok(())
}
