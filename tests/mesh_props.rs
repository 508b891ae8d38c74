//! Property tests of the mesh: random point sets (uniform, lattices shaken by
//! anything from 1e-13 to a fifth of a spacing, exact lattices) and random moves
//! (from rounding-sized to a third of a spacing). Whatever proptest draws, a build
//! either succeeds with every invariant holding and the oracle's triangles, or is
//! refused for a reason the oracle confirms; and every repair ends in the mesh a
//! fresh build gives.

use confluent::Tissue;
use confluent_core::{MeshError, Moduli};
use confluent_suite::{Points, Rng, mesh_triangles, oracle, oracle_triangles, rebuilt};
use proptest::prelude::*;

#[derive(Clone, Debug)]
enum Set {
    Uniform(usize),
    Hexagonal(usize, usize, f64),
    Square(usize, f64),
}

fn sets() -> impl Strategy<Value = Set> {
    let jitter = prop_oneof![Just(0.0), Just(1e-13), Just(1e-7), 0.0f64..0.2];
    prop_oneof![
        (32usize..300).prop_map(Set::Uniform),
        (2usize..9, 2usize..6, jitter.clone()).prop_map(|(a, b, j)| Set::Hexagonal(
            2 * a,
            2 * b,
            j
        )),
        (4usize..14, jitter).prop_map(|(k, j)| Set::Square(k, j)),
    ]
}

fn points(set: &Set, rng: &mut Rng) -> (Points, bool) {
    match *set {
        Set::Uniform(n) => (Points::uniform(n, rng), true),
        Set::Hexagonal(a, b, j) => (Points::hexagonal(a, b).jitter(j, rng), j > 1e-9),
        Set::Square(k, j) => (Points::square(k).jitter(j, rng), j > 1e-9),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn builds_are_valid_or_refused_for_a_reason(set in sets(), seed in any::<u64>()) {
        let mut rng = Rng::new(seed);
        let (p, general) = points(&set, &mut rng);
        let n = p.len();
        match Tissue::new(p.bx, p.x.clone(), p.y.clone(), vec![3.8; n], Moduli::default()) {
            Ok(t) => {
                prop_assert!(t.validate().is_ok(), "{set:?}: {:?}", t.validate());
                // The oracle breaks exact ties its own way: compare in general position.
                if general {
                    prop_assert_eq!(mesh_triangles(&t), oracle_triangles(&p), "{:?}", set);
                }
            }
            Err(MeshError::EdgeTooLong { a, b }) => {
                prop_assert!(
                    !general || oracle(&p).has_long_edge(a, b, 0.5 - 1e-6),
                    "{set:?}: refused edge {a}-{b} is not long"
                );
            }
            Err(e) => prop_assert!(false, "{set:?}: {e}"),
        }
    }

    #[test]
    fn repairs_equal_fresh_builds(
        set in sets(),
        seed in any::<u64>(),
        moves in prop::collection::vec(prop_oneof![Just(1e-15), Just(1e-9), 0.0f64..0.02, 0.0f64..0.3], 1..6),
    ) {
        let mut rng = Rng::new(seed);
        let (p, _) = points(&set, &mut rng);
        let n = p.len();
        let Ok(mut t) = Tissue::new(p.bx, p.x, p.y, vec![3.8; n], Moduli::default()) else {
            return Ok(());
        };
        for amp in moves {
            for i in 0..n {
                let (x, y) = t.bx.wrap(
                    t.cells.x[i] + amp * rng.normal(),
                    t.cells.y[i] + amp * rng.normal(),
                );
                t.cells.x[i] = x;
                t.cells.y[i] = y;
            }
            match (t.update(), rebuilt(&t)) {
                (Ok(_), Ok(f)) => {
                    prop_assert!(t.validate().is_ok(), "{set:?} amp {amp}: {:?}", t.validate());
                    prop_assert_eq!(mesh_triangles(&t), mesh_triangles(&f), "{:?} amp {}", set, amp);
                }
                // Both refuse a configuration the torus cannot hold (a gap of half
                // the box, or two cells moved onto each other).
                (Err(a), Err(b)) => {
                    prop_assert_eq!(std::mem::discriminant(&a), std::mem::discriminant(&b));
                    return Ok(());
                }
                (a, b) => prop_assert!(false, "{set:?} amp {amp}: update {:?}, build {:?}", a.err(), b.err()),
            }
        }
    }
}
