//! The periodic triangulation against an independent oracle, and its invariants.

use confluent::Tissue;
use confluent_core::{MeshError, Moduli};
use confluent_suite::{Points, Rng, mesh_triangles, oracle_triangles};

fn try_tissue(p: &Points) -> Result<Tissue, MeshError> {
    Tissue::new(
        p.bx,
        p.x.clone(),
        p.y.clone(),
        vec![3.8; p.len()],
        Moduli::default(),
    )
}

#[test]
fn uniform_points_match_oracle() {
    let mut rng = Rng::new(1);
    let mut refused = 0;
    for case in 0..400 {
        let n = [64, 100, 256, 500][case % 4];
        let p = Points::uniform(n, &mut rng);
        match try_tissue(&p) {
            Ok(t) => {
                t.validate().unwrap();
                assert_eq!(mesh_triangles(&t), oracle_triangles(&p), "case {case}");
            }
            Err(MeshError::EdgeTooLong { .. }) => refused += 1,
            Err(e) => panic!("case {case}: {e}"),
        }
    }
    eprintln!("refused {refused}");
}
